// Tests of core/evaluation.h: residuals against the nominal curve and their
// statistics (core/METHOD.md §5).
#include "core/evaluation.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstddef>
#include <random>
#include <vector>

#include "core/identification.h"
#include "core/series.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

// Round-off level agreement of hand-computed statistics.
constexpr double kExactTol = 1e-12;
// Table values of χ² are printed to 5 significant digits.
constexpr double kTableRelTol = 1e-4;

TEST(ComputeResidualStats, EmptyInputGivesZeroCount) {
  const ResidualStats s = ComputeResidualStats({});
  EXPECT_EQ(s.n, 0u);
  EXPECT_EQ(s.mean_arcsec, 0.0);
  EXPECT_EQ(s.std_arcsec, 0.0);
  EXPECT_EQ(s.max_abs_arcsec, 0.0);
}

TEST(ComputeResidualStats, SingleSampleHasNoSpread) {
  const ResidualStats s = ComputeResidualStats({-2.5});
  EXPECT_EQ(s.n, 1u);
  EXPECT_EQ(s.mean_arcsec, -2.5);
  EXPECT_EQ(s.std_arcsec, 0.0);
  EXPECT_EQ(s.max_abs_arcsec, 2.5);
  EXPECT_FALSE(std::isnan(s.std_ci_low_arcsec));
  EXPECT_FALSE(std::isnan(s.std_ci_high_arcsec));
}

TEST(ComputeResidualStats, HandComputedRamp) {
  // r = 1…5: mean 3, s² = (4+1+0+1+4)/4 = 2.5, max 5. Five samples are
  // too few for a drift term (core/METHOD.md §4.1): white, n_eff = n.
  const ResidualStats s = ComputeResidualStats({1, 2, 3, 4, 5});
  EXPECT_EQ(s.n, 5u);
  EXPECT_NEAR(s.mean_arcsec, 3.0, kExactTol);
  EXPECT_NEAR(s.std_arcsec, std::sqrt(2.5), kExactTol);
  EXPECT_NEAR(s.max_abs_arcsec, 5.0, kExactTol);
  EXPECT_NEAR(s.n_effective, 5.0, kExactTol);
  EXPECT_LT(s.std_ci_low_arcsec, s.std_arcsec);
  EXPECT_GT(s.std_ci_high_arcsec, s.std_arcsec);
}

TEST(ComputeResidualStats, MaxAbsTakesNegativeValues) {
  // mean −4/3; s² = ((−17/3)² + (7/3)² + (10/3)²)/2 = (289 + 49 + 100)/18.
  const ResidualStats s = ComputeResidualStats({-7, 1, 2});
  EXPECT_NEAR(s.mean_arcsec, -4.0 / 3.0, kExactTol);
  EXPECT_NEAR(s.std_arcsec, std::sqrt(438.0 / 18.0), kExactTol);
  EXPECT_NEAR(s.max_abs_arcsec, 7.0, kExactTol);
}

TEST(ComputeResidualStats, AlternatingSeriesUsesFullCountAndTableInterval) {
  // +1, −1, … (11 values): mean 1/11, s² = 12/11; ρ < 0, so n_eff = n = 11
  // and ν = 10: CI = [s √(10/20.483), s √(10/3.247)] (χ² table values).
  std::vector<double> r;
  for (int i = 0; i < 11; ++i) r.push_back(i % 2 == 0 ? 1.0 : -1.0);
  const ResidualStats s = ComputeResidualStats(r);
  const double std_expected = std::sqrt(12.0 / 11.0);
  EXPECT_NEAR(s.mean_arcsec, 1.0 / 11.0, kExactTol);
  EXPECT_NEAR(s.std_arcsec, std_expected, kExactTol);
  EXPECT_NEAR(s.max_abs_arcsec, 1.0, kExactTol);
  EXPECT_NEAR(s.n_effective, 11.0, kExactTol);
  EXPECT_NEAR(s.std_ci_low_arcsec / (std_expected * std::sqrt(10.0 / 20.483)), 1.0, kTableRelTol);
  EXPECT_NEAR(s.std_ci_high_arcsec / (std_expected * std::sqrt(10.0 / 3.247)), 1.0, kTableRelTol);
}

TEST(ComputeResidualStats, StableWithLargeOffset) {
  // A naive Σr² − n·mean² loses every digit here; the two-pass form keeps
  // the std to the offset's rounding (1e6 · 2^-52 ≈ 2e-10 per value).
  constexpr double kOffset = 1.0e6;
  constexpr double kScale = 1.0e-3;
  constexpr double kRelTol = 1e-6;
  std::vector<double> r;
  for (int i = 1; i <= 5; ++i) r.push_back(kOffset + kScale * i);
  const ResidualStats s = ComputeResidualStats(r);
  EXPECT_NEAR(s.mean_arcsec, kOffset + 3.0 * kScale, kOffset * 1e-15);
  EXPECT_NEAR(s.std_arcsec / (kScale * std::sqrt(2.5)), 1.0, kRelTol);
}

TEST(ComputeResidualStats, WhiteResidualsKeepAllTheirDegreesOfFreedom) {
  // 20000 white samples: the identified model is white (no random walk to
  // speak of), so ν = n − 1 and the interval is the chi-square one.
  constexpr std::size_t kN = 20000;
  constexpr double kSigma = 2.0;
  constexpr double kRelTol = 0.05;
  std::mt19937_64 rng(11);
  std::normal_distribution<double> white(0.0, kSigma);
  std::vector<double> r(kN);
  for (double& x : r) x = white(rng);
  const ResidualStats s = ComputeResidualStats(r);
  EXPECT_GT(s.n_effective, (1 - kRelTol) * static_cast<double>(kN));
  EXPECT_NEAR(s.noise.white_arcsec / kSigma, 1.0, kRelTol);
}

TEST(ComputeResidualStats, RandomWalkResidualsHaveFewDegreesOfFreedom) {
  // A random walk (1″ per √sample) over 20000 samples: its sample variance
  // has a handful of equivalent degrees of freedom (core/METHOD.md §5.2),
  // not n; a ramp (fully correlated) has about one.
  constexpr std::size_t kN = 20000;
  constexpr double kMaxDof = 20;
  std::mt19937_64 rng(12);
  std::normal_distribution<double> step(0.0, 1.0);
  std::vector<double> r(kN);
  double w = 0;
  for (double& x : r) x = w += step(rng);
  const ResidualStats s = ComputeResidualStats(r);
  EXPECT_LT(s.n_effective, kMaxDof);
  EXPECT_GT(s.n_effective, 2.0);
  EXPECT_GT(s.noise.arw_arcsec_per_sqrt_h + s.noise.gm_sigma_arcsec_per_h, 0.0);
  EXPECT_LT(s.std_ci_low_arcsec, s.std_arcsec);
  EXPECT_GT(s.std_ci_high_arcsec, 1.5 * s.std_arcsec);
  std::vector<double> ramp(10000);
  for (std::size_t i = 0; i < ramp.size(); ++i) ramp[i] = static_cast<double>(i);
  EXPECT_LT(ComputeResidualStats(ramp).n_effective, 3.0);
}

TEST(ComputeResidualStats, ConfidenceIntervalCoversTrueStd) {
  // 400 seeded trials of 200 white residuals with σ = 2″: the 95 % interval
  // should contain σ in ≈ 95 % of them.
  constexpr int kTrials = 400;
  constexpr std::size_t kSamples = 200;
  constexpr double kSigma = 2.0;
  constexpr double kMinCoverage = 0.90;
  constexpr double kMaxCoverage = 0.99;
  std::mt19937_64 rng(20070328);
  std::normal_distribution<double> noise(0.0, kSigma);
  int covered = 0;
  for (int trial = 0; trial < kTrials; ++trial) {
    std::vector<double> r(kSamples);
    for (double& x : r) x = noise(rng);
    const ResidualStats s = ComputeResidualStats(r);
    if (s.std_ci_low_arcsec <= kSigma && kSigma <= s.std_ci_high_arcsec) ++covered;
  }
  const double coverage = static_cast<double>(covered) / kTrials;
  EXPECT_GE(coverage, kMinCoverage);
  EXPECT_LE(coverage, kMaxCoverage);
}

// The model of identification.h, written out independently:
//   θx = α0 + α1 t_h + α2 e^{σt} sin(ωd t + φ1),
//   θy = β0 + β1 t_h + β2 e^{σt} cos(ωd t + φ2),  t = t_unix − t0 (s).
AnglePair ReferenceModel(const ModelFit& f, double t_unix_s) {
  const double t = t_unix_s - f.t0_unix_s;
  const double w = f.omega_d_rad_s.value;
  const double g = std::exp(f.sigma_per_s.value * t);
  return {f.inner.offset_deg.value + f.inner.trend_deg_per_h.value * t / kSecondsPerHour +
              f.inner.amplitude_deg.value * g * std::sin(w * t + f.inner.phase_rad.value),
          f.outer.offset_deg.value + f.outer.trend_deg_per_h.value * t / kSecondsPerHour +
              f.outer.amplitude_deg.value * g * std::cos(w * t + f.outer.phase_rad.value)};
}

TEST(Evaluate, ResidualIsMeasuredMinusNominalInArcsec) {
  ModelFit fit;
  fit.t0_unix_s = 1767225600.0 + 86400.0;
  fit.omega_d_rad_s.value = kEarthRateRadPerS * (1.0 + 1e-4);
  fit.sigma_per_s.value = 2e-8;
  fit.inner.offset_deg.value = -0.4109;
  fit.inner.trend_deg_per_h.value = -0.0082;
  fit.inner.amplitude_deg.value = 1.9897;
  fit.inner.phase_rad.value = 0.3;
  fit.inner.sigma_per_s = fit.sigma_per_s;
  fit.outer.offset_deg.value = -1.9288;
  fit.outer.trend_deg_per_h.value = -0.0066;
  fit.outer.amplitude_deg.value = 1.8576;
  fit.outer.phase_rad.value = -0.7;
  fit.outer.sigma_per_s = fit.sigma_per_s;

  // Day 3 at 0.1 Hz, measured = reference model + a known residual pattern.
  const double from = fit.t0_unix_s + 86400.0;
  Series window;
  std::vector<double> expect_x, expect_y;
  for (int i = 0; i < 8640; ++i) {
    const double t = from + 10.0 * i;
    const double rx = 1.5 + 0.25 * std::sin(1e-3 * i);  // arcsec
    const double ry = -3.0 + 1e-4 * i;
    const AnglePair m = ReferenceModel(fit, t);
    window.push_back(t, m.theta_x_deg + rx / kArcsecPerDeg, m.theta_y_deg + ry / kArcsecPerDeg);
    expect_x.push_back(rx);
    expect_y.push_back(ry);
  }
  // Angles ~2° carry ~4e-16·2°·3600 ≈ 3e-12″ of rounding; the model's
  // arguments at t ~ 2 days ≈ 1e-11 rad of rounding → ~1e-7″.
  constexpr double kResidualAbsTolArcsec = 1e-6;
  const Evaluation e = Evaluate(fit, window);
  ASSERT_EQ(e.t_s.size(), window.size());
  ASSERT_EQ(e.inner_arcsec.size(), window.size());
  ASSERT_EQ(e.outer_arcsec.size(), window.size());
  for (std::size_t i = 0; i < window.size(); ++i) {
    EXPECT_EQ(e.t_s[i], window.t_s[i]);
    ASSERT_NEAR(e.inner_arcsec[i], expect_x[i], kResidualAbsTolArcsec) << i;
    ASSERT_NEAR(e.outer_arcsec[i], expect_y[i], kResidualAbsTolArcsec) << i;
  }
  const ResidualStats sx = ComputeResidualStats(expect_x);
  const ResidualStats sy = ComputeResidualStats(expect_y);
  EXPECT_NEAR(e.inner.mean_arcsec, sx.mean_arcsec, kResidualAbsTolArcsec);
  EXPECT_NEAR(e.inner.std_arcsec, sx.std_arcsec, kResidualAbsTolArcsec);
  EXPECT_NEAR(e.outer.mean_arcsec, sy.mean_arcsec, kResidualAbsTolArcsec);
  EXPECT_NEAR(e.outer.max_abs_arcsec, sy.max_abs_arcsec, kResidualAbsTolArcsec);
  EXPECT_EQ(e.inner.n, window.size());
}

TEST(Evaluate, EmptyWindowGivesEmptyEvaluation) {
  const Evaluation e = Evaluate(ModelFit{}, Series{});
  EXPECT_TRUE(e.t_s.empty());
  EXPECT_EQ(e.inner.n, 0u);
  EXPECT_EQ(e.outer.n, 0u);
}

}  // namespace
}  // namespace servodrift::core
