// Simulate → identify round trips against known truth (DOMAIN.md §5).
#include "core/identification.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "core/campaign.h"
#include "core/kinematics.h"
#include "core/simulator.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

// Acceptance figures of issue #2 §4.
constexpr double kResidualStdRelTol = 0.03;  // day-3 std within 3 % of noise
constexpr double kResidualMeanTolArcsec = 1.0;
constexpr double kOmegaRelTol = 3e-5;
constexpr int kSeeds = 10;

// The paper's gyro in the model form (DOMAIN §4), noise as its Table 1.
constexpr double kPaperNoiseInnerArcsec = 2.01;
constexpr double kPaperNoiseOuterArcsec = 7.45;

SamplingOptions PaperSampling(std::uint64_t seed, double rate_hz = 1.0) {
  SamplingOptions s;
  s.days = 3;
  s.rate_hz = rate_hz;
  s.seed = seed;
  s.noise_x_arcsec = kPaperNoiseInnerArcsec;
  s.noise_y_arcsec = kPaperNoiseOuterArcsec;
  return s;
}

// Model-form truth whose t0 is the start of day 2 (the fit window).
ModelFormOptions PaperModel(const SamplingOptions& s) {
  ModelFormOptions m;
  m.t0_unix_s = s.start_unix_s + kSecondsPerDay;
  m.omega_d_rad_s = kEarthRateRadPerS * (1 + 2e-4);
  m.sigma_per_s = 1e-8;
  return m;
}

CampaignResult RunOrDie(const Series& s, Method method = Method::kRefined) {
  CampaignOptions opt;
  opt.fit.method = method;
  Result<CampaignResult> r = RunCampaign(s, opt);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  return r.ok() ? std::move(r).value() : CampaignResult{};
}

void ExpectNoiseFloor(const CampaignResult& r, double noise_x, double noise_y) {
  EXPECT_NEAR(r.evaluation.inner.std_arcsec / noise_x, 1.0, kResidualStdRelTol);
  EXPECT_NEAR(r.evaluation.outer.std_arcsec / noise_y, 1.0, kResidualStdRelTol);
  EXPECT_LT(std::abs(r.evaluation.inner.mean_arcsec), kResidualMeanTolArcsec);
  EXPECT_LT(std::abs(r.evaluation.outer.mean_arcsec), kResidualMeanTolArcsec);
}

TEST(RefinedFit, PaperConeReachesNoiseFloorOnEverySeed) {
  for (int seed = 1; seed <= kSeeds; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const SamplingOptions s = PaperSampling(seed);
    const ModelFormOptions m = PaperModel(s);
    const Series rec = SimulateModelForm(s, m).value();
    const CampaignResult r = RunOrDie(rec);
    EXPECT_NEAR(r.model.omega_d_rad_s.value / m.omega_d_rad_s, 1.0, kOmegaRelTol);
    ExpectNoiseFloor(r, kPaperNoiseInnerArcsec, kPaperNoiseOuterArcsec);
    EXPECT_NEAR(r.model.inner.amplitude_deg.value, m.alpha2_deg, 1e-4);
    EXPECT_NEAR(r.model.outer.amplitude_deg.value, m.beta2_deg, 1e-4);
    EXPECT_NEAR(r.model.inner.offset_deg.value, m.alpha0_deg, 1e-4);
    EXPECT_NEAR(r.model.inner.trend_deg_per_h.value, m.alpha1_deg_per_h, 1e-5);
    EXPECT_TRUE(r.model.diagnostics.converged);
    std::printf("seed %2d  |dwd/wd| %.2e  std %.3f\" / %.3f\"  mean %+.3f\" / %+.3f\"\n", seed,
                std::abs(r.model.omega_d_rad_s.value / m.omega_d_rad_s - 1),
                r.evaluation.inner.std_arcsec, r.evaluation.outer.std_arcsec,
                r.evaluation.inner.mean_arcsec, r.evaluation.outer.mean_arcsec);
  }
}

TEST(PaperMethod, ReproducesItsOneCycleFailure) {
  // DOMAIN §5: one day holds one cycle; the FFT frequency is percent-level
  // off and the day-3 residual is tens of times the noise floor.
  const SamplingOptions s = PaperSampling(1);
  const Series rec = SimulateModelForm(s, PaperModel(s)).value();
  const CampaignResult paper = RunOrDie(rec, Method::kPaper);
  const CampaignResult refined = RunOrDie(rec, Method::kRefined);
  const double omega_err =
      std::abs(paper.model.omega_d_rad_s.value / PaperModel(s).omega_d_rad_s - 1);
  std::printf("paper: |dwd/wd| %.2e  std %.1f\" / %.1f\"\n", omega_err,
              paper.evaluation.inner.std_arcsec, paper.evaluation.outer.std_arcsec);
  EXPECT_GT(omega_err, 1e-3);
  EXPECT_GT(paper.evaluation.inner.std_arcsec, 5 * refined.evaluation.inner.std_arcsec);
}

TEST(RefinedFit, ExactKinematicsRecoversOscillatorAndDrift) {
  for (int seed = 1; seed <= 3; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    SamplingOptions s = PaperSampling(seed);
    s.noise_x_arcsec = 2.0;
    s.noise_y_arcsec = 2.0;
    ServoOptions servo;
    servo.theta_y0_deg = 2.0;
    servo.drift = {0.01, 2e-4, 3e-4, -0.008, -2.5e-4, 1e-4};
    const Series rec = SimulateServo(s, servo).value();
    const CampaignResult r = RunOrDie(rec);
    const Oscillator osc = OscillatorOf(servo.drift);
    EXPECT_NEAR(r.model.omega_d_rad_s.value / osc.omega_d_rad_s, 1.0, kOmegaRelTol);
    ExpectNoiseFloor(r, 2.0, 2.0);
    const DriftFit& d = r.drift;
    std::printf("a0 %.5f±%.5f a1 %.2e±%.1e a2 %.2e±%.1e b0 %.5f±%.5f b1 %.2e±%.1e b2 %.2e±%.1e\n",
                d.a0_deg_per_h.value, d.a0_deg_per_h.se, d.a1_per_h.value, d.a1_per_h.se,
                d.a2_per_h.value, d.a2_per_h.se, d.b0_deg_per_h.value, d.b0_deg_per_h.se,
                d.b1_per_h.value, d.b1_per_h.se, d.b2_per_h.value, d.b2_per_h.se);
    const double kSigmas = 4;
    EXPECT_NEAR(d.a0_deg_per_h.value, servo.drift.a0_deg_per_h, kSigmas * d.a0_deg_per_h.se);
    EXPECT_NEAR(d.a1_per_h.value, servo.drift.a1_per_h, kSigmas * d.a1_per_h.se);
    EXPECT_NEAR(d.a2_per_h.value, servo.drift.a2_per_h, kSigmas * d.a2_per_h.se);
    EXPECT_NEAR(d.b0_deg_per_h.value, servo.drift.b0_deg_per_h, kSigmas * d.b0_deg_per_h.se);
    EXPECT_NEAR(d.b1_per_h.value, servo.drift.b1_per_h, kSigmas * d.b1_per_h.se);
    EXPECT_NEAR(d.b2_per_h.value, servo.drift.b2_per_h, kSigmas * d.b2_per_h.se);
  }
}

}  // namespace
}  // namespace servodrift::core
