// Early verdict (core/early_verdict.h, core/METHOD.md §10): its contract on
// small synthetic cases, and the early-verdict figures on held-out simulated
// campaigns (seeds 90001… and 91001…, not used while developing it; the full
// table is tests/bench/early_verdict_bench.cc).
#include "core/early_verdict.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "core/identification.h"
#include "support/early_campaigns.h"

namespace servodrift::core {
namespace {

// A flat "fit": the nominal curve is 0, no extrapolation error.
ModelFit FlatFit(double t0) {
  ModelFit f;
  f.t0_unix_s = t0;
  f.coordinates = Coordinates::kAngles;
  f.omega_d_rad_s.value = 7.29e-5;
  return f;
}

Series WhiteSeries(double t0, std::size_t n, double dt, double sigma_arcsec, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> z(0, sigma_arcsec / kArcsecPerDeg);
  Series s;
  for (std::size_t i = 0; i < n; ++i) s.push_back(t0 + dt * static_cast<double>(i), z(rng), z(rng));
  return s;
}

TEST(EarlyVerdict, RejectsBadInput) {
  const ModelFit fit = FlatFit(0);
  EarlyPrediction pred;
  pred.model = &fit;
  const Series s = WhiteSeries(1000, 100, 1, 2, 1);
  Limits lim;
  EXPECT_EQ(ComputeEarlyVerdict({}, s, 1000, 2000, 1, lim).error().code, ErrorCode::kBadOption);
  EXPECT_EQ(ComputeEarlyVerdict(pred, s, 2000, 1000, 1, lim).error().code, ErrorCode::kBadOption);
  EXPECT_EQ(ComputeEarlyVerdict(pred, s, 1000, 2000, 0, lim).error().code, ErrorCode::kBadOption);
  EarlyVerdictOptions o;
  o.stop_probability = 1.5;
  EXPECT_EQ(ComputeEarlyVerdict(pred, s, 1000, 2000, 1, lim, o).error().code,
            ErrorCode::kBadOption);
  const Series few = WhiteSeries(1000, 10, 1, 2, 1);
  EXPECT_EQ(ComputeEarlyVerdict(pred, few, 1000, 2000, 1, lim).error().code,
            ErrorCode::kWindowTooShort);
}

// White residuals at half the limit, 20 % of the window seen: the predicted
// end-of-window std is the std so far within its interval, which is narrow,
// and P(fail) is 0. Twice the limit: P(fail) 1, stop recommended.
TEST(EarlyVerdict, WhiteResidualsFarFromTheLimit) {
  const double t0 = 1e9;
  const ModelFit fit = FlatFit(t0);
  EarlyPrediction pred;
  pred.model = &fit;
  Limits lim;
  lim.residual_std_inner_arcsec = lim.residual_std_outer_arcsec = 8;
  const Series quiet = WhiteSeries(t0, 2000, 1, 4, 2);
  Result<EarlyVerdict> v = ComputeEarlyVerdict(pred, quiet, t0, t0 + 10000, 1, lim);
  ASSERT_TRUE(v.ok()) << v.error().message;
  EXPECT_NEAR(v->evaluated_fraction, 0.2, 1e-3);
  EXPECT_NEAR(v->inner.std_so_far, 4, 0.3);
  EXPECT_NEAR(v->inner.predicted, v->inner.std_so_far, 0.1);
  EXPECT_LT(v->inner.pi_low, v->inner.predicted);
  EXPECT_GT(v->inner.pi_high, v->inner.predicted);
  EXPECT_LT(v->inner.pi_high - v->inner.pi_low, 0.5);
  EXPECT_NEAR(v->inner.expected_total, 10000, 2);
  EXPECT_EQ(v->p_fail, 0);
  EXPECT_FALSE(v->at_risk);
  EXPECT_FALSE(v->stop_recommended);

  const Series loud = WhiteSeries(t0, 2000, 1, 16, 3);
  v = ComputeEarlyVerdict(pred, loud, t0, t0 + 10000, 1, lim);
  ASSERT_TRUE(v.ok());
  EXPECT_EQ(v->p_fail, 1);
  EXPECT_TRUE(v->at_risk);
  EXPECT_TRUE(v->stop_recommended);
  // Never before the minimum share of the window.
  EarlyVerdictOptions o;
  o.min_fraction = 0.5;
  v = ComputeEarlyVerdict(pred, loud, t0, t0 + 10000, 1, lim, o);
  ASSERT_TRUE(v.ok());
  EXPECT_TRUE(v->at_risk);
  EXPECT_FALSE(v->stop_recommended);
}

// The end of the window: nothing left to come, the prediction is the
// window's std itself and P(fail) is 0 or 1.
TEST(EarlyVerdict, CompleteWindowIsTheFinalStd) {
  const double t0 = 1e9;
  const ModelFit fit = FlatFit(t0);
  EarlyPrediction pred;
  pred.model = &fit;
  Limits lim;
  lim.residual_std_inner_arcsec = 5;
  lim.residual_std_outer_arcsec = 50;
  const Series s = WhiteSeries(t0, 1000, 1, 6, 4);
  Result<EarlyVerdict> v = ComputeEarlyVerdict(pred, s, t0, t0 + 1000, 1, lim);
  ASSERT_TRUE(v.ok());
  EXPECT_DOUBLE_EQ(v->evaluated_fraction, 1);
  EXPECT_NEAR(v->inner.predicted, v->inner.std_so_far, 1e-9);
  EXPECT_NEAR(v->inner.pi_high, v->inner.pi_low, 1e-9);
  EXPECT_EQ(v->inner.p_fail, 1);
  EXPECT_EQ(v->outer.p_fail, 0);
  EXPECT_EQ(v->p_fail, 1);
}

// Same data, same answer (fixed seed).
TEST(EarlyVerdict, Deterministic) {
  const double t0 = 1e9;
  const ModelFit fit = FlatFit(t0);
  EarlyPrediction pred;
  pred.model = &fit;
  const Series s = WhiteSeries(t0, 3000, 1, 4, 5);
  Limits lim;
  // Just above the std so far: the outcome is uncertain.
  const double s_n = ComputeEarlyVerdict(pred, s, t0, t0 + 6000, 1, lim).value().inner.std_so_far;
  lim.residual_std_inner_arcsec = lim.residual_std_outer_arcsec = 1.01 * s_n;
  const EarlyVerdict a = ComputeEarlyVerdict(pred, s, t0, t0 + 6000, 1, lim).value();
  const EarlyVerdict b = ComputeEarlyVerdict(pred, s, t0, t0 + 6000, 1, lim).value();
  EXPECT_EQ(a.p_fail, b.p_fail);
  EXPECT_EQ(a.inner.predicted, b.inner.predicted);
  EXPECT_GT(a.inner.p_fail, 0);  // near the limit: neither 0 nor 1
  EXPECT_LT(a.inner.p_fail, 1);
}

// Held-out campaigns: 40 passing gyros (white noise 2–5″, limit 8.64″,
// angle random walk up to 0.5″/√h) and 20 failing ones (one axis 1.2–2× the
// limit), 60 s samples, checkpoints every 4 h of the evaluation window
// (tests/bench/early_verdict_figures.cc: more gyros, every hour). Each gyro
// is scored against its own end-of-window std. Asserted: no more than one
// false alarm (stop recommended although the final std passes) at
// P ≥ 0.99; failing gyros called at the first checkpoint past the minimum
// share (4 h) in most cases and all before the end; the 95 % prediction
// intervals hold the final std at most checkpoints (measured 0.83–0.88 on
// the bench's 180 gyros: below nominal, see core/METHOD.md §10.4).
TEST(EarlyVerdict, HeldOutCampaigns) {
  testing::EarlyCampaignOptions o;
  o.step_h = 4;
  std::mt19937_64 rng(424242);
  std::uniform_real_distribution<double> u(0, 1);
  int passing = 0, false_alarms = 0, failing = 0, called = 0, intervals = 0, covered = 0;
  std::vector<double> call_h;
  for (int i = 0; i < 60; ++i) {
    testing::EarlyGyro g;
    g.white_y_arcsec = 2 + 3 * u(rng);
    g.arw_arcsec_per_sqrt_h = 0.5 * u(rng);
    if (i < 40) {
      g.seed = 90001 + static_cast<std::uint64_t>(i);
      g.white_x_arcsec = 2 + 3 * u(rng);
    } else {
      g.seed = 91001 + static_cast<std::uint64_t>(i);
      g.white_x_arcsec = o.limit_arcsec * (1.2 + 0.8 * u(rng));
    }
    const testing::EarlyOutcome r = testing::RunEarlyCampaign(g, o);
    ASSERT_TRUE(r.ok) << "seed " << g.seed;
    intervals += r.intervals;
    covered += r.intervals_covered;
    if (r.truly_fails) {
      ++failing;
      if (r.called_h) {
        ++called;
        call_h.push_back(*r.called_h);
      }
    } else {
      ++passing;
      if (r.called_h) ++false_alarms;
    }
  }
  std::sort(call_h.begin(), call_h.end());
  const double median = call_h.empty() ? 24 : call_h[call_h.size() / 2];
  const double coverage = static_cast<double>(covered) / intervals;
  std::printf(
      "passing %d, false alarms %d (95%% Wilson upper %.3f); failing %d, called %d, median %.0f "
      "h; interval coverage %.3f\n",
      passing, false_alarms, testing::WilsonUpper(false_alarms, passing), failing, called, median,
      coverage);
  EXPECT_GE(passing, 38);  // a passing draw may end above its limit (then it is failing)
  EXPECT_GE(failing, 20);
  EXPECT_LE(false_alarms, 1);
  EXPECT_EQ(called, failing);
  EXPECT_LE(median, 4);
  EXPECT_GE(coverage, 0.8);
}

}  // namespace
}  // namespace servodrift::core
