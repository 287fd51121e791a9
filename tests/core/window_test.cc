// Window selection, coverage and gaps (core/window.h).
#include "core/window.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace servodrift::core {
namespace {

constexpr double kTimeTol = 1e-12;      // s
constexpr double kCoverageTol = 1e-12;  // fraction

// Samples at t = t0 + k·dt for k in [0, n), angles = k.
Series Uniform(std::size_t n, double dt = 1.0, double t0 = 0.0) {
  Series s;
  for (std::size_t k = 0; k < n; ++k) {
    const double kd = static_cast<double>(k);
    s.push_back(t0 + kd * dt, kd, -kd);
  }
  return s;
}

// Removes samples whose time lies in [from, to).
Series Without(const Series& s, double from, double to) {
  Series out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s.t_s[i] >= from && s.t_s[i] < to) continue;
    out.push_back(s.t_s[i], s.theta_x_deg[i], s.theta_y_deg[i]);
  }
  return out;
}

TEST(ValidateSeries, AcceptsAGoodSeriesAndAnEmptyOne) {
  EXPECT_TRUE(ValidateSeries(Uniform(10)).ok());
  EXPECT_TRUE(ValidateSeries(Series{}).ok());
}

TEST(ValidateSeries, RejectsLengthMismatch) {
  Series s = Uniform(5);
  s.theta_y_deg.pop_back();
  const auto r = ValidateSeries(s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "length_mismatch");
}

TEST(ValidateSeries, RejectsNonFiniteNamingTheIndex) {
  Series s = Uniform(6);
  s.theta_x_deg[3] = std::numeric_limits<double>::quiet_NaN();
  auto r = ValidateSeries(s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "non_finite");
  EXPECT_NE(r.error().message.find('3'), std::string::npos);

  s = Uniform(6);
  s.t_s[4] = std::numeric_limits<double>::infinity();
  r = ValidateSeries(s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "non_finite");
}

TEST(ValidateSeries, RejectsRepeatedOrDecreasingTime) {
  Series s = Uniform(6);
  s.t_s[2] = s.t_s[1];  // repeated
  auto r = ValidateSeries(s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "unsorted");
  EXPECT_NE(r.error().message.find('2'), std::string::npos);

  s = Uniform(6);
  std::swap(s.t_s[4], s.t_s[5]);
  r = ValidateSeries(s);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "unsorted");
}

TEST(NominalInterval, IsTheMedianInterval) {
  EXPECT_EQ(NominalInterval(Series{}), 0.0);
  EXPECT_EQ(NominalInterval(Uniform(1)), 0.0);
  EXPECT_NEAR(NominalInterval(Uniform(100, 0.1)), 0.1, kTimeTol);
  // Gaps do not move the median.
  EXPECT_NEAR(NominalInterval(Without(Uniform(100), 40, 60)), 1.0, kTimeTol);
  // Even count of intervals: mean of the two middle ones. Intervals 1, 2, 3, 4.
  Series s;
  for (double t : {0.0, 1.0, 3.0, 6.0, 10.0}) s.push_back(t, 0, 0);
  EXPECT_NEAR(NominalInterval(s), 2.5, kTimeTol);
}

TEST(DescribeWindow, FullWindowIndexRangeIsHalfOpen) {
  const Series s = Uniform(100);  // t = 0 … 99
  // [10, 20): from inclusive, to exclusive.
  const WindowInfo w = DescribeWindow(s, 10.0, 20.0);
  EXPECT_EQ(w.begin, 10u);
  EXPECT_EQ(w.end, 20u);
  EXPECT_EQ(w.samples, 10u);
  EXPECT_NEAR(w.nominal_interval_s, 1.0, kTimeTol);
  EXPECT_NEAR(w.coverage, 1.0, kCoverageTol);
  EXPECT_TRUE(w.gaps.empty());
  EXPECT_EQ(w.longest_gap_s, 0.0);
  // Fractional bounds.
  const WindowInfo f = DescribeWindow(s, 9.5, 19.5);
  EXPECT_EQ(f.begin, 10u);
  EXPECT_EQ(f.end, 20u);
}

TEST(DescribeWindow, InteriorGap) {
  const Series s = Without(Uniform(100), 40.0, 50.0);  // 39 → 50
  const WindowInfo w = DescribeWindow(s, 30.0, 60.0);
  EXPECT_EQ(w.samples, 20u);
  EXPECT_NEAR(w.coverage, 20.0 / 30.0, kCoverageTol);
  ASSERT_EQ(w.gaps.size(), 1u);
  EXPECT_NEAR(w.gaps[0].from_s, 39.0, kTimeTol);
  EXPECT_NEAR(w.gaps[0].to_s, 50.0, kTimeTol);
  EXPECT_NEAR(w.longest_gap_s, 11.0, kTimeTol);
}

TEST(DescribeWindow, IntervalsUpToTheGapFactorAreNotGaps) {
  // Intervals of exactly kGapFactor·dt are not gaps; longer ones are.
  Series s = Uniform(50);
  s = Without(s, 20.0, 22.0);  // 19 → 22: 3 s = kGapFactor × 1 s
  s = Without(s, 30.0, 33.0);  // 29 → 33: 4 s
  const WindowInfo w = DescribeWindow(s, 0.0, 50.0);
  ASSERT_EQ(w.gaps.size(), 1u);
  EXPECT_NEAR(w.gaps[0].from_s, 29.0, kTimeTol);
}

TEST(DescribeWindow, MissingStretchesAtTheEdgesAreGaps) {
  const Series s = Uniform(100);  // t = 0 … 99
  // Starts 10 s before the first sample.
  const WindowInfo a = DescribeWindow(s, -10.0, 5.0);
  EXPECT_EQ(a.begin, 0u);
  EXPECT_EQ(a.samples, 5u);
  EXPECT_NEAR(a.coverage, 5.0 / 15.0, kCoverageTol);
  ASSERT_EQ(a.gaps.size(), 1u);
  EXPECT_NEAR(a.gaps[0].from_s, -10.0, kTimeTol);
  EXPECT_NEAR(a.gaps[0].to_s, 0.0, kTimeTol);
  // Ends 11 s after the last sample.
  const WindowInfo b = DescribeWindow(s, 95.0, 110.0);
  EXPECT_EQ(b.end, 100u);
  EXPECT_EQ(b.samples, 5u);
  ASSERT_EQ(b.gaps.size(), 1u);
  EXPECT_NEAR(b.gaps[0].from_s, 99.0, kTimeTol);
  EXPECT_NEAR(b.gaps[0].to_s, 110.0, kTimeTol);
  EXPECT_NEAR(b.longest_gap_s, 11.0, kTimeTol);
}

TEST(DescribeWindow, EmptyWindowIsOneGap) {
  const Series s = Uniform(100);
  const WindowInfo w = DescribeWindow(s, 200.0, 300.0);
  EXPECT_EQ(w.begin, 100u);
  EXPECT_EQ(w.end, 100u);
  EXPECT_EQ(w.samples, 0u);
  EXPECT_EQ(w.coverage, 0.0);
  ASSERT_EQ(w.gaps.size(), 1u);
  EXPECT_NEAR(w.longest_gap_s, 100.0, kTimeTol);
  // An inverted window holds nothing.
  const WindowInfo inv = DescribeWindow(s, 50.0, 40.0);
  EXPECT_EQ(inv.samples, 0u);
  EXPECT_EQ(inv.coverage, 0.0);
}

TEST(DescribeWindow, UsesAGivenNominalIntervalAndClampsCoverage) {
  // 10 Hz samples described against a 1 s nominal rate: coverage clamps to 1.
  const Series s = Uniform(1000, 0.1);
  const WindowInfo w = DescribeWindow(s, 0.0, 50.0, 1.0);
  EXPECT_NEAR(w.nominal_interval_s, 1.0, kTimeTol);
  EXPECT_EQ(w.samples, 500u);
  EXPECT_EQ(w.coverage, 1.0);
  // Against 0.05 s (twice the rate): half covered.
  const WindowInfo h = DescribeWindow(s, 0.0, 50.0, 0.05);
  EXPECT_NEAR(h.coverage, 0.5, kCoverageTol);
}

TEST(DescribeWindow, JitterWithinTheGapFactorGivesNoGaps) {
  Series s;
  for (int k = 0; k < 1000; ++k) s.push_back(k + 0.4 * std::sin(k * 1.7), 0, 0);
  const WindowInfo w = DescribeWindow(s, 0.0, 999.0);
  EXPECT_TRUE(w.gaps.empty());
  EXPECT_GT(w.coverage, 0.99);
}

TEST(Slice, CopiesTheWindow) {
  const Series s = Uniform(100);
  const WindowInfo w = DescribeWindow(s, 10.0, 13.0);
  const Series out = Slice(s, w);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(out.t_s[0], 10.0);
  EXPECT_EQ(out.theta_x_deg[2], 12.0);
  EXPECT_EQ(out.theta_y_deg[1], -11.0);
  EXPECT_TRUE(Slice(s, DescribeWindow(s, 500.0, 600.0)).empty());
}

}  // namespace
}  // namespace servodrift::core
