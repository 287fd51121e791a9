// Tests of core/spc.h (core/METHOD.md §9): the I-MR chart and capability in
// closed form, each Nelson rule on a constructed series (it fires exactly
// where the pattern was planted and nowhere on the in-control base series of
// the same length), and rule 1's false-alarm rate on simulated in-control
// processes against the theoretical 0.27 % per point. Fixed seeds.
#include "core/spc.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

namespace servodrift::core {
namespace {

constexpr double kClosedFormTol = 1e-12;
constexpr int kLength = 60;

// In control by construction against centre 0, σ 1: sides alternate within
// two points, one point in six is beyond 1σ (-1.2), monotone runs are at most
// three points and the up/down alternation breaks every period.
std::vector<double> Base() {
  static constexpr double kPeriod[] = {0.3, -0.4, -0.2, 0.6, -1.2, 0.1};
  std::vector<double> x(kLength);
  for (int i = 0; i < kLength; ++i) x[static_cast<std::size_t>(i)] = kPeriod[i % 6];
  return x;
}

std::vector<int> Fired(const std::vector<double>& x, int rule) {
  const int rules[] = {rule};
  auto v = NelsonRules(x, 0.0, 1.0, rules);
  EXPECT_TRUE(v.ok());
  if (!v.ok()) return {-1};
  EXPECT_EQ(v->size(), 1u);
  EXPECT_EQ((*v)[0].rule, rule);
  return (*v)[0].indices;
}

TEST(SpcRules, BaseSeriesFiresNoRule) {
  auto v = NelsonRules(Base(), 0.0, 1.0);
  ASSERT_TRUE(v.ok());
  ASSERT_EQ(v->size(), 8u);
  for (const RuleViolation& r : *v) EXPECT_TRUE(r.indices.empty()) << "rule " << r.rule;
}

TEST(SpcRules, Rule1OnePointBeyondThreeSigma) {
  auto x = Base();
  x[30] = 3.5;
  x[40] = -3.2;
  x[50] = 3.0;  // on the limit: not beyond
  EXPECT_EQ(Fired(x, 1), (std::vector<int>{30, 40}));
}

TEST(SpcRules, Rule2NineOnOneSide) {
  auto x = Base();
  for (int i = 30; i <= 38; ++i) x[static_cast<std::size_t>(i)] = -0.5;  // x[29], x[39] above
  EXPECT_EQ(Fired(x, 2), (std::vector<int>{38}));
  x[34] = 0.0;  // a point on the centre breaks the run
  EXPECT_TRUE(Fired(x, 2).empty());
}

TEST(SpcRules, Rule2RunGoingOnFiresAtEachFurtherPoint) {
  auto x = Base();
  for (int i = 32; i <= 42; ++i) x[static_cast<std::size_t>(i)] = 0.5;  // x[31], x[43] below
  EXPECT_EQ(Fired(x, 2), (std::vector<int>{40, 41, 42}));
}

TEST(SpcRules, Rule3SixSteadilyIncreasing) {
  auto x = Base();
  const double up[] = {-0.9, -0.6, -0.3, 0.0, 0.3, 0.6};  // x[29] = 0.1, x[36] = 0.3
  for (int k = 0; k < 6; ++k) x[static_cast<std::size_t>(30 + k)] = up[k];
  EXPECT_EQ(Fired(x, 3), (std::vector<int>{35}));
  for (int k = 0; k < 6; ++k) x[static_cast<std::size_t>(30 + k)] = -up[k];  // decreasing
  // x[29] = 0.1 < 0.9 breaks; x[36] = 0.3 > -0.6 breaks.
  EXPECT_EQ(Fired(x, 3), (std::vector<int>{35}));
}

TEST(SpcRules, Rule4FourteenAlternating) {
  auto x = Base();
  // 29..42 alternate −0.8, 0.8, …; the step into 29 (from −1.2) is up like
  // the first one inside, and x[43] equals x[42]: both ends break.
  for (int k = 0; k < 14; ++k) x[static_cast<std::size_t>(29 + k)] = k % 2 == 0 ? -0.8 : 0.8;
  x[43] = 0.8;
  EXPECT_EQ(Fired(x, 4), (std::vector<int>{42}));
  x[36] = x[35];  // one flat step: two runs of 7 and 7
  EXPECT_TRUE(Fired(x, 4).empty());
}

TEST(SpcRules, Rule5TwoOfThreeBeyondTwoSigma) {
  auto x = Base();
  x[31] = 2.5;
  x[33] = 2.2;  // x[32] = -0.2 between
  x[50] = 2.5;
  x[52] = -2.5;  // opposite sides: no
  EXPECT_EQ(Fired(x, 5), (std::vector<int>{33}));
}

TEST(SpcRules, Rule6FourOfFiveBeyondOneSigma) {
  auto x = Base();
  x[30] = 1.5;
  x[31] = 1.5;
  x[33] = 1.5;
  x[34] = 1.5;  // x[32] = -0.2 between
  EXPECT_EQ(Fired(x, 6), (std::vector<int>{34}));
  x[31] = -1.5;  // three of five on one side
  EXPECT_TRUE(Fired(x, 6).empty());
}

TEST(SpcRules, Rule7FifteenWithinOneSigma) {
  auto x = Base();
  x[34] = -0.5;
  x[40] = -0.5;  // 29..45 within 1σ (x[28], x[46] are -1.2): 17 points
  EXPECT_EQ(Fired(x, 7), (std::vector<int>{43, 44, 45}));
}

TEST(SpcRules, Rule8EightBeyondOneSigmaEitherSide) {
  auto x = Base();
  const double out[] = {1.5, -1.5, -1.6, 1.5, 1.7, -1.5, 1.5, -1.8};
  for (int k = 0; k < 8; ++k) x[static_cast<std::size_t>(30 + k)] = out[k];
  EXPECT_EQ(Fired(x, 8), (std::vector<int>{37}));
  x[33] = 1.0;  // on the 1σ line: within
  EXPECT_TRUE(Fired(x, 8).empty());
}

TEST(SpcRules, UnknownRuleIsAnError) {
  const int rules[] = {1, 9};
  auto v = NelsonRules(Base(), 0.0, 1.0, rules);
  ASSERT_FALSE(v.ok());
  EXPECT_EQ(v.error().code, ErrorCode::kInvalidArgument);
}

TEST(SpcRules, RulesAskedAreAnsweredInOrder) {
  const int rules[] = {5, 1};
  auto v = NelsonRules(Base(), 0.0, 1.0, rules);
  ASSERT_TRUE(v.ok());
  ASSERT_EQ(v->size(), 2u);
  EXPECT_EQ((*v)[0].rule, 5);
  EXPECT_EQ((*v)[1].rule, 1);
  EXPECT_EQ((*v)[1].name, "one point beyond 3 sigma");
}

TEST(SpcChart, ClosedForm) {
  const std::vector<double> x = {1, 3, 2, 6};  // MR 2, 1, 4
  auto c = ComputeImrChart(x);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->n, 4);
  EXPECT_NEAR(c->centre, 3.0, kClosedFormTol);
  EXPECT_NEAR(c->mr_bar, 7.0 / 3.0, kClosedFormTol);
  EXPECT_NEAR(c->sigma_within, 7.0 / 3.0 / 1.128, kClosedFormTol);
  EXPECT_NEAR(c->ucl, 3.0 + 3 * 7.0 / 3.0 / 1.128, kClosedFormTol);
  EXPECT_NEAR(c->lcl, 3.0 - 3 * 7.0 / 3.0 / 1.128, kClosedFormTol);
  EXPECT_NEAR(c->mr_ucl, 3.267 * 7.0 / 3.0, kClosedFormTol);
  EXPECT_NEAR(c->sigma_overall, std::sqrt(14.0 / 3.0), kClosedFormTol);
  EXPECT_EQ(c->mr, (std::vector<double>{2, 1, 4}));
  EXPECT_TRUE(c->mr_above.empty());  // 4 < 3.267 · 7/3 = 7.62
}

TEST(SpcChart, MovingRangeAboveItsLimit) {
  std::vector<double> x(20, 0.0);
  for (std::size_t i = 0; i < x.size(); ++i) x[i] = i % 2 == 0 ? 0.0 : 0.1;
  x[10] = 5.0;  // MR 9 and 10 jump
  auto c = ComputeImrChart(x);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->mr_above, (std::vector<int>{9, 10}));
}

TEST(SpcChart, TooFewOrNonFinite) {
  const std::vector<double> one = {1.0};
  EXPECT_EQ(ComputeImrChart(one).error().code, ErrorCode::kTooFewCampaigns);
  const std::vector<double> bad = {1.0, std::nan("")};
  EXPECT_EQ(ComputeImrChart(bad).error().code, ErrorCode::kNonFinite);
}

TEST(SpcCapability, TwoAndOneSidedClosedForm) {
  std::vector<double> x(10);
  for (std::size_t i = 0; i < x.size(); ++i) x[i] = i % 2 == 0 ? 0.0 : 1.0;  // MR̄ = 1
  auto chart = ComputeImrChart(x);
  ASSERT_TRUE(chart.ok());
  const double sw = 1 / 1.128;
  const double so = std::sqrt(10 * 0.25 / 9);
  auto two = ComputeCapability(*chart, true, -3, true, 3);
  ASSERT_TRUE(two.ok());
  EXPECT_NEAR(two->cp, 6 / (6 * sw), kClosedFormTol);
  EXPECT_NEAR(two->cpk, 2.5 / (3 * sw), kClosedFormTol);  // nearer the upper limit
  EXPECT_NEAR(two->pp, 6 / (6 * so), kClosedFormTol);
  EXPECT_NEAR(two->ppk, 2.5 / (3 * so), kClosedFormTol);
  const double half =
      1.959963984540054 * std::sqrt(1 / (9.0 * 10) + two->cpk * two->cpk / (2.0 * 9));
  EXPECT_NEAR(two->cpk_ci_low, two->cpk - half, 1e-9);
  EXPECT_NEAR(two->cpk_ci_high, two->cpk + half, 1e-9);
  auto lower_only = ComputeCapability(*chart, true, -3, false, 0);
  ASSERT_TRUE(lower_only.ok());
  EXPECT_TRUE(std::isnan(lower_only->cp));
  EXPECT_NEAR(lower_only->cpk, 3.5 / (3 * sw), kClosedFormTol);
}

TEST(SpcCapability, Errors) {
  const std::vector<double> x = {1, 2, 3};
  auto chart = ComputeImrChart(x);
  ASSERT_TRUE(chart.ok());
  EXPECT_EQ(ComputeCapability(*chart, false, 0, false, 0).error().code,
            ErrorCode::kInvalidArgument);
  EXPECT_EQ(ComputeCapability(*chart, true, 3, true, 1).error().code, ErrorCode::kInvalidArgument);
  const std::vector<double> flat = {2, 2, 2};
  auto fc = ComputeImrChart(flat);
  ASSERT_TRUE(fc.ok());
  EXPECT_EQ(ComputeCapability(*fc, false, 0, true, 5).error().code, ErrorCode::kDegenerate);
}

// In control (independent N(0, 1)), chart from the data: rule 1's per-point
// rate is 2Φ(−3) = 0.27 %. 200 series of 1000 points: the binomial SD of the
// rate is 0.012 %; the σ̂ estimated per series adds < 0.01 % of bias. The
// tolerance is 0.05 % (≈ 4 SD).
TEST(SpcRules, Rule1FalseAlarmRateNearTheory) {
  constexpr int kSeries = 200;
  constexpr int kPoints = 1000;
  constexpr double kTheory = 0.0026997960632601866;
  constexpr double kRateTol = 0.0005;
  std::mt19937_64 rng(20261222);
  std::normal_distribution<double> normal(0.0, 1.0);
  long alarms = 0;
  std::vector<double> x(kPoints);
  const int rule1[] = {1};
  for (int s = 0; s < kSeries; ++s) {
    for (double& v : x) v = normal(rng);
    auto chart = ComputeImrChart(x);
    ASSERT_TRUE(chart.ok());
    auto v = NelsonRules(x, chart->centre, chart->sigma_within, rule1);
    ASSERT_TRUE(v.ok());
    alarms += static_cast<long>((*v)[0].indices.size());
  }
  const double rate = static_cast<double>(alarms) / (kSeries * kPoints);
  RecordProperty("rule1_rate_percent", std::to_string(100 * rate));
  EXPECT_NEAR(rate, kTheory, kRateTol);
}

}  // namespace
}  // namespace servodrift::core
