// Early verdict while the evaluation window streams (core/METHOD.md §10):
// from the evaluation samples received so far, the prediction of the
// end-of-window residual standard deviation of each axis with a 95 %
// prediction interval, and the probability that it ends above its limit.
//
// Model (per axis, residual r = measured − prediction, arcsec):
//   r(t) = ℓ(t) + Σ_j c_j g_j(t) + w(t)
//   ℓ   the random drift integrated since the fit: angle random walk
//       (diffusion q) plus the integral of a Gauss–Markov rate (σ, τ), with
//       a diffuse level at the window start;
//   g_j the extrapolation error of the fitted curve: the paper-form curve's
//       derivative w.r.t. its trend, amplitude, phase, ωd and σ, times that
//       estimate's standard error, c_j ~ N(0, 1) independent a priori;
//   w   white angle noise, variance r_w.
// The noise terms come from the residuals so far (ComputeResidualStats), the
// walk and Gauss–Markov terms at least those of the fit window. A Kalman
// filter on bin means of the residuals so far gives the state's posterior at
// the last sample; the rest of the window is drawn from it by Monte Carlo
// (fixed seed, so the answer is a function of the data), with the noise
// level scaled per draw by ν/χ²_ν (ν + 1 = the effective sample size so
// far: the noise level's own uncertainty). Each draw completes the window's
// sums Σr, Σr² and gives its sample standard deviation S_N.
#pragma once

#include <cstdint>
#include <optional>

#include "core/acceptance.h"
#include "core/exact_fit.h"
#include "core/identification.h"
#include "core/result.h"
#include "core/series.h"

namespace servodrift::core {

struct EarlyVerdictOptions {
  // at_risk when P(fail) ≥ warn_probability.
  double warn_probability = 0.5;
  // stop_recommended when P(fail) ≥ stop_probability and at least
  // min_fraction of the window has been evaluated.
  double stop_probability = 0.99;
  double min_fraction = 0.10;
  int draws = 2000;
  std::uint64_t seed = 1;
  int past_bins = 512;   // bins of the Kalman filter over the samples so far
  int future_bins = 64;  // bins of the simulated rest of the window
};

// The prediction made from the fit window.
struct EarlyPrediction {
  const ModelFit* model = nullptr;  // required: the paper-form curve and its SEs
  // When set, the residuals are taken against the exact-kinematics
  // prediction (the verdict's choice, core/METHOD.md §5.3) integrated with
  // exact_step_s; the extrapolation error still uses the paper-form SEs.
  std::optional<ExactState> exact;
  double exact_step_s = 120;
};

struct EarlyAxis {
  std::size_t n = 0;      // samples so far
  double std_so_far = 0;  // s_n (n − 1), arcsec
  double predicted = 0;   // median of S_N, arcsec
  double pi_low = 0;      // 2.5 % and 97.5 % quantiles of S_N
  double pi_high = 0;
  double p_fail = 0;          // P(S_N > limit)
  double limit = 0;           // arcsec
  double expected_total = 0;  // N: samples so far + expected to come
};

struct EarlyVerdict {
  EarlyAxis inner, outer;
  double p_fail = 0;  // P(either axis ends above its limit)
  bool at_risk = false;
  bool stop_recommended = false;
  double evaluated_fraction = 0;  // (last sample − t0) / (t1 − t0), in [0, 1]
  double at_unix_s = 0;           // the last sample's time
};

// `so_far`: the evaluation-window samples received (validated, within
// [eval_from, eval_to)); `interval_s`: the nominal sample interval (the
// rest of the window is expected at that rate, times the coverage so far).
// Errors: "bad_option" (no model, empty or inverted window, non-positive
// interval, probabilities outside (0, 1], draws < 100), "window_too_short"
// (fewer than 30 samples so far).
Result<EarlyVerdict> ComputeEarlyVerdict(const EarlyPrediction& prediction, const Series& so_far,
                                         double eval_from, double eval_to, double interval_s,
                                         const Limits& limits,
                                         const EarlyVerdictOptions& options = {});

}  // namespace servodrift::core
