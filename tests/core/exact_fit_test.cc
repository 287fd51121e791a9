// Exact-kinematics prediction (core/METHOD.md §5.4): simulate → identify
// round trips with known truth on cones up to 10° half-angle.
#include "core/exact_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "core/campaign.h"
#include "core/simulator.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

// Noise-free day-3 rms of the exact prediction (arcsec).
constexpr double kNoiseFreeRmsArcsec = 0.1;
// Day-3 std within this fraction of the injected white encoder noise.
constexpr double kNoiseStdRelTol = 0.03;
// Integrator: RK4 at the default step against the simulator's RK4 at 10 s.
constexpr double kIntegratorArcsec = 1e-3;
// Coefficients recovered within this many of the drift fit's standard errors.
constexpr double kCoefficientSigmas = 4;
// Noise-free coefficients: absolute tolerance, °/h and 1/h.
constexpr double kNoiseFreeCoefficientTol = 1e-6;

// A good gyro: the `servodrift simulate` defaults.
ServoOptions GoodGyro(double theta_x0_deg, double theta_y0_deg) {
  ServoOptions o;
  o.drift = {0.01, 0.0, 2e-5, -0.005, -2e-5, 0.0};
  o.theta_x0_deg = theta_x0_deg;
  o.theta_y0_deg = theta_y0_deg;
  return o;
}

SamplingOptions Sampling(std::uint64_t seed, double noise_x, double noise_y) {
  SamplingOptions s;
  s.days = 3;
  s.rate_hz = 1;
  s.seed = seed;
  s.noise_x_arcsec = noise_x;
  s.noise_y_arcsec = noise_y;
  return s;
}

CampaignResult RunOrDie(const Series& s, Method method = Method::kRefined) {
  CampaignOptions opt;
  opt.fit.method = method;
  Result<CampaignResult> r = RunCampaign(s, opt);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  return r.ok() ? std::move(r).value() : CampaignResult{};
}

double Rms(const ResidualStats& s) {
  const double n = static_cast<double>(s.n);
  return n > 0
             ? std::sqrt(s.std_arcsec * s.std_arcsec * (n - 1) / n + s.mean_arcsec * s.mean_arcsec)
             : 0.0;
}

struct Cone {
  double x0, y0;
};
const std::vector<Cone> kCones = {{0, 0.5}, {0, 5}, {0, 8}, {0, 10}, {5, 8}};

TEST(ExactFit, IntegratorMatchesTheServoSimulator) {
  const ServoOptions g = GoodGyro(5, 8);
  const Series rec = SimulateServo(Sampling(1, 0, 0), g).value();
  ExactState st;
  st.t0_unix_s = rec.t_s.front();
  st.theta_x0_deg = g.theta_x0_deg;
  st.theta_y0_deg = g.theta_y0_deg;
  st.drift = g.drift;
  const ExactTrajectory tr = IntegrateExact(st, rec.t_s, ExactFitOptions{}.step_s);
  double worst = 0;
  for (std::size_t i = 0; i < rec.size(); ++i) {
    worst = std::max(worst, std::abs(rec.theta_x_deg[i] - tr.theta_x_deg[i]) * kArcsecPerDeg);
    worst = std::max(worst, std::abs(rec.theta_y_deg[i] - tr.theta_y_deg[i]) * kArcsecPerDeg);
  }
  std::printf("max |simulator − IntegrateExact| over 3 days: %.2e″\n", worst);
  EXPECT_LT(worst, kIntegratorArcsec);
}

TEST(ExactFit, NoiseFreeLargeConesPredictDayThree) {
  std::printf(
      "cone θx0,θy0 (°)  paper-form day-3 std in/out (″)  exact day-3 rms in/out (″)  it\n");
  for (const Cone& c : kCones) {
    SCOPED_TRACE("cone " + std::to_string(c.x0) + ", " + std::to_string(c.y0));
    const ServoOptions g = GoodGyro(c.x0, c.y0);
    const CampaignResult r = RunOrDie(SimulateServo(Sampling(1, 0, 0), g).value());
    ASSERT_TRUE(r.exact.has_value()) << (r.exact_error ? r.exact_error->message : "");
    EXPECT_TRUE(r.exact->converged);
    EXPECT_TRUE(r.verdict_from_exact);
    const double rx = Rms(r.exact_evaluation.inner), ry = Rms(r.exact_evaluation.outer);
    std::printf("  %4.1f, %4.1f        %9.4f / %9.4f            %.2e / %.2e     %d\n", c.x0, c.y0,
                r.evaluation.inner.std_arcsec, r.evaluation.outer.std_arcsec, rx, ry,
                r.exact->iterations);
    EXPECT_LT(rx, kNoiseFreeRmsArcsec);
    EXPECT_LT(ry, kNoiseFreeRmsArcsec);
    const DriftCoefficients& d = r.exact->state.drift;
    EXPECT_NEAR(d.a0_deg_per_h, g.drift.a0_deg_per_h, kNoiseFreeCoefficientTol);
    EXPECT_NEAR(d.a1_per_h, g.drift.a1_per_h, kNoiseFreeCoefficientTol);
    EXPECT_NEAR(d.a2_per_h, g.drift.a2_per_h, kNoiseFreeCoefficientTol);
    EXPECT_NEAR(d.b0_deg_per_h, g.drift.b0_deg_per_h, kNoiseFreeCoefficientTol);
    EXPECT_NEAR(d.b1_per_h, g.drift.b1_per_h, kNoiseFreeCoefficientTol);
    EXPECT_NEAR(d.b2_per_h, g.drift.b2_per_h, kNoiseFreeCoefficientTol);
    EXPECT_EQ(r.acceptance.verdict, Verdict::kPass);
    // The paper-form curve's misfit of the cone is not model inadequacy
    // when the exact prediction decides (core/METHOD.md §6.4).
    for (const Warning& w : r.warnings) EXPECT_NE(w.code, "model_inadequate") << w.message;
  }
}

TEST(ExactFit, CoarseIntegrationStepIsCaughtByTheTolerance) {
  // Control for the tolerance above: an RK4 step of 2 h (ωh ≈ 0.53; the fit absorbs part of the
  // error) leaves a prediction error above the tolerance on a 10° cone.
  CampaignOptions opt;
  opt.exact.step_s = 7200;
  const Result<CampaignResult> r =
      RunCampaign(SimulateServo(Sampling(1, 0, 0), GoodGyro(0, 10)).value(), opt);
  ASSERT_TRUE(r.ok() && r->exact.has_value());
  std::printf("step 7200 s: exact day-3 rms %.3g″ / %.3g″\n", Rms(r->exact_evaluation.inner),
              Rms(r->exact_evaluation.outer));
  EXPECT_GT(std::max(Rms(r->exact_evaluation.inner), Rms(r->exact_evaluation.outer)),
            kNoiseFreeRmsArcsec);
}

TEST(ExactFit, PaperFormCurveMissesTheLargeConeMotion) {
  // The reason for the exact prediction: noise-free, the paper-form curve's
  // day-3 residual on an 8° cone is arcseconds, far above the exact one.
  const CampaignResult r = RunOrDie(SimulateServo(Sampling(1, 0, 0), GoodGyro(5, 8)).value());
  ASSERT_TRUE(r.exact.has_value());
  EXPECT_GT(std::max(r.evaluation.inner.std_arcsec, r.evaluation.outer.std_arcsec), 1.0);
  EXPECT_LT(Rms(r.exact_evaluation.outer), kNoiseFreeRmsArcsec);
}

TEST(ExactFit, PaperMethodKeepsItsOwnVerdict) {
  // The `paper` method reproduces the paper's procedure, verdict included;
  // its exact block is still computed.
  const Series rec = SimulateServo(Sampling(1, 2.0, 7.5), GoodGyro(5, 8)).value();
  const CampaignResult paper = RunOrDie(rec, Method::kPaper);
  ASSERT_TRUE(paper.exact.has_value());
  EXPECT_TRUE(paper.exact->converged);
  EXPECT_FALSE(paper.verdict_from_exact);
  EXPECT_EQ(paper.acceptance.checks[0].value, paper.evaluation.inner.std_arcsec);
  const CampaignResult refined = RunOrDie(rec);
  EXPECT_TRUE(refined.verdict_from_exact);
  EXPECT_EQ(refined.acceptance.checks[0].value, refined.exact_evaluation.inner.std_arcsec);
}

TEST(ExactFit, ModelFormRecordsKeepThePaperFormVerdict) {
  // The paper-form generator is not a motion of the exact kinematics: there
  // the paper-form curve describes the fit window better and decides.
  std::printf("model-form amplitude (°)  exact day-3 rms in/out (″)  deciding rms in/out (″)\n");
  for (double amp : {0.5, 2.0, 5.0, 8.0, 10.0}) {
    SCOPED_TRACE("amplitude " + std::to_string(amp));
    SamplingOptions s = Sampling(1, 0, 0);
    ModelFormOptions m;
    m.t0_unix_s = s.start_unix_s + kSecondsPerDay;
    m.alpha2_deg = amp;
    m.beta2_deg = amp;
    m.alpha1_deg_per_h = m.beta1_deg_per_h = 0;
    const CampaignResult r = RunOrDie(SimulateModelForm(s, m).value());
    ASSERT_TRUE(r.exact.has_value());
    const Evaluation& decided = r.verdict_from_exact ? r.exact_evaluation : r.evaluation;
    std::printf("  %4.1f                    %.2e / %.2e        %.2e / %.2e (%s)\n", amp,
                Rms(r.exact_evaluation.inner), Rms(r.exact_evaluation.outer), Rms(decided.inner),
                Rms(decided.outer), r.verdict_from_exact ? "exact" : "paper-form");
    EXPECT_LT(Rms(decided.inner), kNoiseFreeRmsArcsec);
    EXPECT_LT(Rms(decided.outer), kNoiseFreeRmsArcsec);
  }
}

TEST(ExactFit, GoodGyroPassesAtItsNoiseFloorOnLargeCones) {
  constexpr double kNoiseX = 2.0, kNoiseY = 7.5;
  std::printf("cone  seed  exact day-3 std in/out (″)  paper-form std in/out (″)  verdict\n");
  for (const Cone& c : kCones) {
    for (std::uint64_t seed = 1; seed <= 3; ++seed) {
      SCOPED_TRACE("cone " + std::to_string(c.x0) + ", " + std::to_string(c.y0) + " seed " +
                   std::to_string(seed));
      const ServoOptions g = GoodGyro(c.x0, c.y0);
      const CampaignResult r = RunOrDie(SimulateServo(Sampling(seed, kNoiseX, kNoiseY), g).value());
      ASSERT_TRUE(r.exact.has_value());
      EXPECT_TRUE(r.exact->converged);
      std::printf("  %4.1f,%4.1f  %llu    %.3f / %.3f             %.3f / %.3f           %s%s\n",
                  c.x0, c.y0, static_cast<unsigned long long>(seed),
                  r.exact_evaluation.inner.std_arcsec, r.exact_evaluation.outer.std_arcsec,
                  r.evaluation.inner.std_arcsec, r.evaluation.outer.std_arcsec,
                  VerdictName(r.acceptance.verdict), r.verdict_from_exact ? " (exact)" : "");
      EXPECT_NEAR(r.exact_evaluation.inner.std_arcsec / kNoiseX, 1.0, kNoiseStdRelTol);
      EXPECT_NEAR(r.exact_evaluation.outer.std_arcsec / kNoiseY, 1.0, kNoiseStdRelTol);
      // On large cones the exact prediction must decide (the paper-form
      // curve's systematic residual is what failed the good gyro).
      if (std::hypot(c.x0, c.y0) >= 5) {
        EXPECT_TRUE(r.verdict_from_exact);
      }
      EXPECT_EQ(r.acceptance.verdict, Verdict::kPass);
      const DriftCoefficients& d = r.exact->state.drift;
      const DriftFit& se = r.drift;
      EXPECT_NEAR(d.a0_deg_per_h, g.drift.a0_deg_per_h, kCoefficientSigmas * se.a0_deg_per_h.se);
      EXPECT_NEAR(d.a1_per_h, g.drift.a1_per_h, kCoefficientSigmas * se.a1_per_h.se);
      EXPECT_NEAR(d.a2_per_h, g.drift.a2_per_h, kCoefficientSigmas * se.a2_per_h.se);
      EXPECT_NEAR(d.b0_deg_per_h, g.drift.b0_deg_per_h, kCoefficientSigmas * se.b0_deg_per_h.se);
      EXPECT_NEAR(d.b1_per_h, g.drift.b1_per_h, kCoefficientSigmas * se.b1_per_h.se);
      EXPECT_NEAR(d.b2_per_h, g.drift.b2_per_h, kCoefficientSigmas * se.b2_per_h.se);
    }
  }
}

TEST(ExactFit, RampingDriftLeavesTheVerdictToThePaperFormCurve) {
  // A ramp of a0 is outside the constant drift model: the exact prediction
  // fits the fit window worse than the paper-form curve (whose trend α1
  // absorbs it) and must not decide; its day-3 residual shows why.
  ServoOptions g = GoodGyro(0, 2);
  g.a0_ramp_deg_per_h_per_day = 0.002;
  const CampaignResult r = RunOrDie(SimulateServo(Sampling(1, 2.0, 7.5), g).value());
  ASSERT_TRUE(r.exact.has_value());
  EXPECT_FALSE(r.verdict_from_exact);
  EXPECT_GT(r.exact_evaluation.inner.std_arcsec, 2 * r.evaluation.inner.std_arcsec);
  EXPECT_EQ(r.acceptance.verdict, Verdict::kPass);
}

TEST(ExactFit, RejectsBadOptionsAndShortWindows) {
  const Series rec = SimulateServo(Sampling(1, 0, 0), GoodGyro(0, 2)).value();
  ExactState st;
  st.t0_unix_s = rec.t_s.front();
  ExactFitOptions bad;
  bad.step_s = 0;
  EXPECT_EQ(FitExact(rec, st, bad).error().name(), "bad_option");
  Series few;
  for (int i = 0; i < 5; ++i) few.push_back(rec.t_s[i * 100], 0, 0);
  EXPECT_EQ(FitExact(few, st).error().name(), "window_too_short");
}

}  // namespace
}  // namespace servodrift::core
