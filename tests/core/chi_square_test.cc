// Tests of core/src/chi_square.{h,cc}, the private chi-square helpers used
// by evaluation.cc and allan.cc.
#include "../../core/src/chi_square.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace servodrift::core::internal {
namespace {

// Relative agreement of exact closed forms (round-off only).
constexpr double kClosedFormRelTol = 1e-10;
// Newton iteration's own stopping tolerance, with margin.
constexpr double kRoundTripAbsTol = 1e-11;

struct TableValue {
  double p;
  double nu;
  double quantile;  // as printed
  double abs_tol;   // half a unit in the printed table's last digit
};

// Chi-square percentage points (Abramowitz & Stegun Table 26.8; NIST/SEMATECH
// e-Handbook §1.3.6.7.4).
constexpr TableValue kTable[] = {
    {0.975, 10, 20.483, 5e-4},  {0.025, 10, 3.247, 5e-4}, {0.975, 100, 129.561, 5e-4},
    {0.025, 100, 74.222, 5e-4}, {0.95, 1, 3.841, 5e-4},   {0.025, 1, 0.000982, 5e-7},
    {0.99, 5, 15.086, 5e-4},    {0.05, 5, 1.1455, 5e-5},  {0.975, 2, 7.378, 5e-4},
    {0.90, 30, 40.256, 5e-4},   {0.10, 30, 20.599, 5e-4}, {0.995, 50, 79.490, 5e-4},
};

TEST(ChiSquareQuantile, MatchesPrintedTables) {
  for (const TableValue& v : kTable) {
    EXPECT_NEAR(ChiSquareQuantile(v.p, v.nu), v.quantile, v.abs_tol)
        << "p = " << v.p << ", nu = " << v.nu;
  }
}

TEST(ChiSquareQuantile, TwoDegreesOfFreedomClosedForm) {
  // ν = 2 is the exponential distribution with mean 2: x_p = −2 ln(1 − p).
  for (double p : {0.001, 0.025, 0.158655, 0.5, 0.841345, 0.975, 0.999}) {
    const double exact = -2.0 * std::log1p(-p);
    EXPECT_NEAR(ChiSquareQuantile(p, 2.0) / exact, 1.0, kClosedFormRelTol) << "p = " << p;
  }
}

TEST(ChiSquareQuantile, InvertsTheCdfForFractionalDof) {
  // Equivalent degrees of freedom are not integers.
  for (double nu : {1.0, 1.142857, 3.7, 17.25, 512.5, 4.0e4}) {
    for (double p : {0.025, 0.158655, 0.5, 0.841345, 0.975}) {
      const double x = ChiSquareQuantile(p, nu);
      EXPECT_NEAR(RegularizedGammaP(0.5 * nu, 0.5 * x), p, kRoundTripAbsTol)
          << "p = " << p << ", nu = " << nu;
    }
  }
}

TEST(ChiSquareQuantile, WilsonHilfertyAccuracyAsDocumented) {
  // Measured: 0.75 % at ν = 10, 5e-8 at ν = 1e4 (see chi_square.h).
  constexpr double kWhRelTolNu10 = 1e-2;
  constexpr double kWhRelTolNu1e4 = 1e-7;
  for (double p : {0.025, 0.5, 0.975}) {
    EXPECT_NEAR(WilsonHilfertyQuantile(p, 10) / ChiSquareQuantile(p, 10), 1.0, kWhRelTolNu10);
    EXPECT_NEAR(WilsonHilfertyQuantile(p, 1e4) / ChiSquareQuantile(p, 1e4), 1.0, kWhRelTolNu1e4);
  }
}

TEST(ChiSquareQuantile, VeryLargeDofIsFiniteAndMatchesWilsonHilferty) {
  // The m = 1 point of a 3-day 10 Hz Allan deviation has edf ~ 1e6.
  constexpr double kRelTol = 1e-8;
  for (double p : {0.158655, 0.841345}) {
    const double x = ChiSquareQuantile(p, 2.0e6);
    EXPECT_NEAR(x / WilsonHilfertyQuantile(p, 2.0e6), 1.0, kRelTol);
  }
}

TEST(ChiSquareQuantile, EdgeCases) {
  EXPECT_EQ(ChiSquareQuantile(0.0, 5), 0.0);
  EXPECT_TRUE(std::isinf(ChiSquareQuantile(1.0, 5)));
  EXPECT_TRUE(std::isnan(ChiSquareQuantile(0.5, 0.0)));
  EXPECT_TRUE(std::isnan(ChiSquareQuantile(0.5, -1.0)));
  EXPECT_TRUE(std::isnan(ChiSquareQuantile(std::numeric_limits<double>::quiet_NaN(), 5)));
}

TEST(RegularizedGammaP, ClosedForms) {
  for (double x : {0.01, 0.5, 1.0, 2.0, 7.5, 30.0}) {
    // P(1, x) = 1 − e^{−x};  P(1/2, x) = erf(√x);
    // P(3, x) = 1 − e^{−x}(1 + x + x²/2).
    EXPECT_NEAR(RegularizedGammaP(1.0, x), -std::expm1(-x), kClosedFormRelTol) << x;
    EXPECT_NEAR(RegularizedGammaP(0.5, x), std::erf(std::sqrt(x)), kClosedFormRelTol) << x;
    EXPECT_NEAR(RegularizedGammaP(3.0, x), 1.0 - std::exp(-x) * (1.0 + x + 0.5 * x * x),
                kClosedFormRelTol)
        << x;
  }
  EXPECT_EQ(RegularizedGammaP(2.0, 0.0), 0.0);
  EXPECT_TRUE(std::isnan(RegularizedGammaP(0.0, 1.0)));
  EXPECT_TRUE(std::isnan(RegularizedGammaP(1.0, -1.0)));
}

TEST(LogGamma, MatchesStdLgamma) {
  constexpr double kAbsTol = 1e-12;
  for (double a : {0.1, 0.5, 1.0, 1.5, 2.0, 3.7, 10.0, 171.5, 1.0e6}) {
    EXPECT_NEAR(LogGamma(a), std::lgamma(a), kAbsTol * std::max(1.0, std::abs(std::lgamma(a))))
        << a;
  }
}

TEST(NormalQuantile, KnownValues) {
  constexpr double kAbsTol = 1e-12;
  EXPECT_NEAR(NormalQuantile(0.5), 0.0, kAbsTol);
  EXPECT_NEAR(NormalQuantile(0.975), 1.959963984540054, kAbsTol);
  EXPECT_NEAR(NormalQuantile(0.15865525393145707), -1.0, kAbsTol);
  EXPECT_NEAR(NormalQuantile(1e-6), -4.753424308822899, 1e-10);
}

}  // namespace
}  // namespace servodrift::core::internal
