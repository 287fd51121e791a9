// Tests of core/src/beta_distribution.{h,cc}, the private Student-t and F
// helpers used by history.cc.
#include "../../core/src/beta_distribution.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace servodrift::core::internal {
namespace {

// Closed forms agree to round-off.
constexpr double kClosedFormTol = 1e-12;
// Half a unit in the last printed digit of the tables below.
constexpr double kTable6Tol = 5e-7;
constexpr double kTable4Tol = 5e-5;

TEST(RegularizedBeta, ClosedForms) {
  for (double x : {0.0, 0.1, 0.37, 0.5, 0.9, 1.0}) {
    EXPECT_NEAR(RegularizedBeta(1, 1, x), x, kClosedFormTol);      // uniform
    EXPECT_NEAR(RegularizedBeta(2, 1, x), x * x, kClosedFormTol);  // x^a for b = 1
    EXPECT_NEAR(RegularizedBeta(1, 3, x), 1 - std::pow(1 - x, 3), kClosedFormTol);
  }
  // Symmetry I_x(a, b) = 1 − I_{1−x}(b, a), across the switch point.
  for (double x : {0.05, 0.3, 0.62, 0.95}) {
    EXPECT_NEAR(RegularizedBeta(7.5, 2.25, x), 1 - RegularizedBeta(2.25, 7.5, 1 - x),
                kClosedFormTol);
  }
  EXPECT_TRUE(std::isnan(RegularizedBeta(0, 1, 0.5)));
  EXPECT_TRUE(std::isnan(RegularizedBeta(1, 1, 1.5)));
}

TEST(StudentT, ClosedFormsOneAndTwoDegrees) {
  for (double t : {-30.0, -2.0, -0.3, 0.0, 0.7, 4.0, 100.0}) {
    EXPECT_NEAR(StudentTCdf(t, 1), 0.5 + std::atan(t) / std::numbers::pi, kClosedFormTol);
    EXPECT_NEAR(StudentTCdf(t, 2), 0.5 + t / (2 * std::sqrt(2 + t * t)), kClosedFormTol);
  }
}

TEST(StudentT, QuantilesMatchTables) {
  // Two-sided 95 % points t_{0.975, ν} (Abramowitz & Stegun Table 26.10;
  // NIST/SEMATECH e-Handbook §1.3.6.7.2).
  struct Row {
    double nu, t;
  };
  for (Row r : {Row{1, 12.706205}, Row{2, 4.302653}, Row{5, 2.570582}, Row{10, 2.228139},
                Row{30, 2.042272}, Row{100, 1.983972}}) {
    EXPECT_NEAR(StudentTQuantile(0.975, r.nu), r.t, kTable6Tol) << "nu " << r.nu;
    EXPECT_NEAR(StudentTTwoSidedP(r.t, r.nu), 0.05, 1e-7) << "nu " << r.nu;
    EXPECT_NEAR(StudentTQuantile(0.025, r.nu), -r.t, kTable6Tol) << "nu " << r.nu;
  }
  EXPECT_NEAR(StudentTQuantile(0.5, 7), 0.0, 1e-11);
  EXPECT_TRUE(std::isnan(StudentTQuantile(1.0, 7)));
}

TEST(FDistribution, UpperTailMatchesTablesAndClosedForm) {
  // Upper 5 % points F_{0.05}(d1, d2) (NIST/SEMATECH e-Handbook §1.3.6.7.3).
  struct Row {
    double d1, d2, f;
  };
  for (Row r : {Row{1, 10, 4.965}, Row{3, 10, 3.708}, Row{5, 20, 2.711}, Row{10, 40, 2.077}}) {
    EXPECT_NEAR(FUpperP(r.f, r.d1, r.d2), 0.05, 5e-4) << r.d1 << "," << r.d2;
  }
  // d1 = 2: P(F ≥ f) = (1 + 2f/d2)^{−d2/2}.
  for (double f : {0.1, 1.0, 3.0, 12.0}) {
    EXPECT_NEAR(FUpperP(f, 2, 9), std::pow(1 + 2 * f / 9, -4.5), kClosedFormTol);
  }
  // F(1, ν) is t²: P(F ≥ t²) = P(|T| ≥ t).
  EXPECT_NEAR(FUpperP(2.228139 * 2.228139, 1, 10), 0.05, kTable4Tol);
  EXPECT_EQ(FUpperP(0, 3, 4), 1.0);
}

}  // namespace
}  // namespace servodrift::core::internal
