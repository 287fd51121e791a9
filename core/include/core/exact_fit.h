// Exact-kinematics prediction (core/METHOD.md §5.4): the drift model a0…b2
// and the initial angles θx0, θy0 fitted to the fit window by output-error
// nonlinear least squares on the exact servo kinematics (core/kinematics.h)
//   dθx/dt = ωe sin θy + ωdx
//   dθy/dt = (−ωe sin θx cos θy + ωdy) / cos θx
//   ωdx = a0 + a1 θx + a2 θy,  ωdy = b0 + b1 θx + b2 θy,
// then integrated forward over the evaluation window. Unlike the paper-form
// curve (core/identification.h) this is the motion of a cone of any size.
//
// Units: angles degrees, a0/b0 °/h, a1…b2 (°/h)/° = 1/h, times Unix seconds,
// residuals arcseconds.
#pragma once

#include <cstddef>
#include <vector>

#include "core/evaluation.h"
#include "core/kinematics.h"
#include "core/result.h"
#include "core/series.h"

namespace servodrift::core {

struct ExactFitOptions {
  bool enabled = true;
  // The fit is made on bin means of this width (s), starting at t0; each
  // bin's mean is compared with the trajectory at the bin's mean time and
  // weighted by its sample count (core/METHOD.md §5.4).
  double bin_s = 20;
  // Fixed RK4 step (s) of the trajectory and its sensitivities.
  double step_s = 120;
  int max_iterations = 30;
  // Convergence: the last accepted step moved the fitted curve by less than
  // this rms over the fit-window bins (arcsec).
  double step_tol_arcsec = 1e-6;
};

// The initial state and drift model of the exact kinematics at t0.
struct ExactState {
  double t0_unix_s = 0;
  double theta_x0_deg = 0;
  double theta_y0_deg = 0;
  DriftCoefficients drift;
};

struct ExactFit {
  ExactState state;
  int iterations = 0;  // Levenberg–Marquardt steps tried
  bool converged = false;
  std::size_t bins = 0;          // non-empty bins of the fit window
  double bin_rms_arcsec = 0;     // weighted rms of the bin-mean residuals (both axes)
  double bin_s = 0, step_s = 0;  // as used
  // Per-sample residuals of the fit window (measured − exact trajectory).
  ResidualStats fit_inner, fit_outer;
};

// Angles of the exact trajectory from `state`, by fixed-step RK4 with cubic
// Hermite dense output, at the increasing times t_s (Unix s, each ≥ t0).
struct ExactTrajectory {
  std::vector<double> theta_x_deg, theta_y_deg;
};
ExactTrajectory IntegrateExact(const ExactState& state, const std::vector<double>& t_s,
                               double step_s);

// Fits the exact kinematics to the samples of `window` (validated, every
// t ≥ start.t0_unix_s), starting from `start` (e.g. the drift coefficients of
// FitDriftCoefficients and the paper-form curve at t0). Errors:
//   "bad_option"        non-positive bin or step
//   "window_too_short"  fewer than 9 non-empty bins (8 parameters)
//   "degenerate"        non-finite trajectory or singular normal matrix
// A fit that stops without meeting the step tolerance returns
// converged = false.
Result<ExactFit> FitExact(const Series& window, const ExactState& start,
                          const ExactFitOptions& options = {});

// Residuals of `window` (every t ≥ t0) against the exact trajectory, arcsec.
Evaluation EvaluateExact(const ExactState& state, const Series& window, double step_s);
// The same residuals alone, written into rx and ry (no statistics).
void ExactResiduals(const ExactState& state, const Series& window, double step_s,
                    std::vector<double>* rx, std::vector<double>* ry);

}  // namespace servodrift::core
