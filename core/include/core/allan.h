// Overlapping Allan deviation of a rate series, its confidence intervals and
// the IEEE Std 952 noise terms fitted to it (core/METHOD.md §7).
//
// Input is a rate series (°/h) at a uniform interval τ0; a gapped record is
// handled by marking missing intervals as NaN: clusters containing a NaN are
// skipped, so gaps never bias the estimate (they only reduce its count).
//
// Units: τ in seconds in the API; the noise model is written with τ in hours
// and the rate in °/h, so the coefficients come out in the gyro units below.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "core/result.h"

namespace servodrift::core {

// Where the noise type of a point came from (core/METHOD.md §7.3).
enum class NoiseIdSource {
  kLag1Acf,      // lag-1 autocorrelation of the τ-averaged rate (≥ 30 averages)
  kFittedModel,  // too few averages: the dominant term of the fitted model
};
const char* NoiseIdSourceName(NoiseIdSource s);  // "lag1_acf", "fitted_model"

struct AllanPoint {
  double tau_s = 0;
  double adev_deg_per_h = 0;
  // Two-sided chi-square interval at AllanResult::confidence (0.95) with
  // `edf` degrees of freedom: [σ̂ √(ν/χ²_{0.975,ν}), σ̂ √(ν/χ²_{0.025,ν})].
  double ci_low_deg_per_h = 0;
  double ci_high_deg_per_h = 0;
  std::size_t clusters = 0;  // number of overlapping second differences used
  // Equivalent degrees of freedom, Greenhall & Riley's algorithm for the
  // overlapping Allan variance and the noise type `alpha`.
  double edf = 0;
  // Power-law exponent α of the rate's spectrum S(f) ∝ f^α at this τ:
  // 2 white angle (Q), 1 flicker angle, 0 white rate (ARW), −1 flicker rate
  // (bias instability), −2 rate random walk (also used for a ramp).
  int alpha = 0;
  NoiseIdSource noise_id = NoiseIdSource::kLag1Acf;
};

// One fitted noise coefficient: a value with its standard error, or no value
// and the reason it is not identifiable from this curve.
struct NoiseTerm {
  std::optional<double> value;
  std::optional<double> se;
  std::string reason;  // empty when value is set
};

// The weighted least-squares fit of the noise model (core/METHOD.md §7.4).
struct NoiseFit {
  std::size_t points = 0;  // Allan points used
  std::size_t terms = 0;   // coefficients left free by the non-negativity
  double chi2 = 0;         // Σ w (σ̂² − σ²_model)², w from the edf
  std::size_t iterations = 0;
};

struct AllanResult {
  double confidence = 0.95;        // level of every point's interval
  std::vector<AllanPoint> points;  // octave τ grid: τ0·2^k
  // σ²(τ) = 3Q²/τ² + N²/τ + (2 ln 2/π) B² + K² τ/3 + R² τ²/2, τ in hours
  // (IEEE Std 952-1997 Annex C), fitted jointly:
  NoiseTerm quantisation_arcsec;         // Q: white angle / quantisation noise, ″
  NoiseTerm arw_deg_per_sqrt_h;          // N: angle random walk, °/√h
  NoiseTerm bias_instability_deg_per_h;  // B: flicker rate floor, °/h
  NoiseTerm rrw_deg_per_h_per_sqrt_h;    // K: rate random walk, (°/h)/√h
  NoiseTerm rate_ramp_deg_per_h2;        // R: rate ramp, °/h²
  // τ of the curve's minimum when it lies inside the τ range (not at the
  // first or last point); unset otherwise (then B is unset too).
  std::optional<double> bias_instability_tau_s;
  NoiseFit fit;
};

// Overlapping Allan deviation of a rate series sampled every tau0_s, on the
// octave grid m = 1, 2, 4, … up to N/4 (points with fewer than 8 gap-free
// clusters are dropped), with intervals and noise terms as above.
// Errors: "too_short" (fewer than 8 samples, or no τ with 8 clusters),
// "bad_interval" (τ0 ≤ 0).
Result<AllanResult> OverlappingAllan(const std::vector<double>& rate_deg_per_h, double tau0_s);

// Greenhall & Riley's equivalent degrees of freedom of an Allan-type
// variance (d = 2 Allan, overlapping stride S = m, unmodified F = m) for the
// power-law noise α (−2 … 2) at averaging factor m, from a record of n_phase
// phase points (rate samples + 1). Returns NaN when α + 2d ≤ 1 or the
// record holds no difference. core/METHOD.md §7.2.
double GreenhallEdf(int alpha, std::size_t m, double n_phase);

// Lag-1 autocorrelation noise identification (Riley & Greenhall) of a rate
// series at averaging factor m: the integer α as allantools'
// autocorr_noise_id(…, data_type="freq", dmax=2) gives it (it may fall
// outside −2 … 2; OverlappingAllan clamps it), or nullopt when fewer than 30
// gap-free averages exist. NaN samples make their average missing.
// core/METHOD.md §7.3.
std::optional<int> Lag1NoiseId(const std::vector<double>& rate, std::size_t m);

// Resamples an irregular rate series (t in s, ascending) onto a uniform grid
// of interval tau0_s by bin averaging; bins with no sample become NaN.
std::vector<double> BinUniform(const std::vector<double>& t_s, const std::vector<double>& rate,
                               double tau0_s);

}  // namespace servodrift::core
