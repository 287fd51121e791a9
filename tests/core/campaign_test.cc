// The whole test procedure on one record (core/campaign.h, core/METHOD.md §1):
// the plan's windows (day 1 discarded, day 2 fitted, day 3 evaluated), the
// simulate → identify → evaluate round trip on a clean record, gyros that
// fail on noise or drift, and records shorter than the plan.
#include "core/campaign.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "core/simulator.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr double kDay = 86400;
// Day-3 residual std within this fraction of the injected white encoder
// noise (as in exact_fit_test.cc: the std of a sample std over a day at 1 Hz
// is 0.24 %, the rest is the extrapolation of the fitted curve).
constexpr double kNoiseStdRelTol = 0.03;
// Drift coefficients recovered within this many of their standard errors
// (core/METHOD.md §4.2; 2-SE coverage ≥ 92.5 % per §4.3).
constexpr double kCoefficientSigmas = 4;
// Window edges: requested times, exact.
constexpr double kEdgeTolS = 1e-6;

// A good gyro: the `servodrift simulate` defaults.
ServoOptions Gyro() {
  ServoOptions o;
  o.drift = {0.01, 0.0, 2e-5, -0.005, -2e-5, 0.0};
  return o;
}

Series Record(double days, double noise_x, double noise_y, std::uint64_t seed = 5) {
  SamplingOptions s;
  s.days = days;
  s.rate_hz = 1;
  s.seed = seed;
  s.noise_x_arcsec = noise_x;
  s.noise_y_arcsec = noise_y;
  return SimulateServo(s, Gyro()).value();
}

const Check* FindCheck(const Acceptance& a, const std::string& name) {
  for (const Check& c : a.checks) {
    if (c.name == name) return &c;
  }
  return nullptr;
}

// The clean 3-day record and its campaign under the default plan, shared by
// the tests that read it (one fit).
class CleanCampaign : public ::testing::Test {
 protected:
  static constexpr double kNoiseX = 2.01, kNoiseY = 7.45;
  static void SetUpTestSuite() {
    record_ = new Series(Record(3, kNoiseX, kNoiseY));
    Result<CampaignResult> r = RunCampaign(*record_, CampaignOptions{});
    ASSERT_TRUE(r.ok()) << r.error().message;
    result_ = new CampaignResult(std::move(r).value());
  }
  static void TearDownTestSuite() {
    delete record_;
    delete result_;
  }
  static Series* record_;
  static CampaignResult* result_;
};
Series* CleanCampaign::record_ = nullptr;
CampaignResult* CleanCampaign::result_ = nullptr;

TEST_F(CleanCampaign, DefaultPlanDiscardsDayOneFitsDayTwoEvaluatesDayThree) {
  ASSERT_NE(result_, nullptr);
  const double t0 = record_->t_s.front();
  const CampaignResult& r = *result_;
  EXPECT_NEAR(r.fit_window.from_s, t0 + kDay, kEdgeTolS);
  EXPECT_NEAR(r.fit_window.to_s, t0 + 2 * kDay, kEdgeTolS);
  EXPECT_NEAR(r.eval_window.from_s, t0 + 2 * kDay, kEdgeTolS);
  EXPECT_NEAR(r.eval_window.to_s, t0 + 3 * kDay, kEdgeTolS);
  EXPECT_EQ(r.robust.warmup_used_h, 24);
  // At 1 Hz each day holds 86400 samples; the fit window's first sample is
  // the first of day 2, the evaluation's last the record's last.
  EXPECT_EQ(r.fit_window.samples, 86400u);
  EXPECT_NEAR(r.fit_window.coverage, 1.0, 1e-9);
  EXPECT_GE(record_->t_s[r.fit_window.begin], t0 + kDay);
  EXPECT_LT(record_->t_s[r.fit_window.begin - 1], t0 + kDay);
  EXPECT_EQ(r.eval_window.begin, r.fit_window.end);
  EXPECT_EQ(r.eval_window.end, record_->size());
  // The evaluation covers day 3 only, every sample of it.
  ASSERT_FALSE(r.evaluation.t_s.empty());
  EXPECT_GE(r.evaluation.t_s.front(), t0 + 2 * kDay);
  EXPECT_LT(r.evaluation.t_s.back(), t0 + 3 * kDay);
  EXPECT_EQ(r.evaluation.inner.n, r.eval_window.samples);
}

TEST_F(CleanCampaign, RoundTripReachesTheInjectedNoiseAndPasses) {
  ASSERT_NE(result_, nullptr);
  const CampaignResult& r = *result_;
  std::printf("day-3 std inner %.4f″ (injected %.2f″), outer %.4f″ (injected %.2f″)\n",
              r.evaluation.inner.std_arcsec, kNoiseX, r.evaluation.outer.std_arcsec, kNoiseY);
  EXPECT_NEAR(r.evaluation.inner.std_arcsec, kNoiseX, kNoiseStdRelTol * kNoiseX);
  EXPECT_NEAR(r.evaluation.outer.std_arcsec, kNoiseY, kNoiseStdRelTol * kNoiseY);
  // The 95 % interval of the residual std holds the injected noise.
  EXPECT_LE(r.evaluation.inner.std_ci_low_arcsec, kNoiseX);
  EXPECT_GE(r.evaluation.inner.std_ci_high_arcsec, kNoiseX);
  EXPECT_LE(r.evaluation.outer.std_ci_low_arcsec, kNoiseY);
  EXPECT_GE(r.evaluation.outer.std_ci_high_arcsec, kNoiseY);

  const DriftCoefficients truth = Gyro().drift;
  const auto expect_recovered = [](const char* name, const Estimate& e, double value) {
    SCOPED_TRACE(name);
    ASSERT_GT(e.se, 0);
    std::printf("  %s: (fit − truth)/SE = %+.2f\n", name, (e.value - value) / e.se);
    EXPECT_NEAR(e.value, value, kCoefficientSigmas * e.se);
  };
  expect_recovered("a0", r.drift.a0_deg_per_h, truth.a0_deg_per_h);
  expect_recovered("a1", r.drift.a1_per_h, truth.a1_per_h);
  expect_recovered("a2", r.drift.a2_per_h, truth.a2_per_h);
  expect_recovered("b0", r.drift.b0_deg_per_h, truth.b0_deg_per_h);
  expect_recovered("b1", r.drift.b1_per_h, truth.b1_per_h);
  expect_recovered("b2", r.drift.b2_per_h, truth.b2_per_h);

  // The SEs come from the identified noise model's sandwich (core/METHOD.md
  // §4.2), not a kernel (HAC) estimate: its bandwidth stays 0.
  EXPECT_EQ(r.model.diagnostics.hac_bandwidth_s, 0);

  EXPECT_EQ(r.acceptance.verdict, Verdict::kPass);
  EXPECT_TRUE(r.acceptance.reasons.empty());
  for (const Check& c : r.acceptance.checks) {
    EXPECT_EQ(c.verdict, Verdict::kPass) << c.name;
  }
}

TEST_F(CleanCampaign, DriftOverItsLimitFails) {
  ASSERT_NE(result_, nullptr);
  // The clean gyro's a0 is 0.01 °/h; a limit of 0.001 °/h is far outside
  // its interval a0 ± 2 SE.
  CampaignOptions opt;
  opt.limits.a0_abs_deg_per_h = 0.001;
  Result<CampaignResult> r = RunCampaign(*record_, opt);
  ASSERT_TRUE(r.ok()) << r.error().message;
  const Check* a0 = FindCheck(r->acceptance, "a0_abs_deg_per_h");
  ASSERT_NE(a0, nullptr);
  EXPECT_EQ(a0->verdict, Verdict::kFail);
  EXPECT_GT(a0->low, a0->limit);
  EXPECT_EQ(r->acceptance.verdict, Verdict::kFail);
  // Same record, so the residual checks still pass.
  const Check* in = FindCheck(r->acceptance, "residual_std_inner_arcsec");
  ASSERT_NE(in, nullptr);
  EXPECT_EQ(in->verdict, Verdict::kPass);
}

TEST(Campaign, NoisyGyroFailsOnTheResidualStd) {
  // Outer-axis noise 12″ against the default limit of 8.64″.
  Result<CampaignResult> r = RunCampaign(Record(3, 2.01, 12), CampaignOptions{});
  ASSERT_TRUE(r.ok()) << r.error().message;
  const Check* out = FindCheck(r->acceptance, "residual_std_outer_arcsec");
  ASSERT_NE(out, nullptr);
  EXPECT_EQ(out->verdict, Verdict::kFail);
  EXPECT_GT(out->low, out->limit);
  const Check* in = FindCheck(r->acceptance, "residual_std_inner_arcsec");
  ASSERT_NE(in, nullptr);
  EXPECT_EQ(in->verdict, Verdict::kPass);
  EXPECT_EQ(r->acceptance.verdict, Verdict::kFail);
}

TEST(Campaign, RecordsShorterThanThePlanAreErrors) {
  const auto code = [](const Result<CampaignResult>& r) {
    return r.ok() ? std::string("ok") : std::string(ErrorCodeName(r.error().code));
  };
  // Two days: the fit window is full, the evaluation window (day 3) empty.
  EXPECT_EQ(code(RunCampaign(Record(2, 2.01, 7.45), CampaignOptions{})), "empty_window");
  // 28 h: the fit window holds 4 h, below the 6 h the identification needs.
  EXPECT_EQ(code(RunCampaign(Record(28.0 / 24, 2.01, 7.45), CampaignOptions{})),
            "window_too_short");
  // Nothing at all, and a plan that is not one.
  EXPECT_EQ(code(RunCampaign(Series{}, CampaignOptions{})), "empty_input");
  CampaignOptions bad;
  bad.plan.fit_h = 0;
  EXPECT_EQ(code(RunCampaign(Record(28.0 / 24, 0, 0), bad)), "bad_plan");
}

TEST(Campaign, AShorterPlanPlacesItsWindowsFromTheFirstSample) {
  // warm-up 6 h, fit 12 h, evaluation 6 h on a 1-day record.
  CampaignOptions opt;
  opt.plan.warmup_h = 6;
  opt.plan.fit_h = 12;
  opt.plan.eval_h = 6;
  const Series rec = Record(1, 2.01, 7.45);
  Result<CampaignResult> r = RunCampaign(rec, opt);
  ASSERT_TRUE(r.ok()) << r.error().message;
  const double t0 = rec.t_s.front();
  EXPECT_NEAR(r->fit_window.from_s, t0 + 6 * 3600, kEdgeTolS);
  EXPECT_NEAR(r->fit_window.to_s, t0 + 18 * 3600, kEdgeTolS);
  EXPECT_NEAR(r->eval_window.from_s, t0 + 18 * 3600, kEdgeTolS);
  EXPECT_NEAR(r->eval_window.to_s, t0 + 24 * 3600, kEdgeTolS);
  EXPECT_EQ(r->fit_window.samples, 12u * 3600);
  EXPECT_EQ(r->evaluation.inner.n, 6u * 3600);
}

}  // namespace
}  // namespace servodrift::core
