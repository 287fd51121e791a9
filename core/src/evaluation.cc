// Evaluation of a fitted model over the evaluation window (core/METHOD.md §5).
#include "core/evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "chi_square.h"
#include "core/src/noise_model.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

// Two-sided 95 % interval of the standard deviation.
constexpr double kCiLowerTail = 0.025;
constexpr double kCiUpperTail = 0.975;
// Bins of the evaluation window for its noise model and the law of s²
// (core/METHOD.md §5.2): the quadratic form is summed over K² bin pairs.
constexpr int kEvalNoiseBins = 256;
// A drift term of the residuals is kept only when it lowers the weighted
// cost of the structure-function fit by this much (≈ a 3σ improvement):
// ν of s² is very sensitive to a spurious walk (core/METHOD.md §5.2).
constexpr double kEvalMinGain = 9;

}  // namespace

DriftRateSeries ResidualRates(const Evaluation& e) {
  DriftRateSeries r;
  const std::size_t n = e.t_s.size();
  if (n < 2) return r;
  r.t_s.reserve(n - 1);
  r.x_deg_per_h.reserve(n - 1);
  r.y_deg_per_h.reserve(n - 1);
  for (std::size_t i = 1; i < n; ++i) {
    // arcsec / s → °/h: × 3600 s/h / 3600 ″/° = × 1.
    const double dt_s = e.t_s[i] - e.t_s[i - 1];
    r.t_s.push_back(0.5 * (e.t_s[i] + e.t_s[i - 1]));
    r.x_deg_per_h.push_back((e.inner_arcsec[i] - e.inner_arcsec[i - 1]) / dt_s);
    r.y_deg_per_h.push_back((e.outer_arcsec[i] - e.outer_arcsec[i - 1]) / dt_s);
  }
  return r;
}

Evaluation Evaluate(const ModelFit& fit, const Series& window) {
  Evaluation out;
  const std::size_t n = window.size();
  out.t_s = window.t_s;
  out.inner_arcsec.resize(n);
  out.outer_arcsec.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    // Residual = measured − nominal curve (degrees), reported in arcsec.
    const AnglePair nominal = EvaluateModel(fit, window.t_s[i]);
    out.inner_arcsec[i] = (window.theta_x_deg[i] - nominal.theta_x_deg) * kArcsecPerDeg;
    out.outer_arcsec[i] = (window.theta_y_deg[i] - nominal.theta_y_deg) * kArcsecPerDeg;
  }
  out.inner = ComputeResidualStats(out.t_s, out.inner_arcsec);
  out.outer = ComputeResidualStats(out.t_s, out.outer_arcsec);
  return out;
}

ResidualStats ComputeResidualStats(const std::vector<double>& r) {
  std::vector<double> t(r.size());
  for (std::size_t i = 0; i < t.size(); ++i) t[i] = static_cast<double>(i);
  return ComputeResidualStats(t, r);
}

ResidualStats ComputeResidualStats(const std::vector<double>& t_s, const std::vector<double>& r) {
  ResidualStats s;
  s.n = r.size();
  if (s.n == 0) return s;
  const double n = static_cast<double>(s.n);

  // Two-pass mean and variance with the compensating term of Chan, Golub &
  // LeVeque (1983): var = (Σd² − (Σd)²/n)/(n − 1), d = r − mean, where the
  // second term removes the rounding error of the first-pass mean.
  double sum = 0;
  for (double v : r) sum += v;
  const double mean = sum / n;
  double sum_d = 0, sum_d2 = 0, max_abs = 0;
  for (std::size_t i = 0; i < s.n; ++i) {
    const double d = r[i] - mean;
    sum_d += d;
    sum_d2 += d * d;
    max_abs = std::max(max_abs, std::abs(r[i]));
  }
  s.mean_arcsec = mean + sum_d / n;
  s.max_abs_arcsec = max_abs;
  if (s.n < 2) {
    // One sample: no spread, no interval.
    s.n_effective = n;
    return s;
  }
  const double ss = std::max(0.0, sum_d2 - sum_d * sum_d / n);
  s.std_arcsec = std::sqrt(ss / (n - 1.0));

  // The residual is white encoder noise plus the integral of the random
  // drift: identify that noise model from the residuals themselves and take
  // the law of s² under it (core/METHOD.md §5.2).
  const double span = (t_s.back() - t_s.front()) * (1 + 1e-12);
  internal::BinnedAxis bins(0, t_s.front(), span > 0 ? span : 1.0,
                            internal::NoiseBins(s.n, kEvalNoiseBins));
  for (std::size_t i = 0; i < s.n; ++i) bins.Add(t_s[i], r[i] - mean);
  const internal::NoiseParams noise = internal::IdentifyNoise(bins, kEvalMinGain);
  // The degrees of freedom of s² fall as the drift grows: take them at the
  // largest drift amplitude the structure function allows, so that a
  // realisation that happened to drift little does not claim the narrow
  // interval of white noise (core/METHOD.md §5.2).
  const internal::SampleVarianceLaw law =
      internal::SampleVarianceOf(bins, internal::AtUpperDrift(noise));
  double nu = law.dof;
  if (!std::isfinite(nu) || !(nu > 0)) nu = n - 1.0;
  s.n_effective = std::min(nu, n - 1.0) + 1.0;
  s.noise.white_arcsec = std::sqrt(std::max(noise.white_var, 0.0));
  s.noise.arw_arcsec_per_sqrt_h = std::sqrt(std::max(noise.rw_q, 0.0) * kSecondsPerHour);
  s.noise.gm_sigma_arcsec_per_h = std::sqrt(std::max(noise.gm_var, 0.0)) * kSecondsPerHour;
  s.noise.gm_tau_s = noise.gm_tau;

  // 95 % interval of σ = √E[s²] from (ν s²/σ²) ~ χ²_ν:
  //   [s √(ν/χ²_{0.975,ν}), s √(ν/χ²_{0.025,ν})].
  nu = s.n_effective - 1.0;
  s.std_ci_low_arcsec =
      s.std_arcsec * std::sqrt(nu / internal::ChiSquareQuantile(kCiUpperTail, nu));
  s.std_ci_high_arcsec =
      s.std_arcsec * std::sqrt(nu / internal::ChiSquareQuantile(kCiLowerTail, nu));
  return s;
}

}  // namespace servodrift::core
