// Identification of the servo-test drift model on a fit window
// (core/METHOD.md §2; the paper's eqs. 16–18).
//
// Model, t in seconds from the start of the fit window (t0):
//   θx(t) = α0 + α1 t + α2 e^{σt} sin(ωd t + φ1)
//   θy(t) = β0 + β1 t + β2 e^{σt} cos(ωd t + φ2)
// with σ = ζω, ω = √(ωd² + σ²), ζ = σ/ω (ζ ≥ 0: a slowly growing cone).
// Angles in degrees, trends in °/h, ωd in rad/s, σ in 1/s.
//
// Methods:
//  - kPaper: the paper as written. ωd from an FFT of the (resampled) window,
//    then per axis linear least squares on the six regressors
//    1, t, sin ωd t, cos ωd t, t sin ωd t, t cos ωd t, from which α2, φ, ζω
//    are derived (e^{σt} ≈ 1 + σt). Kept for reproduction and comparison;
//    it cannot resolve ωd from one day (core/METHOD.md §2).
//  - kRefined (default): joint nonlinear least squares with one ωd and one σ
//    shared by both axes, e^{σt} kept exact, solved by variable projection
//    (4 linear parameters per axis, 2 nonlinear) with Levenberg–Marquardt,
//    initialised from the sidereal rate and periodogram candidates. The
//    model is tried on the raw angles and on the cone coordinates
//    (Coordinates) in the starting search (on bin means of the fit window);
//    the one with the smaller residual there is polished on every sample.
//    On exact-kinematics data the cone coordinates remove the tan/cos
//    non-linearity (core/METHOD.md §2), which on raw angles leaves a ~0.5″ third
//    harmonic that biases ωd by ~4e-5 over one cycle.
//
// Standard errors: the covariance of the least-squares estimate under a
// noise model identified from the fit's own residuals — per axis white angle
// noise, angle random walk and Gauss–Markov drift — by the sandwich
// H⁻¹ Cov(Jᵀe) H⁻¹ (core/METHOD.md §4). The identified model is reported.
#pragma once

#include <string>
#include <vector>

#include "core/estimate.h"
#include "core/noise_model.h"
#include "core/result.h"
#include "core/series.h"
#include "core/window.h"

namespace servodrift::core {

enum class Method { kPaper, kRefined };

const char* MethodName(Method m);  // "paper" / "refined"
// Parses "paper" / "refined"; Error "bad_method" otherwise.
Result<Method> ParseMethod(const std::string& name);

struct AxisModel {
  Estimate offset_deg;       // α0 / β0: value at t0
  Estimate trend_deg_per_h;  // α1 / β1
  Estimate amplitude_deg;    // α2 / β2 (≥ 0)
  Estimate phase_rad;        // φ1 / φ2, in (−π, π]
  // Per-axis growth rate; for kRefined equal to the shared σ, for kPaper
  // this axis's own ζω from its fifth and sixth coefficients.
  Estimate sigma_per_s;
};

struct FitDiagnostics {
  std::size_t samples = 0;
  double condition_number = 0;  // of the final (column-scaled) Jacobian
  int iterations = 0;
  bool converged = false;
  std::string initialisation;    // how ωd was first guessed
  double fft_omega_d_rad_s = 0;  // periodogram / FFT estimate, rad/s
  double rms_inner_arcsec = 0;   // fit-window residual rms
  double rms_outer_arcsec = 0;
  // Kept for the JSON contract; always 0 since the SEs come from the
  // identified noise model (ModelFit::noise), not a HAC bandwidth.
  double hac_bandwidth_s = 0;
};

// What the refined model's θx, θy stand for (see FitModel):
//  - kAngles: the raw table angles, as in the paper;
//  - kCone: the exact-geometry coordinates X = sin θx, Y = tan θy (in
//    degrees, rad·180/π). A momentum vector on a circular cone about the
//    Earth's axis (the inertial-reference test) moves in them exactly as
//    offset + sinusoid: with h_Z = cos θx cos θy constant on the cone,
//    dX/dt = ωe h_Z Y and dY/dt = −ωe X / h_Z. Equal to θx, θy to second
//    order in the angles.
enum class Coordinates { kAngles, kCone };
const char* CoordinatesName(Coordinates c);  // "angles" / "cone"

struct ModelFit {
  Method method = Method::kRefined;
  Coordinates coordinates = Coordinates::kAngles;
  double t0_unix_s = 0;  // the origin of t
  Estimate omega_d_rad_s;
  Estimate sigma_per_s;
  Estimate zeta;
  Estimate omega_rad_s;
  AxisModel inner;  // θx
  AxisModel outer;  // θy
  FitDiagnostics diagnostics;
  // Noise identified from the fit residuals of each axis (core/METHOD.md
  // §4.1); the standard errors above are computed under it.
  NoiseModel noise;
  // The joint covariance of the curve's parameters under that noise, whose
  // diagonal is the squared standard errors above: row-major
  // CurveParam::kCount² in the order of CurveParam, in the
  // Estimates' units. Empty when the fit gives only standard errors
  // (kPaper: two independent per-axis fits).
  std::vector<double> curve_covariance;
};

// The parameters of ModelFit::curve_covariance, in its order.
struct CurveParam {
  enum : int {
    kInnerOffset,
    kInnerTrend,
    kInnerAmplitude,
    kInnerPhase,
    kOuterOffset,
    kOuterTrend,
    kOuterAmplitude,
    kOuterPhase,
    kOmegaD,
    kSigma,
    kCount
  };
};

struct FitOptions {
  Method method = Method::kRefined;
  int max_iterations = 50;
};

// Fits the model to the samples of `window` (already sliced, validated),
// with t measured from t0_unix_s. Errors (never NaN output):
//   "window_too_short"  span < 6 h or < 20 samples
//   "window_too_sparse" fewer than 1 sample per 10 minutes on average
//   "non_finite" / "unsorted" input
//   "no_convergence"    the nonlinear fit did not converge
//   "degenerate"        singular Jacobian or non-finite result (e.g. no
//                       oscillation in the window)
Result<ModelFit> FitModel(const Series& window, double t0_unix_s, const FitOptions& options = {});

// The nominal curve: the fitted model at Unix time t.
struct AnglePair {
  double theta_x_deg = 0;
  double theta_y_deg = 0;
};
AnglePair EvaluateModel(const ModelFit& fit, double t_unix_s);

// Drift coefficients a0…b2 from the exact kinematics (core/METHOD.md §3), in the
// integrated form that avoids differentiating noisy angles:
//   θx(t) − θx(0) − ωe∫sin θy dt          = c + a0 t + a1∫θx dt + a2∫θy dt
//   ∫cos θx dθy + ωe∫sin θx cos θy dt     = c + b0 t + b1∫θx dt + b2∫θy dt
// (θ in degrees inside the integrals of the regressors, t in hours, c a
// nuisance intercept). Integrals by the trapezoid rule on the actual,
// possibly non-uniform, sample times. SEs as in FitModel: under the noise
// identified from each equation's residuals (core/METHOD.md §3, §4).
struct DriftFit {
  Estimate a0_deg_per_h, a1_per_h, a2_per_h;
  Estimate b0_deg_per_h, b1_per_h, b2_per_h;
  std::size_t samples = 0;
  double rms_x_deg = 0;  // rms residual of the integrated x regression
  double rms_y_deg = 0;
  // Noise of the x and y integrated equations' residuals (inner: x).
  NoiseModel noise;
};
// Errors as FitModel ("window_too_short", "window_too_sparse", "non_finite",
// "unsorted"), and "degenerate" when the regressors are collinear.
Result<DriftFit> FitDriftCoefficients(const Series& window);

// Drift-rate series by the exact kinematics (core/METHOD.md §3), °/h, at the
// midpoints of consecutive samples (finite differences):
//   ωdx = dθx/dt − ωe sin θy,   ωdy = cos θx·dθy/dt + ωe sin θx cos θy
// When `model` is given, its deterministic part a0 + a1 θx + a2 θy
// (resp. b0 + b1 θx + b2 θy) is subtracted, leaving the random drift.
struct DriftRateSeries {
  std::vector<double> t_s;
  std::vector<double> x_deg_per_h;
  std::vector<double> y_deg_per_h;
};
DriftRateSeries ExactDriftRates(const Series& s, const DriftFit* model = nullptr);

}  // namespace servodrift::core
