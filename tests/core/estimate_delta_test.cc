// core/estimate_delta.h: delta, combined SE, z and p of two estimates.
#include "core/estimate_delta.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace servodrift::core {
namespace {

constexpr double kTol = 1e-12;

TEST(EstimateDeltaTest, DeltaSeAndZOfTwoEstimates) {
  // 3-4-5: SEs 0.03 and 0.04 combine to 0.05; a delta of 0.1 is z = 2.
  const EstimateDelta d = CompareEstimates(0.20, 0.03, 0.30, 0.04);
  EXPECT_NEAR(d.delta, 0.10, kTol);
  ASSERT_TRUE(d.se.has_value());
  EXPECT_NEAR(*d.se, 0.05, kTol);
  ASSERT_TRUE(d.z.has_value());
  EXPECT_NEAR(*d.z, 2.0, 1e-9);
  ASSERT_TRUE(d.p.has_value());
  // P(|Z| >= 2) for a standard normal: 0.0455002638963584.
  EXPECT_NEAR(*d.p, 0.04550026389635844, 1e-12);
}

TEST(EstimateDeltaTest, SignFollowsTheMemberMinusTheReference) {
  const EstimateDelta d = CompareEstimates(1.0, 0.1, 0.5, 0.0);
  EXPECT_NEAR(d.delta, -0.5, kTol);
  EXPECT_NEAR(*d.se, 0.1, kTol);  // a zero SE on one side: the other's
  EXPECT_NEAR(*d.z, -5.0, 1e-9);
  // Symmetric: the p of z = -5 is that of z = +5 (5.733e-7, erfc(5/√2)).
  EXPECT_NEAR(*d.p, 5.733031437583892e-07, 1e-17);
}

TEST(EstimateDeltaTest, EqualValuesGiveZeroZAndPOne) {
  const EstimateDelta d = CompareEstimates(7.45, 0.2, 7.45, 0.2);
  EXPECT_EQ(d.delta, 0.0);
  EXPECT_EQ(*d.z, 0.0);
  EXPECT_NEAR(*d.p, 1.0, kTol);
}

TEST(EstimateDeltaTest, MissingOrUnusableSeGivesDeltaOnly) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const auto& [a, b] :
       {std::pair<std::optional<double>, std::optional<double>>{std::nullopt, 0.1},
        {0.1, std::nullopt},
        {-0.1, 0.1},
        {0.1, nan},
        {0.0, 0.0}}) {
    const EstimateDelta d = CompareEstimates(1.0, a, 1.5, b);
    EXPECT_NEAR(d.delta, 0.5, kTol);
    EXPECT_FALSE(d.se.has_value());
    EXPECT_FALSE(d.z.has_value());
    EXPECT_FALSE(d.p.has_value());
  }
}

TEST(EstimateDeltaTest, NonFiniteValueGivesNoDeltaOrZ) {
  const EstimateDelta d = CompareEstimates(std::numeric_limits<double>::infinity(), 0.1, 1.0, 0.1);
  EXPECT_TRUE(std::isnan(d.delta));
  ASSERT_TRUE(d.se.has_value());  // the SE is still a property of the two SEs
  EXPECT_FALSE(d.z.has_value());
  EXPECT_FALSE(d.p.has_value());
}

TEST(EstimateDeltaTest, TinySesDoNotUnderflow) {
  // ωd SEs are ~1e-9 rad/s; squares of 1e-200 would underflow to 0.
  const EstimateDelta d = CompareEstimates(0.0, 3e-200, 1e-199, 4e-200);
  ASSERT_TRUE(d.se.has_value());
  EXPECT_NEAR(*d.se / 5e-200, 1.0, 1e-12);
  EXPECT_NEAR(*d.z, 2.0, 1e-9);
}

}  // namespace
}  // namespace servodrift::core
