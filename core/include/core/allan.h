// Overlapping Allan deviation and the IEEE Std 952/528 noise terms read from
// it (DOMAIN.md §7).
//
// Input is a rate series (°/h) at a uniform interval τ0; a gapped record is
// handled by marking missing intervals as NaN: clusters containing a NaN are
// skipped, so gaps never bias the estimate (they only reduce its count).
#pragma once

#include <cstddef>
#include <vector>

#include "core/result.h"

namespace servodrift::core {

struct AllanPoint {
  double tau_s = 0;
  double adev_deg_per_h = 0;
  double ci_low_deg_per_h = 0;   // ~68 % (1σ) interval, chi-square with
  double ci_high_deg_per_h = 0;  // equivalent degrees of freedom (white FM)
  std::size_t clusters = 0;      // number of overlapping differences used
};

struct AllanResult {
  std::vector<AllanPoint> points;  // octave τ grid: τ0·2^k
  // Angle random walk N: the −1/2 slope line read at τ = 1 h, °/√h.
  // 0 when the curve shows no −1/2 slope region (e.g. white angle noise,
  // whose differentiated rate has slope −1, dominates).
  double arw_deg_per_sqrt_h = 0;
  // Bias instability B: minimum of the curve / 0.664, °/h.
  double bias_instability_deg_per_h = 0;
  double bias_instability_tau_s = 0;
  // Rate random walk K: the +1/2 slope line read at τ = 3 h, (°/h)/√h.
  // 0 when the curve shows no +1/2 slope region.
  double rrw_deg_per_h_per_sqrt_h = 0;
};

// Overlapping Allan deviation of a rate series sampled every tau0_s, on the
// octave grid m = 1, 2, 4, … up to N/4 (at least 8 independent clusters...).
// Errors: "too_short" (fewer than 8 samples), "bad_interval" (τ0 ≤ 0).
Result<AllanResult> OverlappingAllan(const std::vector<double>& rate_deg_per_h, double tau0_s);

// Resamples an irregular rate series (t in s, ascending) onto a uniform grid
// of interval tau0_s by bin averaging; bins with no sample become NaN.
std::vector<double> BinUniform(const std::vector<double>& t_s, const std::vector<double>& rate,
                               double tau0_s);

}  // namespace servodrift::core
