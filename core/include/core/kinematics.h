// Servo-turntable kinematics and gravity projection (core/METHOD.md §1; the
// paper's eqs. 1, 4, 6, 7, 9–14 with their typos corrected).
//
// Frames: table OXYZ (X inner axis, Y outer axis pointing east, Z along the
// Earth's axis at zero angles); gyro Oxyz (z along the momentum H). Rotation
// first about Y by θy, then about the new x by θx:
//   C = Rx(θx)·Ry(θy) = [ cos θy          0        −sin θy       ]
//                       [ sin θx sin θy   cos θx    sin θx cos θy ]
//                       [ cos θx sin θy  −sin θx    cos θx cos θy ]
// Angles in this header are radians and rates rad/s unless a name says
// otherwise.
#pragma once

#include <Eigen/Core>

namespace servodrift::core {

// Drift model coefficients (paper eq. 9), in the units users read:
//   ωdx = a0 + a1 θx + a2 θy,  ωdy = b0 + b1 θx + b2 θy
// with θ in degrees and ωd in °/h, so a0, b0 are °/h and a1, a2, b1, b2 are
// (°/h)/° = 1/h.
struct DriftCoefficients {
  double a0_deg_per_h = 0, a1_per_h = 0, a2_per_h = 0;
  double b0_deg_per_h = 0, b1_per_h = 0, b2_per_h = 0;
};

struct AngleRates {
  double theta_x = 0;  // dθx/dt
  double theta_y = 0;  // dθy/dt
};

// Table frame rotation C(θx, θy) mapping table coordinates to gyro
// coordinates.
Eigen::Matrix3d TableToGyro(double theta_x_rad, double theta_y_rad);

// Exact kinematics, Earth rate along Z (inertial-reference test):
//   dθx/dt = ωe sin θy + ωdx
//   dθy/dt = −ωe tan θx cos θy + ωdy / cos θx
// Drift rates ωdx, ωdy and the result in rad/s.
AngleRates ExactAngleRates(double theta_x_rad, double theta_y_rad, double drift_x_rad_s,
                           double drift_y_rad_s);

// Inverse of ExactAngleRates: drift rates from angles and their derivatives
// (core/METHOD.md §3): ωdx = dθx/dt − ωe sin θy, ωdy = cos θx·dθy/dt + ωe sin θx cos θy.
AngleRates DriftRatesFromAngles(double theta_x_rad, double theta_y_rad, double dtheta_x_rad_s,
                                double dtheta_y_rad_s);

// Small-angle linearisation (paper eqs. 10–11):
//   dθx/dt = ωdx + ωe θy,  dθy/dt = ωdy − ωe θx
AngleRates LinearAngleRates(double theta_x_rad, double theta_y_rad, double drift_x_rad_s,
                            double drift_y_rad_s);

// Drift rates (rad/s) of the model of eq. 9 at the given angles (radians).
AngleRates ModelDriftRates(const DriftCoefficients& c, double theta_x_rad, double theta_y_rad);

// Gravity on the gyro axes, in units of g, for a site at latitude λ (rad).
// In the table frame gravity is (−cos λ, 0, −sin λ) (Z toward the celestial
// pole, Y east, X = Y × Z), so g_gyro = C(θx, θy)·(−cos λ, 0, −sin λ)ᵀ.
Eigen::Vector3d GravityOnGyroAxes(double theta_x_rad, double theta_y_rad, double latitude_rad);

// Small-angle form (paper eq. 7): (−cos λ + sin λ·θy, −sin λ·θx,
// −sin λ − cos λ·θy).
Eigen::Vector3d GravityOnGyroAxesLinear(double theta_x_rad, double theta_y_rad,
                                        double latitude_rad);

// The linear oscillator the drift coefficients make (paper eqs. 12–14):
//   ω² = (ωe + a2)(ωe − b1) + a1 b2,   σ = ζω = (a1 + b2)/2,
//   ωd = √(ω² − σ²).  All in rad/s (σ in 1/s).
struct Oscillator {
  double omega_rad_s = 0;
  double omega_d_rad_s = 0;
  double sigma_per_s = 0;
  double zeta = 0;
};
Oscillator OscillatorOf(const DriftCoefficients& c);

}  // namespace servodrift::core
