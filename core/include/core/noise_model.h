// The noise model identified from a record's own residuals
// (core/METHOD.md §4.1).
//
// Per axis, the residual of a fit (or of the evaluation window) is modelled
// as the sum of independent zero-mean Gaussian processes:
//   white angle noise   variance white², independent per sample;
//   angle random walk   the integral of white rate noise, Var(increment
//                       over T) = arw²·T;
//   Gauss–Markov drift  the integral of a first-order Gauss–Markov rate of
//                       standard deviation gm_sigma and correlation time
//                       gm_tau (rate random walk appears as gm_tau ≫ span).
// A term the data do not show is 0 (gm_tau_s is then 0 as well).
#pragma once

namespace servodrift::core {

struct AxisNoise {
  double white_arcsec = 0;           // 1σ per sample
  double arw_arcsec_per_sqrt_h = 0;  // angle random walk N
  double gm_sigma_arcsec_per_h = 0;  // 1σ of the Gauss–Markov rate
  double gm_tau_s = 0;               // its correlation time
};

struct NoiseModel {
  AxisNoise inner;  // θx (or the x equation of the drift fit)
  AxisNoise outer;  // θy
};

}  // namespace servodrift::core
