// Evaluation of a fitted model over the evaluation window (core/METHOD.md §5):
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
  // Effective sample size ν + 1, where ν = 2 E[s²]²/Var(s²) are the
  // Satterthwaite degrees of freedom of the sample variance under the noise
  // model identified from these residuals (core/METHOD.md §5.2); n − 1 + 1
  // for white residuals.
  double n_effective = 0;
  // 95 % interval of the residual process's standard deviation √E[s²]:
  // s²ν/E[s²] taken as χ²_ν (core/METHOD.md §5.2).
  double std_ci_low_arcsec = 0;
  double std_ci_high_arcsec = 0;
  // The residuals' noise model (white, angle random walk, Gauss–Markov).
  AxisNoise noise;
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

// The random-drift rate implied by the residuals (core/METHOD.md §1: the residual is
// the integral of the random drift): finite differences of the residual
// series, converted from arcsec to °/h, at the midpoints of consecutive
// samples.
DriftRateSeries ResidualRates(const Evaluation& e);

// Statistics of one residual series (arcsec) sampled at t_s (s, increasing).
// Empty input gives n = 0.
ResidualStats ComputeResidualStats(const std::vector<double>& t_s,
                                   const std::vector<double>& r_arcsec);
// The same with samples 1 s apart (t = 0, 1, 2, … s).
ResidualStats ComputeResidualStats(const std::vector<double>& r_arcsec);

}  // namespace servodrift::core
