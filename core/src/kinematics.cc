// Servo-turntable kinematics and gravity projection (core/kinematics.h,
// core/METHOD.md §1).
#include "core/kinematics.h"

#include <cmath>

#include "core/units.h"

namespace servodrift::core {
namespace {

// (°/h) → rad/s, and (°/h)/° = 1/h → (rad/s)/rad = 1/s.
constexpr double kRadPerSPerDegPerH = kRadPerDeg / kSecondsPerHour;
constexpr double kPerSPerPerH = 1.0 / kSecondsPerHour;

}  // namespace

Eigen::Matrix3d TableToGyro(double theta_x_rad, double theta_y_rad) {
  const double cx = std::cos(theta_x_rad), sx = std::sin(theta_x_rad);
  const double cy = std::cos(theta_y_rad), sy = std::sin(theta_y_rad);
  Eigen::Matrix3d c;
  c << cy, 0.0, -sy,         //
      sx * sy, cx, sx * cy,  //
      cx * sy, -sx, cx * cy;
  return c;
}

AngleRates ExactAngleRates(double theta_x_rad, double theta_y_rad, double drift_x_rad_s,
                           double drift_y_rad_s) {
  // dθx/dt = ωe sin θy + ωdx;  dθy/dt = −ωe tan θx cos θy + ωdy / cos θx.
  const double cx = std::cos(theta_x_rad);
  AngleRates r;
  r.theta_x = kEarthRateRadPerS * std::sin(theta_y_rad) + drift_x_rad_s;
  r.theta_y =
      (-kEarthRateRadPerS * std::sin(theta_x_rad) * std::cos(theta_y_rad) + drift_y_rad_s) / cx;
  return r;
}

AngleRates DriftRatesFromAngles(double theta_x_rad, double theta_y_rad, double dtheta_x_rad_s,
                                double dtheta_y_rad_s) {
  // ωdx = dθx/dt − ωe sin θy;  ωdy = cos θx·dθy/dt + ωe sin θx cos θy.
  AngleRates r;
  r.theta_x = dtheta_x_rad_s - kEarthRateRadPerS * std::sin(theta_y_rad);
  r.theta_y = std::cos(theta_x_rad) * dtheta_y_rad_s +
              kEarthRateRadPerS * std::sin(theta_x_rad) * std::cos(theta_y_rad);
  return r;
}

AngleRates LinearAngleRates(double theta_x_rad, double theta_y_rad, double drift_x_rad_s,
                            double drift_y_rad_s) {
  // dθx/dt = ωdx + ωe θy;  dθy/dt = ωdy − ωe θx.
  AngleRates r;
  r.theta_x = drift_x_rad_s + kEarthRateRadPerS * theta_y_rad;
  r.theta_y = drift_y_rad_s - kEarthRateRadPerS * theta_x_rad;
  return r;
}

AngleRates ModelDriftRates(const DriftCoefficients& c, double theta_x_rad, double theta_y_rad) {
  // ωd[°/h] = a0 + a1 θ[°] + … ; in SI: ωd[rad/s] = a0·(π/180)/3600 + (a1/3600)·θ[rad] + …
  AngleRates r;
  r.theta_x = c.a0_deg_per_h * kRadPerSPerDegPerH +
              (c.a1_per_h * theta_x_rad + c.a2_per_h * theta_y_rad) * kPerSPerPerH;
  r.theta_y = c.b0_deg_per_h * kRadPerSPerDegPerH +
              (c.b1_per_h * theta_x_rad + c.b2_per_h * theta_y_rad) * kPerSPerPerH;
  return r;
}

Eigen::Vector3d GravityOnGyroAxes(double theta_x_rad, double theta_y_rad, double latitude_rad) {
  // g_table = (−cos λ, 0, −sin λ) in g; g_gyro = C·g_table.
  const Eigen::Vector3d g_table(-std::cos(latitude_rad), 0.0, -std::sin(latitude_rad));
  return TableToGyro(theta_x_rad, theta_y_rad) * g_table;
}

Eigen::Vector3d GravityOnGyroAxesLinear(double theta_x_rad, double theta_y_rad,
                                        double latitude_rad) {
  // Paper eq. 7: (−cos λ + sin λ·θy, −sin λ·θx, −sin λ − cos λ·θy).
  const double cl = std::cos(latitude_rad), sl = std::sin(latitude_rad);
  return Eigen::Vector3d(-cl + sl * theta_y_rad, -sl * theta_x_rad, -sl - cl * theta_y_rad);
}

Oscillator OscillatorOf(const DriftCoefficients& c) {
  // Per-hour coefficients to per-second: (°/h)/° = (rad/s)/rad × 3600.
  const double a1 = c.a1_per_h * kPerSPerPerH, a2 = c.a2_per_h * kPerSPerPerH;
  const double b1 = c.b1_per_h * kPerSPerPerH, b2 = c.b2_per_h * kPerSPerPerH;
  const double we = kEarthRateRadPerS;
  // Linear system x' = A x, A = [[a1, ωe + a2], [b1 − ωe, b2]]:
  //   ω² = det A = (ωe + a2)(ωe − b1) + a1 b2,  σ = tr A / 2 = (a1 + b2)/2,
  //   ωd = √(ω² − σ²),  ζ = σ/ω.
  const double omega2 = (we + a2) * (we - b1) + a1 * b2;
  Oscillator o;
  o.sigma_per_s = 0.5 * (a1 + b2);
  // A non-oscillating system (ω² ≤ 0, or over-damped) reports ω or ωd as 0.
  o.omega_rad_s = omega2 > 0 ? std::sqrt(omega2) : 0.0;
  const double wd2 = omega2 - o.sigma_per_s * o.sigma_per_s;
  o.omega_d_rad_s = wd2 > 0 ? std::sqrt(wd2) : 0.0;
  o.zeta = o.omega_rad_s > 0 ? o.sigma_per_s / o.omega_rad_s : 0.0;
  return o;
}

}  // namespace servodrift::core
