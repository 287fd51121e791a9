// Simulate → identify round trips against known truth (core/METHOD.md §2).
#include "core/identification.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>

#include "core/campaign.h"
#include "core/kinematics.h"
#include "core/simulator.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

// Acceptance figures.
constexpr double kResidualStdRelTol = 0.03;  // day-3 std within 3 % of noise
constexpr double kResidualMeanTolArcsec = 1.0;
constexpr double kOmegaRelTol = 3e-5;
constexpr int kSeeds = 10;

// The paper's gyro in the model form ([WH07] Table 1), noise as its Table 1.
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
  // core/METHOD.md §2: one day holds one cycle; the FFT frequency is percent-level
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

// The joint covariance the early verdict extrapolates with (core/METHOD.md
// §10.2): its diagonal is the squared standard errors, it is symmetric
// positive semi-definite, and it keeps what the standard errors alone lose —
// with t0 at the start of the window, the phase and ωd are strongly
// correlated (the phase at the window's middle is what one day fixes).
TEST(RefinedFit, CurveCovarianceHoldsTheStandardErrors) {
  SamplingOptions s = PaperSampling(7);
  const Series rec = SimulateModelForm(s, PaperModel(s)).value();
  const CampaignResult r = RunOrDie(rec);
  const ModelFit& f = r.model;
  constexpr int kP = CurveParam::kCount;
  ASSERT_EQ(f.curve_covariance.size(), static_cast<std::size_t>(kP * kP));
  const auto c = [&](int i, int j) {
    return f.curve_covariance[static_cast<std::size_t>(i * kP + j)];
  };
  const double se[kP] = {f.inner.offset_deg.se,    f.inner.trend_deg_per_h.se,
                         f.inner.amplitude_deg.se, f.inner.phase_rad.se,
                         f.outer.offset_deg.se,    f.outer.trend_deg_per_h.se,
                         f.outer.amplitude_deg.se, f.outer.phase_rad.se,
                         f.omega_d_rad_s.se,       f.sigma_per_s.se};
  for (int i = 0; i < kP; ++i) {
    EXPECT_NEAR(std::sqrt(c(i, i)) / se[i], 1.0, 1e-9) << "parameter " << i;
    for (int j = 0; j < i; ++j) EXPECT_DOUBLE_EQ(c(i, j), c(j, i));
  }
  Eigen::Matrix<double, kP, kP> m;
  for (int i = 0; i < kP; ++i) {
    for (int j = 0; j < kP; ++j) m(i, j) = c(i, j) / (se[i] * se[j]);
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, kP, kP>> es(m);
  EXPECT_GT(es.eigenvalues().minCoeff(), -1e-9);
  const double corr_inner = m(CurveParam::kInnerPhase, CurveParam::kOmegaD);
  const double corr_outer = m(CurveParam::kOuterPhase, CurveParam::kOmegaD);
  std::printf("corr(phase, omega_d): inner %.3f outer %.3f\n", corr_inner, corr_outer);
  EXPECT_GT(std::abs(corr_inner), 0.5);
  EXPECT_GT(std::abs(corr_outer), 0.5);

  CampaignOptions paper;
  paper.fit.method = Method::kPaper;
  const Result<CampaignResult> p = RunCampaign(rec, paper);
  ASSERT_TRUE(p.ok()) << p.error().message;
  EXPECT_TRUE(p->model.curve_covariance.empty());
}

TEST(RefinedFit, BurstGapsOfTenPercent) {
  for (int seed = 1; seed <= 3; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    SamplingOptions s = PaperSampling(seed);
    s.gap_fraction = 0.10;
    s.gap_mean_s = 1800;
    s.jitter_s = 0.05;
    const ModelFormOptions m = PaperModel(s);
    const CampaignResult r = RunOrDie(SimulateModelForm(s, m).value());
    EXPECT_NEAR(r.fit_window.coverage, 0.9, 0.05);
    EXPECT_FALSE(r.fit_window.gaps.empty());
    EXPECT_NEAR(r.model.omega_d_rad_s.value / m.omega_d_rad_s, 1.0, kOmegaRelTol);
    ExpectNoiseFloor(r, kPaperNoiseInnerArcsec, kPaperNoiseOuterArcsec);
  }
}

TEST(RefinedFit, TenHertz) {
  const SamplingOptions s = PaperSampling(4, 10.0);
  const ModelFormOptions m = PaperModel(s);
  const CampaignResult r = RunOrDie(SimulateModelForm(s, m).value());
  EXPECT_EQ(r.model.diagnostics.samples, 864000u);
  EXPECT_NEAR(r.model.omega_d_rad_s.value / m.omega_d_rad_s, 1.0, kOmegaRelTol / 3);
  ExpectNoiseFloor(r, kPaperNoiseInnerArcsec, kPaperNoiseOuterArcsec);
}

TEST(RefinedFit, RandomWalkDriftGrowsTheResidualButNotTheFrequencyError) {
  // Angle random walk of 2e-4 °/√h: about 3.5″ of walk over a day.
  constexpr double kArw = 2e-4;
  // Encoder noise low enough that the walk, not white angle noise (whose
  // differentiated Allan slope is −1), dominates the rate's Allan curve.
  SamplingOptions s = PaperSampling(5);
  s.noise_x_arcsec = s.noise_y_arcsec = 0.01;
  ServoOptions servo;
  servo.arw_deg_per_sqrt_h = kArw;
  const Series rec = SimulateServo(s, servo).value();
  const CampaignResult r = RunOrDie(rec);
  const double rel = r.model.omega_d_rad_s.value / kEarthRateRadPerS - 1;
  EXPECT_LT(std::abs(rel), 4 * r.model.omega_d_rad_s.se / kEarthRateRadPerS + 1e-6);
  EXPECT_GT(r.evaluation.inner.std_arcsec, 0.5);  // the walk is visible
  // The Allan deviation of the random drift sees the injected ARW.
  ASSERT_TRUE(r.allan_inner.has_value());
  ASSERT_TRUE(r.allan_inner->arw_deg_per_sqrt_h.value) << r.allan_inner->arw_deg_per_sqrt_h.reason;
  EXPECT_NEAR(*r.allan_inner->arw_deg_per_sqrt_h.value / kArw, 1.0, 0.5);
}

// Coverage of the standard errors: over many seeds, the truth lies within
// 2 SE in about 95 % of cases and never below 80 % for any parameter.
struct Coverage {
  int hits[10] = {}, trials = 0;
  void Add(int k, double est, double se, double truth) {
    if (std::abs(est - truth) <= 2 * se) ++hits[k];
  }
};

void ExpectCoverage(const Coverage& c, const char* names[10]) {
  int total = 0;
  for (int k = 0; k < 10; ++k) {
    const double f = double(c.hits[k]) / c.trials;
    total += c.hits[k];
    std::printf("  %-8s %5.1f %%\n", names[k], 100 * f);
    EXPECT_GE(f, 0.80) << names[k];
  }
  const double pooled = double(total) / (10.0 * c.trials);
  std::printf("  pooled   %5.1f %% over %d seeds\n", 100 * pooled, c.trials);
  EXPECT_GE(pooled, 0.88);
  EXPECT_LE(pooled, 1.0);
}

Coverage RunCoverage(int seeds, double arw, double noise_arcsec) {
  Coverage c;
  for (int seed = 1; seed <= seeds; ++seed) {
    SamplingOptions s = PaperSampling(1000 + seed);
    s.days = 1;  // the fit window alone; t0 = its start
    s.noise_x_arcsec = s.noise_y_arcsec = noise_arcsec;
    ModelFormOptions m = PaperModel(s);
    m.t0_unix_s = s.start_unix_s;
    m.arw_deg_per_sqrt_h = arw;
    const Series rec = SimulateModelForm(s, m).value();
    Result<ModelFit> f = FitModel(rec, m.t0_unix_s);
    EXPECT_TRUE(f.ok());
    if (!f.ok()) continue;
    ++c.trials;
    c.Add(0, f->inner.offset_deg.value, f->inner.offset_deg.se, m.alpha0_deg);
    c.Add(1, f->inner.trend_deg_per_h.value, f->inner.trend_deg_per_h.se, m.alpha1_deg_per_h);
    c.Add(2, f->inner.amplitude_deg.value, f->inner.amplitude_deg.se, m.alpha2_deg);
    c.Add(3, f->inner.phase_rad.value, f->inner.phase_rad.se, m.phi1_rad);
    c.Add(4, f->outer.offset_deg.value, f->outer.offset_deg.se, m.beta0_deg);
    c.Add(5, f->outer.trend_deg_per_h.value, f->outer.trend_deg_per_h.se, m.beta1_deg_per_h);
    c.Add(6, f->outer.amplitude_deg.value, f->outer.amplitude_deg.se, m.beta2_deg);
    c.Add(7, f->outer.phase_rad.value, f->outer.phase_rad.se, m.phi2_rad);
    c.Add(8, f->omega_d_rad_s.value, f->omega_d_rad_s.se, m.omega_d_rad_s);
    c.Add(9, f->sigma_per_s.value, f->sigma_per_s.se, m.sigma_per_s);
  }
  return c;
}

const char* kParamNames[10] = {"alpha0", "alpha1", "alpha2", "phi1",    "beta0",
                               "beta1",  "beta2",  "phi2",   "omega_d", "sigma"};

TEST(StandardErrors, CoverWhiteNoise) {
  std::printf("white noise 2\":\n");
  ExpectCoverage(RunCoverage(40, 0.0, 2.0), kParamNames);
}

TEST(StandardErrors, CoverRandomWalkDrift) {
  // Random drift dominates: OLS errors would be far too small here.
  std::printf("angle random walk 3e-4 deg/sqrt(h) + 0.5\" white:\n");
  ExpectCoverage(RunCoverage(40, 3e-4, 0.5), kParamNames);
}

TEST(FitModel, RejectsBadWindowsWithClearErrors) {
  Series s;
  for (int i = 0; i < 10; ++i) s.push_back(1.7e9 + i, 0.1, 0.2);
  EXPECT_EQ(FitModel(s, 1.7e9).error().name(), "window_too_short");
  Series sparse;
  for (int i = 0; i < 40; ++i) sparse.push_back(1.7e9 + 3600.0 * i, 0.1, 0.2);
  EXPECT_EQ(FitModel(sparse, 1.7e9).error().name(), "window_too_sparse");
  Series nan = SimulateModelForm(PaperSampling(1), ModelFormOptions{}).value();
  nan.theta_x_deg[100] = std::nan("");
  EXPECT_EQ(FitModel(nan, nan.t_s[0]).error().name(), "non_finite");
  Series unsorted = SimulateModelForm(PaperSampling(1), ModelFormOptions{}).value();
  std::swap(unsorted.t_s[10], unsorted.t_s[11]);
  EXPECT_EQ(FitModel(unsorted, unsorted.t_s[0]).error().name(), "unsorted");
  // A flat record has no oscillation to fit: an error, never NaN.
  Series flat;
  for (int i = 0; i < 86400; i += 10) flat.push_back(1.7e9 + i, 0.5, -0.5);
  Result<ModelFit> f = FitModel(flat, 1.7e9);
  if (f.ok()) {
    EXPECT_TRUE(std::isfinite(f->omega_d_rad_s.value));
  } else {
    EXPECT_FALSE(f.error().message.empty());
  }
}

TEST(FitModel, ModelCurveUsesItsCoordinates) {
  // Exact-kinematics data is fitted in cone coordinates, model-form data on
  // raw angles; either way EvaluateModel returns table angles.
  SamplingOptions s = PaperSampling(2);
  s.days = 1;
  s.noise_x_arcsec = s.noise_y_arcsec = 0;
  ServoOptions servo;
  const Series kin = SimulateServo(s, servo).value();
  const ModelFit fk = FitModel(kin, kin.t_s[0]).value();
  EXPECT_EQ(fk.coordinates, Coordinates::kCone);
  const Series mf = SimulateModelForm(s, PaperModel(s)).value();
  const ModelFit fm = FitModel(mf, mf.t_s[0]).value();
  EXPECT_EQ(fm.coordinates, Coordinates::kAngles);
  constexpr double kCurveTolArcsec = 0.01;
  for (std::size_t i = 0; i < kin.size(); i += 997) {
    const AnglePair a = EvaluateModel(fk, kin.t_s[i]);
    EXPECT_NEAR(a.theta_x_deg, kin.theta_x_deg[i], kCurveTolArcsec / kArcsecPerDeg);
    EXPECT_NEAR(a.theta_y_deg, kin.theta_y_deg[i], kCurveTolArcsec / kArcsecPerDeg);
  }
}

}  // namespace
}  // namespace servodrift::core
