// Round trips of the robustness stages (core/METHOD.md §6): records from
// both simulators with known glitches, level shifts and warm-up transients
// injected, through RunCampaign.
#include "core/robust.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <iostream>
#include <random>
#include <string>

#include "core/campaign.h"
#include "core/simulator.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr double kNoiseInnerArcsec = 2.01;
constexpr double kNoiseOuterArcsec = 7.45;
// The clean day-3 std against the injected white noise.
constexpr double kCleanStdRelTol = 0.05;
// Level shift: time and size of the detected step against the injected one.
constexpr double kShiftTimeTolS = 30;
constexpr double kShiftSizeTolArcsec = 2.5;
// Coefficients after a modelled shift: within this many SE of the truth.
constexpr double kCoefficientSe = 3;
// Settling-time estimate of a warm-up transient against the truth.
constexpr double kSettleTolH = 4;

enum class Gen { kServo, kModel };
const char* GenName(Gen g) { return g == Gen::kServo ? "servo" : "model"; }

// The CLI's default gyro.
ServoOptions DefaultServo() {
  ServoOptions o;
  o.drift.a0_deg_per_h = 0.01;
  o.drift.b0_deg_per_h = -0.005;
  o.drift.a2_per_h = 2e-5;
  o.drift.b1_per_h = -2e-5;
  return o;
}

// Sampling imperfections of a clean record.
struct Imperfections {
  double gap_fraction = 0;  // in bursts of 30 min
  double jitter_s = 0;
  double arw_deg_per_sqrt_h = 0;  // servo generator only
};

Series Simulate(Gen g, std::uint64_t seed, double rate_hz = 1.0, const Imperfections& im = {}) {
  SamplingOptions s;
  s.days = 3;
  s.rate_hz = rate_hz;
  s.seed = seed;
  s.noise_x_arcsec = kNoiseInnerArcsec;
  s.noise_y_arcsec = kNoiseOuterArcsec;
  s.gap_fraction = im.gap_fraction;
  s.gap_mean_s = 1800;
  s.jitter_s = im.jitter_s;
  if (g == Gen::kServo) {
    ServoOptions o = DefaultServo();
    o.arw_deg_per_sqrt_h = im.arw_deg_per_sqrt_h;
    return SimulateServo(s, o).value();
  }
  ModelFormOptions m;
  m.t0_unix_s = s.start_unix_s + kSecondsPerDay;
  m.omega_d_rad_s = kEarthRateRadPerS * (1 + 2e-4);
  m.sigma_per_s = 1e-8;
  return SimulateModelForm(s, m).value();
}

CampaignResult RunOf(const Series& s, const CampaignOptions& opt = {}) {
  Result<CampaignResult> r = RunCampaign(s, opt);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  return r.ok() ? std::move(r).value() : CampaignResult{};
}

bool Has(const CampaignResult& r, const std::string& code) {
  return std::any_of(r.warnings.begin(), r.warnings.end(),
                     [&](const Warning& w) { return w.code == code; });
}

std::string Describe(const CampaignResult& r) {
  std::string out = std::string("verdict ") + VerdictName(r.acceptance.verdict);
  for (const std::string& why : r.acceptance.reasons) out += "\n   because: " + why;
  for (const Warning& w : r.warnings) out += "\n   [" + w.code + "] " + w.message;
  return out;
}

// Day-3 sample indices of a 3-day record.
std::size_t FirstIndexAfter(const Series& s, double t) {
  return static_cast<std::size_t>(std::lower_bound(s.t_s.begin(), s.t_s.end(), t) - s.t_s.begin());
}

// `count` single-sample glitches of 0.1–0.5° (random sign and axis) at
// distinct samples of [from, to), at least 10 samples apart.
std::vector<std::size_t> InjectGlitches(Series* s, double from, double to, int count,
                                        std::uint64_t seed) {
  std::mt19937_64 rng(seed * 7919 + 13);
  const std::size_t a = FirstIndexAfter(*s, from), b = FirstIndexAfter(*s, to);
  std::uniform_int_distribution<std::size_t> where(a + 10, b - 10);
  std::uniform_real_distribution<double> size(0.1, 0.5);
  std::bernoulli_distribution coin(0.5);
  std::vector<std::size_t> at;
  while (static_cast<int>(at.size()) < count) {
    const std::size_t i = where(rng);
    if (std::any_of(at.begin(), at.end(),
                    [&](std::size_t j) { return i < j + 10 && j < i + 10; })) {
      continue;
    }
    at.push_back(i);
    const double g = coin(rng) ? size(rng) : -size(rng);
    (coin(rng) ? s->theta_x_deg : s->theta_y_deg)[i] += g;
  }
  return at;
}

void InjectShift(Series* s, Axis axis, double t_step, double size_arcsec) {
  std::vector<double>& x = axis == Axis::kInner ? s->theta_x_deg : s->theta_y_deg;
  for (std::size_t i = FirstIndexAfter(*s, t_step); i < x.size(); ++i) {
    x[i] += size_arcsec / kArcsecPerDeg;
  }
}

// Warm-up transient on one axis angle: D (1 − e^{−(t − t_start)/τ}), arcsec.
// Its remaining excursion D e^{−(t−t_start)/τ} falls below ε at
// t_start + τ ln(D/ε).
void InjectTransient(Series* s, Axis axis, double d_arcsec, double tau_h) {
  std::vector<double>& x = axis == Axis::kInner ? s->theta_x_deg : s->theta_y_deg;
  const double t0 = s->t_s.front();
  for (std::size_t i = 0; i < x.size(); ++i) {
    x[i] +=
        d_arcsec * (1 - std::exp(-(s->t_s[i] - t0) / (tau_h * kSecondsPerHour))) / kArcsecPerDeg;
  }
}

TEST(Robust, TwoSidedNormalQuantile) {
  EXPECT_NEAR(TwoSidedNormalQuantile(0.05), 1.959964, 1e-5);
  EXPECT_NEAR(TwoSidedNormalQuantile(2.7e-3), 3.0, 2e-3);
}

// Clean records, both generators: no warning of any kind, verdict unchanged.
TEST(Robust, CleanRecordsRaiseNoWarnings) {
  int runs = 0, with_warning = 0;
  for (Gen g : {Gen::kServo, Gen::kModel}) {
    for (std::uint64_t seed = 1; seed <= 20; ++seed) {
      const CampaignResult r = RunOf(Simulate(g, seed));
      ++runs;
      if (!r.warnings.empty()) {
        ++with_warning;
        std::cout << GenName(g) << " seed " << seed << ": " << Describe(r) << "\n";
      }
      EXPECT_TRUE(r.warnings.empty()) << GenName(g) << " seed " << seed << ": " << Describe(r);
      EXPECT_TRUE(r.acceptance.reasons.empty());
      EXPECT_EQ(r.robust.glitches.glitches.size(), 0u);
      EXPECT_DOUBLE_EQ(r.robust.raw_inner.std_arcsec, r.evaluation.inner.std_arcsec);
    }
  }
  std::cout << "false alarms: " << with_warning << " of " << runs << " clean records\n";
}

// Clean records with 10 % gaps in 30-min bursts and timestamp jitter, and
// with angle random walk: no warning either.
TEST(Robust, ImperfectCleanRecordsRaiseNoWarnings) {
  int runs = 0, with_warning = 0;
  for (Gen g : {Gen::kServo, Gen::kModel}) {
    for (std::uint64_t seed = 1; seed <= 8; ++seed) {
      Imperfections im;
      im.gap_fraction = 0.10;
      im.jitter_s = 0.05;
      const CampaignResult r = RunOf(Simulate(g, seed, 1.0, im));
      ++runs;
      with_warning += r.warnings.empty() ? 0 : 1;
      EXPECT_TRUE(r.warnings.empty()) << GenName(g) << " gaps seed " << seed << ": " << Describe(r);
    }
  }
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    Imperfections im;
    im.arw_deg_per_sqrt_h = 0.3 / kArcsecPerDeg;  // 0.3″/√h
    const CampaignResult r = RunOf(Simulate(Gen::kServo, seed, 1.0, im));
    ++runs;
    with_warning += r.warnings.empty() ? 0 : 1;
    EXPECT_TRUE(r.warnings.empty()) << "ARW seed " << seed << ": " << Describe(r);
  }
  std::cout << "false alarms: " << with_warning << " of " << runs
            << " clean records with gaps, jitter or angle random walk\n";
}

// One and ten glitches in day 3: every one found, the clean std at the
// injected noise, the verdict pass with an `outliers` warning.
TEST(Robust, GlitchesInDay3AreExcludedAndReported) {
  for (Gen g : {Gen::kServo, Gen::kModel}) {
    for (int count : {1, 10}) {
      for (std::uint64_t seed : {3u, 8u, 21u}) {
        Series s = Simulate(g, seed);
        const double day3 = s.t_s.front() + 2 * kSecondsPerDay;
        InjectGlitches(&s, day3, day3 + kSecondsPerDay, count, seed);
        const CampaignResult r = RunOf(s);
        SCOPED_TRACE(std::string(GenName(g)) + " seed " + std::to_string(seed) + " count " +
                     std::to_string(count));
        EXPECT_EQ(r.robust.glitches.glitches.size(), static_cast<std::size_t>(count));
        EXPECT_EQ(r.robust.glitches_eval, static_cast<std::size_t>(count));
        EXPECT_NEAR(r.evaluation.inner.std_arcsec / kNoiseInnerArcsec, 1, kCleanStdRelTol);
        EXPECT_NEAR(r.evaluation.outer.std_arcsec / kNoiseOuterArcsec, 1, kCleanStdRelTol);
        // The raw statistics still hold them: std beside the clean one.
        EXPECT_GE(r.robust.raw_inner.std_arcsec, r.evaluation.inner.std_arcsec - 1e-3);
        EXPECT_GE(r.robust.raw_outer.std_arcsec, r.evaluation.outer.std_arcsec - 1e-3);
        EXPECT_GT(std::max(r.robust.raw_inner.max_abs_arcsec, r.robust.raw_outer.max_abs_arcsec),
                  0.09 * kArcsecPerDeg);
        EXPECT_LT(r.evaluation.inner.max_abs_arcsec, 8 * kNoiseInnerArcsec);
        EXPECT_EQ(r.acceptance.verdict, Verdict::kPass) << Describe(r);
        EXPECT_TRUE(Has(r, "outliers"));
        if (seed == 3)
          std::cout << GenName(g) << " " << count << " glitches: " << Describe(r) << "\n";
      }
    }
  }
}

// Glitches in the fit window are dropped before the fit: the fit matches
// the clean record's.
TEST(Robust, GlitchesInDay2DoNotMoveTheFit) {
  for (std::uint64_t seed : {2u, 5u}) {
    const Series clean = Simulate(Gen::kServo, seed);
    Series s = clean;
    const double day2 = s.t_s.front() + kSecondsPerDay;
    InjectGlitches(&s, day2, day2 + kSecondsPerDay, 10, seed);
    const CampaignResult a = RunOf(clean), b = RunOf(s);
    EXPECT_EQ(b.robust.glitches_fit, 10u);
    EXPECT_NEAR(b.drift.a0_deg_per_h.value, a.drift.a0_deg_per_h.value,
                0.2 * a.drift.a0_deg_per_h.se);
    EXPECT_NEAR(b.evaluation.outer.std_arcsec, a.evaluation.outer.std_arcsec, 0.05);
    EXPECT_EQ(b.acceptance.verdict, Verdict::kPass);
  }
}

// Many glitches: marginal above max_outlier_share, fail above
// fail_outlier_share, with the reason.
TEST(Robust, ManyGlitchesDegradeTheVerdict) {
  for (Gen g : {Gen::kServo, Gen::kModel}) {
    Series s = Simulate(g, 4);
    const double day3 = s.t_s.front() + 2 * kSecondsPerDay;
    Series few = s, many = s;
    InjectGlitches(&few, day3, day3 + kSecondsPerDay, 400, 4);    // 0.23 % of days 2–3
    InjectGlitches(&many, day3, day3 + kSecondsPerDay, 3000, 4);  // 1.7 %
    const CampaignResult a = RunOf(few), b = RunOf(many);
    EXPECT_EQ(a.acceptance.verdict, Verdict::kMarginal) << Describe(a);
    EXPECT_EQ(b.acceptance.verdict, Verdict::kFail) << Describe(b);
    ASSERT_FALSE(a.acceptance.reasons.empty());
    EXPECT_NE(a.acceptance.reasons[0].find("glitches"), std::string::npos);
    ASSERT_FALSE(b.acceptance.reasons.empty());
    EXPECT_NE(b.acceptance.reasons[0].find("glitches"), std::string::npos);
    std::cout << GenName(g) << " 400 glitches: " << VerdictName(a.acceptance.verdict) << ", "
              << a.robust.glitches.glitches.size()
              << " found; 3000: " << VerdictName(b.acceptance.verdict) << ", "
              << b.robust.glitches.glitches.size() << " found\n";
  }
}

// A level shift in day 2: found at its time with its size, modelled, and
// the coefficients and the day-3 verdict as if it were not there.
TEST(Robust, LevelShiftInDay2IsModelled) {
  const DriftCoefficients truth = DefaultServo().drift;
  int cases = 0;
  for (Gen g : {Gen::kServo, Gen::kModel}) {
    for (std::uint64_t seed : {1u, 6u, 11u}) {
      for (Axis axis : {Axis::kInner, Axis::kOuter}) {
        for (double size : {25.0, -60.0}) {
          Series s = Simulate(g, seed);
          std::mt19937_64 rng(seed);
          const double t_step =
              s.t_s.front() + kSecondsPerDay +
              std::uniform_real_distribution<double>(2, 22)(rng) * kSecondsPerHour;
          InjectShift(&s, axis, t_step, size);
          const CampaignResult r = RunOf(s);
          SCOPED_TRACE(std::string(GenName(g)) + " seed " + std::to_string(seed) + " " +
                       AxisName(axis) + " " + std::to_string(size));
          ++cases;
          ASSERT_EQ(r.robust.shifts_fit.size(), 1u) << Describe(r);
          const LevelShift& ls = r.robust.shifts_fit[0];
          EXPECT_EQ(ls.axis, axis);
          EXPECT_NEAR(ls.t_s, t_step, kShiftTimeTolS);
          EXPECT_NEAR(ls.size_arcsec, size, kShiftSizeTolArcsec);
          EXPECT_TRUE(r.robust.shifts_eval.empty()) << Describe(r);
          EXPECT_TRUE(Has(r, "level_shift"));
          EXPECT_EQ(r.acceptance.verdict, Verdict::kPass) << Describe(r);
          if (g == Gen::kServo) {
            EXPECT_NEAR(r.drift.a0_deg_per_h.value, truth.a0_deg_per_h,
                        kCoefficientSe * r.drift.a0_deg_per_h.se);
            EXPECT_NEAR(r.drift.b0_deg_per_h.value, truth.b0_deg_per_h,
                        kCoefficientSe * r.drift.b0_deg_per_h.se);
          }
          if (seed == 1 && size > 0)
            std::cout << GenName(g) << " day-2 shift: " << Describe(r) << "\n";
        }
      }
    }
  }
  EXPECT_EQ(cases, 24);
}

// A level shift in day 3: reported with time and size, named in the verdict.
TEST(Robust, LevelShiftInDay3IsNamedInTheVerdict) {
  for (Gen g : {Gen::kServo, Gen::kModel}) {
    for (std::uint64_t seed : {2u, 9u}) {
      for (Axis axis : {Axis::kInner, Axis::kOuter}) {
        Series s = Simulate(g, seed);
        const double t_step =
            s.t_s.front() + 2 * kSecondsPerDay + (seed == 2 ? 7 : 17) * kSecondsPerHour;
        const double size = 40;
        InjectShift(&s, axis, t_step, size);
        const CampaignResult r = RunOf(s);
        SCOPED_TRACE(std::string(GenName(g)) + " seed " + std::to_string(seed) + " " +
                     AxisName(axis));
        ASSERT_EQ(r.robust.shifts_eval.size(), 1u) << Describe(r);
        EXPECT_NEAR(r.robust.shifts_eval[0].t_s, t_step, kShiftTimeTolS);
        EXPECT_NEAR(r.robust.shifts_eval[0].size_arcsec, size, kShiftSizeTolArcsec);
        EXPECT_NE(r.acceptance.verdict, Verdict::kPass);
        ASSERT_FALSE(r.acceptance.reasons.empty());
        EXPECT_NE(r.acceptance.reasons.back().find("level shift"), std::string::npos);
        if (seed == 2) std::cout << GenName(g) << " day-3 shift: " << Describe(r) << "\n";
      }
    }
  }
}

// A warm-up transient reaching into day 2: `warmup_unsettled` with its
// settling time; under warmup_h = "auto" the fit window starts after it.
TEST(Robust, WarmupTransientIsDetected) {
  const double eps = RobustOptions{}.settled_arcsec;
  for (Gen g : {Gen::kServo, Gen::kModel}) {
    for (std::uint64_t seed : {1u, 7u}) {
      for (Axis axis : {Axis::kInner, Axis::kOuter}) {
        for (auto [d, tau_h] : {std::pair{300.0, 8.0}, std::pair{1000.0, 6.0}}) {
          Series s = Simulate(g, seed);
          InjectTransient(&s, axis, d, tau_h);
          const CampaignResult r = RunOf(s);
          const double settle_true_h = tau_h * std::log(d / eps);
          SCOPED_TRACE(std::string(GenName(g)) + " seed " + std::to_string(seed) + " " +
                       AxisName(axis) + " tau " + std::to_string(tau_h) + " D " +
                       std::to_string(d));
          // The transient biases the extrapolation: the day-3 statistics do
          // not pass clean; the warning says why.
          const Transient& t =
              axis == Axis::kInner ? r.robust.transient_inner : r.robust.transient_outer;
          EXPECT_TRUE(t.detected) << Describe(r) << " chi2 " << t.chi2;
          EXPECT_TRUE(Has(r, "warmup_unsettled"));
          EXPECT_NEAR((t.settled_unix_s - s.t_s.front()) / kSecondsPerHour, settle_true_h,
                      kSettleTolH);
          if (seed == 1) {
            if (g == Gen::kServo) {
              const DriftCoefficients truth = DefaultServo().drift;
              std::cout << "  a0 off by "
                        << (r.drift.a0_deg_per_h.value - truth.a0_deg_per_h) /
                               r.drift.a0_deg_per_h.se
                        << " SE, b0 by "
                        << (r.drift.b0_deg_per_h.value - truth.b0_deg_per_h) /
                               r.drift.b0_deg_per_h.se
                        << " SE\n";
            }
            std::cout << GenName(g) << " D " << d << "″ transient tau " << tau_h
                      << " h (true settling " << settle_true_h << " h): " << Describe(r) << "\n";
          }
        }
      }
    }
  }
}

TEST(Robust, WarmupAutoMovesTheFitWindow) {
  const DriftCoefficients truth = DefaultServo().drift;
  for (std::uint64_t seed : {1u, 4u}) {
    Series s = Simulate(Gen::kServo, seed);
    InjectTransient(&s, Axis::kInner, 300, 5);
    CampaignOptions opt;
    opt.plan.warmup_auto = true;
    const CampaignResult fixed = RunOf(s), autow = RunOf(s, opt);
    std::cout << "warm-up auto, seed " << seed << ": " << Describe(autow) << "\n a0 "
              << fixed.drift.a0_deg_per_h.value << " ± " << fixed.drift.a0_deg_per_h.se << " -> "
              << autow.drift.a0_deg_per_h.value << " ± " << autow.drift.a0_deg_per_h.se << "\n";
    EXPECT_GT(autow.robust.warmup_used_h, 24);
    EXPECT_LE(autow.robust.warmup_used_h, opt.plan.warmup_max_h);
    EXPECT_TRUE(Has(autow, "warmup_auto"));
    EXPECT_TRUE(Has(fixed, "warmup_unsettled"));
    EXPECT_FALSE(Has(autow, "warmup_unsettled")) << Describe(autow);
    EXPECT_EQ(autow.acceptance.verdict, Verdict::kPass) << Describe(autow);
    EXPECT_LT(std::abs(autow.drift.a0_deg_per_h.value - truth.a0_deg_per_h),
              std::abs(fixed.drift.a0_deg_per_h.value - truth.a0_deg_per_h));
  }
}

}  // namespace
}  // namespace servodrift::core

namespace servodrift::core {
namespace {

// Structure the curve cannot hold: a second and third harmonic of the cone
// frequency (as a kinematic non-linearity leaves) → `model_inadequate`.
TEST(Robust, HarmonicStructureIsModelInadequate) {
  for (Gen g : {Gen::kServo, Gen::kModel}) {
    for (double amp : {1.0, 3.0}) {
      Series s = Simulate(g, 5);
      for (std::size_t i = 0; i < s.size(); ++i) {
        const double ph = kEarthRateRadPerS * (s.t_s[i] - s.t_s.front());
        s.theta_x_deg[i] += amp * std::sin(3 * ph) / kArcsecPerDeg;
        s.theta_y_deg[i] += amp * std::cos(2 * ph) / kArcsecPerDeg;
      }
      const CampaignResult r = RunOf(s);
      std::cout << GenName(g) << " harmonics " << amp << "″: " << Describe(r) << "\n";
      EXPECT_TRUE(Has(r, "model_inadequate")) << Describe(r);
    }
  }
}

}  // namespace
}  // namespace servodrift::core

namespace servodrift::core {
namespace {

// The same rules at 10 Hz: the thresholds follow the number of tests, the
// level-shift blocks are in seconds.
TEST(Robust, TenHertzGlitchesAndShift) {
  Series s = Simulate(Gen::kServo, 12, 10.0);
  const double t0 = s.t_s.front();
  InjectGlitches(&s, t0 + 2 * kSecondsPerDay, t0 + 3 * kSecondsPerDay, 10, 12);
  const double t_step = t0 + 1.5 * kSecondsPerDay + 123.4;
  InjectShift(&s, Axis::kOuter, t_step, -30);
  const CampaignResult r = RunOf(s);
  std::cout << "10 Hz: " << Describe(r) << "\n";
  EXPECT_EQ(r.robust.glitches.glitches.size(), 10u);
  ASSERT_EQ(r.robust.shifts_fit.size(), 1u);
  EXPECT_NEAR(r.robust.shifts_fit[0].t_s, t_step, kShiftTimeTolS);
  EXPECT_NEAR(r.robust.shifts_fit[0].size_arcsec, -30, kShiftSizeTolArcsec);
  EXPECT_NEAR(r.evaluation.outer.std_arcsec / kNoiseOuterArcsec, 1, kCleanStdRelTol);
  EXPECT_EQ(r.acceptance.verdict, Verdict::kPass);
}

}  // namespace
}  // namespace servodrift::core

namespace servodrift::core {
namespace {

// Gauss–Markov rate drift (1″/h, τ 2 h) is the same shape as a warm-up
// transient over one record: the warm-up and adequacy tests may fire
// (measured, printed), but as warnings only — the verdict is the checks'.
TEST(Robust, GaussMarkovDriftWarnsButDoesNotDecide) {
  int runs = 0, warned = 0;
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    SamplingOptions s;
    s.days = 3;
    s.seed = seed;
    s.noise_x_arcsec = kNoiseInnerArcsec;
    s.noise_y_arcsec = kNoiseOuterArcsec;
    ServoOptions o = DefaultServo();
    o.gm_sigma_deg_per_h = 1.0 / kArcsecPerDeg;
    o.gm_tau_s = 7200;
    const CampaignResult r = RunOf(SimulateServo(s, o).value());
    ++runs;
    warned += r.warnings.empty() ? 0 : 1;
    Verdict checks = Verdict::kPass;
    for (const Check& c : r.acceptance.checks) checks = std::max(checks, c.verdict);
    EXPECT_EQ(r.acceptance.verdict, checks) << Describe(r);
    EXPECT_TRUE(r.acceptance.reasons.empty()) << Describe(r);
    for (const Warning& w : r.warnings) {
      EXPECT_TRUE(w.code == "warmup_unsettled" || w.code == "model_inadequate") << Describe(r);
    }
  }
  std::cout << "Gauss–Markov drift 1″/h, τ 2 h: " << warned << " of " << runs
            << " records with (warm-up / adequacy) warnings\n";
}

}  // namespace
}  // namespace servodrift::core
