// Tests of core/history.h (core/METHOD.md §8): closed forms on equal
// standard errors, then simulated fleets with known truth — the run-to-run
// spread τ recovered, the aging slope recovered with nominal interval
// coverage, and the tests' size on gyros without a run-to-run component.
// Every simulation has a fixed seed.
#include "core/history.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace servodrift::core {
namespace {

constexpr double kClosedFormTol = 1e-9;
constexpr double kDay = 86400.0;

// A binomial proportion's tolerance: 3.5 standard deviations of the
// observed rate when the true rate is p over n trials (a false failure on
// about 1 in 2000 runs if the statistic were exactly nominal — but the
// seeds are fixed, so each test is deterministic).
double BinomialTol(double p, int n) { return 3.5 * std::sqrt(p * (1 - p) / n); }

std::vector<CampaignEstimate> Campaigns(const std::vector<double>& y, const std::vector<double>& se,
                                        const std::vector<double>& t_days = {}) {
  std::vector<CampaignEstimate> c;
  for (std::size_t i = 0; i < y.size(); ++i) {
    c.push_back({t_days.empty() ? 30.0 * kDay * static_cast<double>(i) : t_days[i] * kDay,
                 y[i],
                 se[i],
                 {}});
  }
  return c;
}

// A gyro of k campaigns at irregular times over `span_days`: in-run SEs
// drawn uniformly in [se_lo, se_hi], value = mu + slope·t/30 d + u_i + e_i,
// u_i ~ N(0, τ²), e_i ~ N(0, s_i²); `in_run` > 0 adds that many in-run
// estimates per campaign, mu + u_i + N(0, in_run_sd²).
struct Fleet {
  int k = 12;
  double mu = 0.05;        // °/h, say a0
  double tau = 0.0;        // run-to-run spread
  double slope_30d = 0.0;  // aging, per 30 days
  double se_lo = 0.004, se_hi = 0.012;
  double span_days = 720;
  int in_run = 0;
  double in_run_sd = 0.01;
};

std::vector<CampaignEstimate> Simulate(const Fleet& f, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> se(f.se_lo, f.se_hi);
  std::uniform_real_distribution<double> when(0.0, f.span_days);
  std::normal_distribution<double> z(0.0, 1.0);
  std::vector<CampaignEstimate> c;
  for (int i = 0; i < f.k; ++i) {
    CampaignEstimate e;
    e.time_s = 1.7e9 + when(rng) * kDay;
    e.se = se(rng);
    const double u = f.tau * z(rng);
    const double trend = f.slope_30d * (e.time_s - 1.7e9) / kAgingPeriodS;
    e.value = f.mu + trend + u + e.se * z(rng);
    for (int j = 0; j < f.in_run; ++j) e.in_run.push_back(f.mu + trend + u + f.in_run_sd * z(rng));
    c.push_back(std::move(e));
  }
  return c;
}

TEST(History, EqualStandardErrorsHaveClosedForms) {
  // With s_i = s for all i: Q(τ²) = SS/(s² + τ²), so the Paule–Mandel root
  // is τ² = SS/(k−1) − s², Cochran's Q = SS/s², the mean is the plain mean
  // and the Q-profile bounds are SS/χ² − s².
  const std::vector<double> y = {1.0, 1.3, 0.7, 1.6, 0.9, 1.1};
  const double s = 0.1;
  const auto c = Campaigns(y, std::vector<double>(y.size(), s));
  double mean = 0;
  for (double v : y) mean += v / static_cast<double>(y.size());
  double ss = 0;
  for (double v : y) ss += (v - mean) * (v - mean);
  auto r = EstimateRepeatability(c);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_NEAR(r->mean, mean, kClosedFormTol);
  EXPECT_NEAR(r->q, ss / (s * s), 1e-7);
  EXPECT_EQ(r->q_df, 5);
  EXPECT_NEAR(r->tau2, ss / 5 - s * s, kClosedFormTol);
  EXPECT_NEAR(r->tau, std::sqrt(ss / 5 - s * s), kClosedFormTol);
  EXPECT_NEAR(r->mean_se, std::sqrt((s * s + r->tau2) / 6), kClosedFormTol);
  // χ²_5(0.975) = 12.8325, χ²_5(0.025) = 0.831212 (A&S Table 26.8).
  EXPECT_NEAR(r->tau2_ci_low, ss / 12.832502 - s * s, 1e-6);
  EXPECT_NEAR(r->tau2_ci_high, ss / 0.831212 - s * s, 1e-5);
  EXPECT_LT(r->q_p, 1e-6);
  EXPECT_TRUE(r->run_to_run_significant);
  EXPECT_EQ(r->reading, "turn-on repeatability dominates");
  // REML information of τ² with equal weights: tr(P²) = (k−1)/(s²+τ²)².
  EXPECT_NEAR(r->tau2_se, std::sqrt(2.0 / 5) * (s * s + r->tau2), kClosedFormTol);
}

TEST(History, HomogeneousDataGiveZeroTau) {
  const auto c = Campaigns({1.00, 1.01, 0.99, 1.00}, {0.05, 0.05, 0.04, 0.06});
  auto r = EstimateRepeatability(c);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->tau2, 0.0);
  // Q(0) ≈ 0.11 lies below even χ²_3(0.025) = 0.216: both Q-profile bounds
  // are 0 (the data scatter less than their SEs say).
  EXPECT_LT(r->q, 0.216);
  EXPECT_EQ(r->tau2_ci_low, 0.0);
  EXPECT_EQ(r->tau2_ci_high, 0.0);
  // A little more scatter: Q(0) = 0.71 between the quantiles, the upper bound > 0.
  auto wider = EstimateRepeatability(Campaigns({1.00, 1.02, 0.97, 1.01}, {0.05, 0.05, 0.04, 0.06}));
  ASSERT_TRUE(wider.ok());
  EXPECT_EQ(wider->tau2, 0.0);
  EXPECT_EQ(wider->tau2_ci_low, 0.0);
  EXPECT_GT(wider->tau2_ci_high, 0.0);
  EXPECT_EQ(r->i2, 0.0);
  EXPECT_GT(r->q_p, 0.5);
  EXPECT_FALSE(r->run_to_run_significant);
  EXPECT_EQ(r->reading, "consistent with in-run scatter");
}

TEST(History, TrendOnEqualErrorsIsOrdinaryLeastSquares) {
  // Exactly linear data: the slope is exact, τ² = 0 and the residual Q = 0,
  // so the Hartung–Knapp factor max(1, q) = 1 and slope_se = s/√Σ(x−x̄)².
  const std::vector<double> t_days = {0, 30, 75, 150, 300};
  std::vector<double> y;
  for (double t : t_days) y.push_back(2.0 + 0.01 * t / 30.0);
  const double s = 0.02;
  auto a = EstimateAging(Campaigns(y, std::vector<double>(5, s), t_days));
  ASSERT_TRUE(a.ok()) << a.error().message;
  EXPECT_NEAR(a->slope, 0.01, kClosedFormTol);
  EXPECT_EQ(a->tau2, 0.0);
  double xm = 0;
  for (double t : t_days) xm += t / 30.0 / 5;
  double sxx = 0;
  for (double t : t_days) sxx += (t / 30.0 - xm) * (t / 30.0 - xm);
  EXPECT_NEAR(a->slope_se, s / std::sqrt(sxx), kClosedFormTol);
  EXPECT_EQ(a->df, 3);
  EXPECT_NEAR(a->at_ref, 2.0 + 0.01 * xm, kClosedFormTol);
}

TEST(History, FlagsSlopeAndJumpsOverTheirLimits) {
  // Times out of order on purpose: jumps are between consecutive campaigns
  // in time. Sorted: 1.00 (day 0), 1.02 (day 30), 1.20 (day 60), 1.22 (day 90).
  const auto c = Campaigns({1.20, 1.00, 1.22, 1.02}, {0.01, 0.01, 0.01, 0.01}, {60, 0, 90, 30});
  auto a = EstimateAging(c, AgingLimits{0.05, 0.1});
  ASSERT_TRUE(a.ok());
  EXPECT_NEAR(a->max_abs_jump, 0.18, 1e-12);
  EXPECT_EQ(a->max_jump_index, 2);
  EXPECT_TRUE(a->jump_exceeds);
  ASSERT_EQ(a->jumps_over_limit.size(), 1u);
  EXPECT_EQ(a->jumps_over_limit[0], 2);
  EXPECT_GT(a->slope, 0.05);
  EXPECT_TRUE(a->slope_exceeds);
  auto loose = EstimateAging(c, AgingLimits{1.0, 1.0});
  ASSERT_TRUE(loose.ok());
  EXPECT_FALSE(loose->slope_exceeds);
  EXPECT_FALSE(loose->jump_exceeds);
  auto none = EstimateAging(c);
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->slope_exceeds);
  EXPECT_FALSE(none->jump_exceeds);
}

TEST(History, RejectsBadInput) {
  EXPECT_EQ(EstimateRepeatability(Campaigns({1.0}, {0.1})).error().code,
            servodrift::core::ErrorCode::kTooFewCampaigns);
  EXPECT_EQ(EstimateAging(Campaigns({1.0, 2.0}, {0.1, 0.1})).error().code,
            servodrift::core::ErrorCode::kTooFewCampaigns);
  EXPECT_EQ(EstimateRepeatability(Campaigns({1.0, 2.0}, {0.1, 0.0})).error().code,
            servodrift::core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(EstimateRepeatability(Campaigns({1.0, NAN}, {0.1, 0.1})).error().code,
            servodrift::core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(EstimateAging(Campaigns({1, 2, 3}, {0.1, 0.1, 0.1}, {5, 5, 5})).error().code,
            servodrift::core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(EstimateRepeatability(Campaigns({1, 2}, {0.1, 0.1}), 1.5).error().code,
            servodrift::core::ErrorCode::kInvalidArgument);
}

// A fleet of gyros whose a0 moves between turn-ons by τ = 0.02 °/h, with
// in-run SEs of 0.004–0.012 °/h, 12 campaigns each.
TEST(History, RecoversTurnOnSpreadOverManySeeds) {
  constexpr int kGyros = 600;
  // The Paule–Mandel τ² is close to unbiased: the fleet mean of τ̂² within
  // 8 % of τ² (its sampling SD per gyro is ≈ √(2/11) ≈ 43 % of τ², so the
  // mean's is ≈ 1.8 %); the median τ̂ within 8 % of τ.
  constexpr double kTau2MeanRelTol = 0.08;
  constexpr double kTauMedianRelTol = 0.08;
  Fleet f;
  f.tau = 0.02;
  std::mt19937_64 rng(20261218);
  double tau2_sum = 0;
  std::vector<double> taus;
  int tau2_covered = 0;
  int mean_covered = 0;
  int detected = 0;
  for (int g = 0; g < kGyros; ++g) {
    auto r = EstimateRepeatability(Simulate(f, rng));
    ASSERT_TRUE(r.ok());
    tau2_sum += r->tau2;
    taus.push_back(r->tau);
    tau2_covered += r->tau2_ci_low <= f.tau * f.tau && f.tau * f.tau <= r->tau2_ci_high;
    mean_covered += r->mean_ci_low <= f.mu && f.mu <= r->mean_ci_high;
    detected += r->run_to_run_significant;
  }
  std::sort(taus.begin(), taus.end());
  EXPECT_NEAR(tau2_sum / kGyros, f.tau * f.tau, kTau2MeanRelTol * f.tau * f.tau);
  EXPECT_NEAR(taus[kGyros / 2], f.tau, kTauMedianRelTol * f.tau);
  // The Q-profile interval is exact for known s_i: coverage 95 %.
  EXPECT_NEAR(static_cast<double>(tau2_covered) / kGyros, 0.95, BinomialTol(0.95, kGyros));
  // Hartung–Knapp interval of the mean: nominal or a little above.
  const double mean_cov = static_cast<double>(mean_covered) / kGyros;
  EXPECT_GE(mean_cov, 0.95 - BinomialTol(0.95, kGyros));
  EXPECT_LE(mean_cov, 0.99);
  // τ = 0.02 against s ≤ 0.012 over 12 campaigns is found nearly always.
  EXPECT_GE(static_cast<double>(detected) / kGyros, 0.97);
}

// The same with in-run estimates (three disjoint day windows per campaign):
// the ANOVA F-test decides and its τ² is unbiased too.
TEST(History, AnovaFTestFindsTurnOnSpread) {
  constexpr int kGyros = 400;
  constexpr double kTau2MeanRelTol = 0.1;
  Fleet f;
  f.tau = 0.02;
  f.in_run = 3;
  f.in_run_sd = 0.015;
  std::mt19937_64 rng(7);
  double tau2_sum = 0;
  int detected = 0;
  for (int g = 0; g < kGyros; ++g) {
    auto r = EstimateRepeatability(Simulate(f, rng));
    ASSERT_TRUE(r.ok());
    ASSERT_TRUE(r->f_test.has_value());
    EXPECT_EQ(r->f_test->groups, 12);
    EXPECT_EQ(r->f_test->samples, 36);
    EXPECT_EQ(r->p, r->f_test->p);
    tau2_sum += r->f_test->tau2;
    detected += r->run_to_run_significant;
  }
  EXPECT_NEAR(tau2_sum / kGyros, f.tau * f.tau, kTau2MeanRelTol * f.tau * f.tau);
  // The F-test's power here: MS_b/MS_w ~ (1 + 3τ²/σ²) F(11, 24) = 6.33 F, so
  // P(F > F_0.05(11, 24)/6.33) = 0.964; at least 0.93 over 400 seeds.
  EXPECT_GE(static_cast<double>(detected) / kGyros, 0.93);
}

// Gyros without a run-to-run component: each test at α = 0.05 rejects in
// 5 % of them, within the binomial tolerance, over 2000 seeds.
TEST(History, TestSizeWithoutRunToRunComponent) {
  constexpr int kGyros = 2000;
  constexpr double kAlpha = 0.05;
  Fleet f;  // tau = 0
  Fleet fi = f;
  fi.in_run = 3;
  std::mt19937_64 rng(42);
  int q_rejects = 0;
  int f_rejects = 0;
  int slope_rejects = 0;
  for (int g = 0; g < kGyros; ++g) {
    const auto c = Simulate(f, rng);
    auto r = EstimateRepeatability(c, kAlpha);
    ASSERT_TRUE(r.ok());
    q_rejects += r->run_to_run_significant;
    auto a = EstimateAging(c, {}, kAlpha);
    ASSERT_TRUE(a.ok());
    slope_rejects += a->p < kAlpha;
    auto ri = EstimateRepeatability(Simulate(fi, rng), kAlpha);
    ASSERT_TRUE(ri.ok());
    f_rejects += ri->run_to_run_significant;
  }
  const double tol = BinomialTol(kAlpha, kGyros);
  EXPECT_NEAR(static_cast<double>(q_rejects) / kGyros, kAlpha, tol) << "Cochran Q";
  EXPECT_NEAR(static_cast<double>(f_rejects) / kGyros, kAlpha, tol) << "ANOVA F";
  // The slope test with Hartung–Knapp's max(1, q) is exact only in the
  // limit; without a run-to-run component it may be conservative, never
  // liberal beyond the tolerance.
  const double slope_rate = static_cast<double>(slope_rejects) / kGyros;
  EXPECT_LE(slope_rate, kAlpha + tol) << "slope";
  EXPECT_GE(slope_rate, 0.01) << "slope";
}

// A gyro that ages by 0.003 °/h per 30 days over two years, with a
// run-to-run spread of 0.01 °/h, 10 campaigns: the slope is recovered and
// its 95 % interval covers the truth at the nominal rate over 400 seeds.
TEST(History, AgingSlopeRecoveredWithNominalCoverage) {
  constexpr int kGyros = 400;
  // Bias of the fleet-mean slope: within 3 standard errors of that mean.
  constexpr double kBiasInSe = 3.0;
  Fleet f;
  f.k = 10;
  f.tau = 0.01;
  f.slope_30d = 0.003;
  std::mt19937_64 rng(1234);
  int covered = 0;
  double sum = 0;
  double sum2 = 0;
  int flagged = 0;
  for (int g = 0; g < kGyros; ++g) {
    auto a = EstimateAging(Simulate(f, rng), AgingLimits{0.0015, std::nullopt});
    ASSERT_TRUE(a.ok());
    covered += a->slope_ci_low <= f.slope_30d && f.slope_30d <= a->slope_ci_high;
    sum += a->slope;
    sum2 += a->slope * a->slope;
    flagged += a->slope_exceeds;
  }
  const double mean = sum / kGyros;
  const double sd = std::sqrt(sum2 / kGyros - mean * mean);
  EXPECT_NEAR(mean, f.slope_30d, kBiasInSe * sd / std::sqrt(kGyros));
  EXPECT_NEAR(static_cast<double>(covered) / kGyros, 0.95, BinomialTol(0.95, kGyros));
  // A true slope of twice the limit is flagged on most gyros.
  EXPECT_GE(flagged, kGyros * 8 / 10);
}

}  // namespace
}  // namespace servodrift::core

namespace servodrift::core {
namespace {

// The random-effects mean's interval (μ̂ ± t_{k−1} √(max(1, q)/Σw), the
// modified Hartung–Knapp–Sidik–Jonkman interval with the Paule–Mandel τ²,
// METHOD.md §8.3) on a second seed set, larger than the 600 gyros of
// RecoversTurnOnSpreadOverManySeeds, whose 92.7 % is that sample's noise
// (binomial SD 0.9 %): nominal within the binomial tolerance at k = 12 and
// at k = 5, where the t quantile matters most.
TEST(History, MeanIntervalCoverageOnASecondSeedSet) {
  struct Case {
    int k;
    int gyros;
    std::uint64_t seed;
  };
  for (const Case& cs : {Case{12, 3000, 20261222}, Case{5, 2000, 20261223}}) {
    Fleet f;
    f.k = cs.k;
    f.tau = 0.02;
    std::mt19937_64 rng(cs.seed);
    int covered = 0;
    for (int g = 0; g < cs.gyros; ++g) {
      auto r = EstimateRepeatability(Simulate(f, rng));
      ASSERT_TRUE(r.ok());
      covered += r->mean_ci_low <= f.mu && f.mu <= r->mean_ci_high;
    }
    EXPECT_NEAR(static_cast<double>(covered) / cs.gyros, 0.95, BinomialTol(0.95, cs.gyros))
        << "k = " << cs.k;
  }
}

}  // namespace
}  // namespace servodrift::core
