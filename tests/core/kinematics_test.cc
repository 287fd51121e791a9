// Kinematics against hand-computed values (core/METHOD.md §1).
#include "core/kinematics.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <numbers>

#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr double kWe = kEarthRateRadPerS;
// Rates are ~1e-5 rad/s; rounding is ~1e-21 rad/s.
constexpr double kRateTol = 1e-18;
// DriftRatesFromAngles ∘ ExactAngleRates is the identity (brief: 1e-15).
constexpr double kInverseTol = 1e-15;
constexpr double kMatrixTol = 1e-15;
constexpr double kGravityTol = 1e-15;
// Relative agreement of a measured second-order term with its leading-order
// prediction (next term is O(θ²) ≈ 1e-3 of it at 2°).
constexpr double kSecondOrderRelTol = 1e-2;

double Deg(double d) { return d * kRadPerDeg; }

TEST(ExactAngleRates, ZeroAnglesGiveDriftRates) {
  const double wdx = 1.5e-6, wdy = -2.5e-6;
  const AngleRates r = ExactAngleRates(0.0, 0.0, wdx, wdy);
  EXPECT_NEAR(r.theta_x, wdx, kRateTol);
  EXPECT_NEAR(r.theta_y, wdy, kRateTol);
}

TEST(ExactAngleRates, ThetaY30DegGivesHalfEarthRate) {
  // dθx/dt = ωe sin 30° = ωe/2; dθy/dt = −ωe tan 0 cos 30° = 0.
  const AngleRates r = ExactAngleRates(0.0, Deg(30.0), 0.0, 0.0);
  EXPECT_NEAR(r.theta_x, kWe / 2.0, kRateTol);
  EXPECT_NEAR(r.theta_y, 0.0, kRateTol);
}

TEST(ExactAngleRates, TanAndCosTerms) {
  // θx = 45°, θy = 60°: tan θx = 1, cos θx = √2/2, sin θy = √3/2, cos θy = 1/2.
  //   dθx/dt = ωe √3/2 + ωdx
  //   dθy/dt = −ωe·1·(1/2) + ωdy/(√2/2) = −ωe/2 + √2 ωdy
  const double wdx = 1e-5, wdy = 2e-5;
  const AngleRates r = ExactAngleRates(Deg(45.0), Deg(60.0), wdx, wdy);
  EXPECT_NEAR(r.theta_x, kWe * std::sqrt(3.0) / 2.0 + wdx, kRateTol);
  EXPECT_NEAR(r.theta_y, -kWe / 2.0 + std::numbers::sqrt2 * wdy, kRateTol);
}

TEST(ExactAngleRates, LinearisationDiffersBySecondOrder) {
  // Zero drift, θx = θy = θ: exact = (ωe sin θ, −ωe sin θ), linear = (ωe θ,
  // −ωe θ); relative difference (θ − sin θ)/θ ≈ θ²/6 (2e-4 at 2°).
  for (double deg : {0.5, 1.0, 2.0}) {
    const double th = Deg(deg);
    const AngleRates e = ExactAngleRates(th, th, 0.0, 0.0);
    const AngleRates l = LinearAngleRates(th, th, 0.0, 0.0);
    EXPECT_NEAR(l.theta_x, kWe * th, kRateTol);
    EXPECT_NEAR(l.theta_y, -kWe * th, kRateTol);
    const double expected = th * th / 6.0;
    EXPECT_NEAR((l.theta_x - e.theta_x) / l.theta_x, expected, kSecondOrderRelTol * expected);
    EXPECT_NEAR((l.theta_y - e.theta_y) / l.theta_y, expected, kSecondOrderRelTol * expected);
  }
  // With drift on y the 1/cos θx term adds θx²/2: at θx = 2°, θy = 0,
  // exact − linear = ωdy (1/cos θx − 1) − ωe (tan θx − θx) ≈ ωdy θx²/2 − ωe θx³/3.
  const double th = Deg(2.0), wdy = 1e-6;
  const AngleRates e = ExactAngleRates(th, 0.0, 0.0, wdy);
  const AngleRates l = LinearAngleRates(th, 0.0, 0.0, wdy);
  const double expected = wdy * th * th / 2.0 - kWe * th * th * th / 3.0;
  EXPECT_NEAR(e.theta_y - l.theta_y, expected, kSecondOrderRelTol * std::abs(expected));
}

TEST(DriftRatesFromAngles, InvertsExactAngleRates) {
  for (double ax : {-5.0, -2.0, 0.0, 1.0, 3.0, 30.0}) {
    for (double ay : {-4.0, 0.0, 2.0, 45.0}) {
      for (double wdx : {-3e-6, 0.0, 5e-7}) {
        const double wdy = 2e-6 - wdx;
        const AngleRates r = ExactAngleRates(Deg(ax), Deg(ay), wdx, wdy);
        const AngleRates d = DriftRatesFromAngles(Deg(ax), Deg(ay), r.theta_x, r.theta_y);
        EXPECT_NEAR(d.theta_x, wdx, kInverseTol);
        EXPECT_NEAR(d.theta_y, wdy, kInverseTol);
      }
    }
  }
}

TEST(TableToGyro, HandValuesAt30And60Deg) {
  // θx = 30°, θy = 60°:
  //   [ cos60           0       −sin60        ]   [ 1/2    0     −√3/2 ]
  //   [ sin30 sin60   cos30   sin30 cos60   ] = [ √3/4  √3/2   1/4   ]
  //   [ cos30 sin60  −sin30   cos30 cos60   ]   [ 3/4   −1/2   √3/4  ]
  const double r3 = std::sqrt(3.0);
  Eigen::Matrix3d expected;
  expected << 0.5, 0.0, -r3 / 2.0, r3 / 4.0, r3 / 2.0, 0.25, 0.75, -0.5, r3 / 4.0;
  const Eigen::Matrix3d c = TableToGyro(Deg(30.0), Deg(60.0));
  EXPECT_LT((c - expected).cwiseAbs().maxCoeff(), kMatrixTol);
}

TEST(TableToGyro, OrthonormalWithUnitDeterminant) {
  for (double ax : {-40.0, -2.0, 0.0, 1.0, 75.0}) {
    for (double ay : {-89.0, -1.0, 0.0, 2.0, 33.0}) {
      const Eigen::Matrix3d c = TableToGyro(Deg(ax), Deg(ay));
      EXPECT_LT((c * c.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(),
                kMatrixTol);
      EXPECT_NEAR(c.determinant(), 1.0, kMatrixTol);
    }
  }
}

TEST(TableToGyro, IsRxTimesRy) {
  // Passive rotations: Ry(θy) = [[c,0,−s],[0,1,0],[s,0,c]], Rx(θx) =
  // [[1,0,0],[0,c,s],[0,−s,c]] (the transposes of Eigen's active rotations).
  const double ax = Deg(12.0), ay = Deg(-7.0);
  const Eigen::Matrix3d rx = Eigen::AngleAxisd(ax, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const Eigen::Matrix3d ry = Eigen::AngleAxisd(ay, Eigen::Vector3d::UnitY()).toRotationMatrix();
  const Eigen::Matrix3d expected = rx.transpose() * ry.transpose();
  EXPECT_LT((TableToGyro(ax, ay) - expected).cwiseAbs().maxCoeff(), kMatrixTol);
}

TEST(Gravity, ZeroAnglesAtLatitude40) {
  const double lat = Deg(40.0);
  const Eigen::Vector3d g = GravityOnGyroAxes(0.0, 0.0, lat);
  EXPECT_NEAR(g.x(), -std::cos(lat), kGravityTol);
  EXPECT_NEAR(g.y(), 0.0, kGravityTol);
  EXPECT_NEAR(g.z(), -std::sin(lat), kGravityTol);
  const Eigen::Vector3d gl = GravityOnGyroAxesLinear(0.0, 0.0, lat);
  EXPECT_LT((g - gl).norm(), kGravityTol);
}

TEST(Gravity, HandValueAndUnitNorm) {
  // θx = 0, θy = 90°, λ = 30°: C = [[0,0,−1],[0,1,0],[1,0,0]], g_table =
  // (−√3/2, 0, −1/2) → g_gyro = (1/2, 0, −√3/2).
  const Eigen::Vector3d g = GravityOnGyroAxes(0.0, Deg(90.0), Deg(30.0));
  EXPECT_NEAR(g.x(), 0.5, kGravityTol);
  EXPECT_NEAR(g.y(), 0.0, kGravityTol);
  EXPECT_NEAR(g.z(), -std::sqrt(3.0) / 2.0, kGravityTol);
  EXPECT_NEAR(GravityOnGyroAxes(Deg(3.0), Deg(-5.0), Deg(52.0)).norm(), 1.0, kGravityTol);
}

TEST(Gravity, LinearFormDiffersBySecondOrder) {
  // The neglected terms are O(θ²): halving θ quarters the difference.
  const double lat = Deg(40.0);
  auto diff = [lat](double th) {
    return (GravityOnGyroAxes(th, -th, lat) - GravityOnGyroAxesLinear(th, -th, lat)).norm();
  };
  const double th = Deg(2.0);
  EXPECT_LT(diff(th), 2.0 * th * th);  // |terms| ≈ 1.07 θ² at λ = 40°
  EXPECT_NEAR(diff(th) / diff(th / 2.0), 4.0, 4.0 * kSecondOrderRelTol);
}

TEST(ModelDriftRates, UnitConversions) {
  // a0 = 0.1 °/h, a1 = 0.5 /h, a2 = 0.2 /h at θx = 2°, θy = −1°:
  //   ωdx = 0.1 + 0.5·2 − 0.2·1 = 0.9 °/h;
  // b0 = −0.3 °/h, b1 = 0.05 /h, b2 = 1 /h: ωdy = −0.3 + 0.1 − 1 = −1.2 °/h.
  // 1 °/h = π/(180·3600) rad/s = 4.84813681109536e-6 rad/s.
  constexpr double kDegPerHInRadPerS = 4.84813681109536e-6;
  DriftCoefficients c;
  c.a0_deg_per_h = 0.1;
  c.a1_per_h = 0.5;
  c.a2_per_h = 0.2;
  c.b0_deg_per_h = -0.3;
  c.b1_per_h = 0.05;
  c.b2_per_h = 1.0;
  const AngleRates r = ModelDriftRates(c, Deg(2.0), Deg(-1.0));
  EXPECT_NEAR(r.theta_x, 0.9 * kDegPerHInRadPerS, kRateTol);
  EXPECT_NEAR(r.theta_y, -1.2 * kDegPerHInRadPerS, kRateTol);
}

TEST(OscillatorOf, ZeroDriftIsSidereal) {
  const Oscillator o = OscillatorOf(DriftCoefficients{});
  EXPECT_DOUBLE_EQ(o.omega_rad_s, kWe);
  EXPECT_DOUBLE_EQ(o.omega_d_rad_s, kWe);
  EXPECT_EQ(o.sigma_per_s, 0.0);
  EXPECT_EQ(o.zeta, 0.0);
  EXPECT_NEAR(2.0 * std::numbers::pi / o.omega_d_rad_s, kSiderealDayS, 1e-6);
}

TEST(OscillatorOf, MatchesEigenvaluesOfTheLinearSystem) {
  // Linearised: d/dt [θx, θy] = A [θx, θy] + const, A = [[a1, ωe + a2],
  // [b1 − ωe, b2]] in 1/s; its eigenvalues are σ ± i ωd.
  DriftCoefficients c;
  c.a1_per_h = 0.003;
  c.a2_per_h = 0.01;
  c.b1_per_h = -0.02;
  c.b2_per_h = 0.001;
  const double s = 1.0 / kSecondsPerHour;
  Eigen::Matrix2d a;
  a << c.a1_per_h * s, kWe + c.a2_per_h * s, c.b1_per_h * s - kWe, c.b2_per_h * s;
  const Eigen::Vector2cd ev = Eigen::EigenSolver<Eigen::Matrix2d>(a).eigenvalues();
  const Oscillator o = OscillatorOf(c);
  constexpr double kRelTol = 1e-12;
  EXPECT_NEAR(o.sigma_per_s, ev(0).real(), kRelTol * kWe);
  EXPECT_NEAR(o.omega_d_rad_s, std::abs(ev(0).imag()), kRelTol * kWe);
  // By hand in per-hour units: σ = (0.003 + 0.001)/2 = 0.002 /h;
  // ω² = (ωe + 0.01)(ωe + 0.02) + 3e-6 (1/h)², ζ = σ/ω.
  const double we_h = kEarthRatePerH;
  const double omega_h = std::sqrt((we_h + 0.01) * (we_h + 0.02) + 0.003 * 0.001);
  EXPECT_NEAR(o.sigma_per_s, 0.002 / kSecondsPerHour, kRelTol * kWe);
  EXPECT_NEAR(o.omega_rad_s, omega_h / kSecondsPerHour, kRelTol * kWe);
  EXPECT_NEAR(o.zeta, 0.002 / omega_h, kRelTol);
}

}  // namespace
}  // namespace servodrift::core
