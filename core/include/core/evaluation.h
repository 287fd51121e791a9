// Evaluation of a fitted model over the evaluation window (DOMAIN.md §4):
// measured − nominal curve = the integral of the gyro's random drift.
#pragma once

#include <cstddef>
#include <vector>

#include "core/identification.h"
#include "core/series.h"

namespace servodrift::core {

struct ResidualStats {
  std::size_t n = 0;
  double mean_arcsec = 0;
  double std_arcsec = 0;  // sample standard deviation (n − 1)
  double max_abs_arcsec = 0;
  // Effective sample size after lag-1 autocorrelation, n(1−ρ)/(1+ρ) clamped
  // to [2, n]; used for the confidence interval of std.
  double n_effective = 0;
  double std_ci_low_arcsec = 0;  // 95 % interval of std (chi-square, n_eff)
  double std_ci_high_arcsec = 0;
};

struct Evaluation {
  std::vector<double> t_s;  // Unix s
  std::vector<double> inner_arcsec;
  std::vector<double> outer_arcsec;
  ResidualStats inner;
  ResidualStats outer;
};

// Residuals of `window` against the fit's nominal curve, in arcseconds.
Evaluation Evaluate(const ModelFit& fit, const Series& window);

// The random-drift rate implied by the residuals (DOMAIN §4: the residual is
// the integral of the random drift): finite differences of the residual
// series, converted from arcsec to °/h, at the midpoints of consecutive
// samples.
DriftRateSeries ResidualRates(const Evaluation& e);

// Statistics of one residual series (arcsec). Empty input gives n = 0.
ResidualStats ComputeResidualStats(const std::vector<double>& r_arcsec);

}  // namespace servodrift::core
