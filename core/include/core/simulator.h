// Seedable simulators of a servo drift test (core/METHOD.md §1).
//
// Two generators share one sampling and measurement stage:
//  - SimulateServo integrates the exact nonlinear kinematics with the drift
//    model of eq. 9 plus random drift (physics);
//  - SimulateModelForm evaluates the paper's θ(t) (eq. 16) directly with
//    chosen α, β, ωd, σ, φ (for testing the identification in isolation).
// The sampling stage: nominal rate 0.1–100 Hz, timestamp jitter, gaps
// (bursts of missing samples); the measurement stage: encoder white noise and
// quantisation. Output times are Unix seconds, angles degrees.
#pragma once

#include <cstdint>

#include "core/kinematics.h"
#include "core/result.h"
#include "core/series.h"
#include "core/units.h"

namespace servodrift::core {

// Sampling and measurement, common to both generators.
struct SamplingOptions {
  double start_unix_s = 1767225600.0;  // 2026-01-01T00:00:00Z
  double days = 3.0;
  double rate_hz = 1.0;         // 0.1 … 100
  double jitter_s = 0.0;        // uniform ±jitter on each timestamp
  double gap_fraction = 0.0;    // fraction of samples missing, in bursts
  double gap_mean_s = 600.0;    // mean burst length
  double noise_x_arcsec = 0.0;  // encoder white noise, 1σ, inner axis
  double noise_y_arcsec = 0.0;  // encoder white noise, 1σ, outer axis
  double quantum_arcsec = 0.0;  // encoder resolution (0: none)
  std::uint64_t seed = 1;
};

// Physics of the exact-kinematics generator.
struct ServoOptions {
  DriftCoefficients drift;
  // Slow linear ramps of a0 and b0 ((°/h) per day): produce trends.
  double a0_ramp_deg_per_h_per_day = 0.0;
  double b0_ramp_deg_per_h_per_day = 0.0;
  // Initial table angles at the record start (the cone radius), degrees.
  double theta_x0_deg = 0.0;
  double theta_y0_deg = 2.0;
  // White rate noise on each drift axis: angle random walk, °/√h.
  double arw_deg_per_sqrt_h = 0.0;
  // First-order Gauss–Markov rate noise: 1σ (°/h) and correlation time (s).
  double gm_sigma_deg_per_h = 0.0;
  double gm_tau_s = 3600.0;
  // Integration step, s (RK4); output is interpolated onto sample times.
  double step_s = 10.0;
};

// Parameters of the paper's model form (eq. 16), t measured from `t0_unix_s`:
//   θx = α0 + α1 t + α2 e^{σt} sin(ωd t + φ1)
//   θy = β0 + β1 t + β2 e^{σt} cos(ωd t + φ2)
struct ModelFormOptions {
  double t0_unix_s = 1767225600.0;
  double alpha0_deg = -0.4109, alpha1_deg_per_h = -0.0082, alpha2_deg = 1.9897;
  double phi1_rad = 0.3;
  double beta0_deg = -1.9288, beta1_deg_per_h = -0.0066, beta2_deg = 1.8576;
  double phi2_rad = 0.3;
  double omega_d_rad_s = kEarthRateRadPerS;
  double sigma_per_s = 0.0;
  // Random walk added to each axis angle, °/√h (0: none).
  double arw_deg_per_sqrt_h = 0.0;
};

// Errors: "bad_option" for out-of-range rates, days, fractions or steps.
Result<Series> SimulateServo(const SamplingOptions& sampling, const ServoOptions& servo);
Result<Series> SimulateModelForm(const SamplingOptions& sampling, const ModelFormOptions& model);

}  // namespace servodrift::core
