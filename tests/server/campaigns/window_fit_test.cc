// The shared window fit (server/campaigns/window_fit.cc): a stored window of
// a simulated record fitted as the service fits it, the limits JSON parsed
// or refused by name, the coverage check with its gaps, and the windows that
// are errors rather than fits.
#include "campaigns/window_fit.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "core/campaign.h"
#include "core/simulator.h"
#include "core/units.h"
#include "core/window.h"
#include "reports/aging_limits.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr double kDay = 86400;
// Drift coefficients recovered within this many of the fit's standard errors
// (the SEs of core/METHOD.md §4.2; their measured 2-SE coverage is ≥ 92.5 %,
// §4.3, so 4 SE fails only on a real bias).
constexpr double kCoefficientSigmas = 4;
// Day-3 residual std within this fraction of the injected encoder noise.
constexpr double kNoiseStdRelTol = 0.03;

// A good gyro (the `servodrift simulate` defaults) sampled at 1 Hz for 3 days.
core::ServoOptions Gyro() {
  core::ServoOptions o;
  o.drift = {0.01, 0.0, 2e-5, -0.005, -2e-5, 0.0};
  return o;
}

core::Series Simulate(double noise_x, double noise_y) {
  core::SamplingOptions s;
  s.days = 3;
  s.rate_hz = 1;
  s.seed = 11;
  s.noise_x_arcsec = noise_x;
  s.noise_y_arcsec = noise_y;
  return core::SimulateServo(s, Gyro()).value();
}

// The samples of the closed range [from, to], as StoreReader::LoadSeries
// gives them to RunWindowFit.
core::Series Load(const core::Series& s, double from, double to) {
  core::Series out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s.t_s[i] >= from && s.t_s[i] <= to)
      out.push_back(s.t_s[i], s.theta_x_deg[i], s.theta_y_deg[i]);
  }
  return out;
}

// A regular synthetic record at `interval_s` over [t0, t0 + span_s), with
// the samples of [hole_from, hole_to) missing.
core::Series Regular(double t0, double span_s, double interval_s, double hole_from = 0,
                     double hole_to = 0) {
  core::Series s;
  for (double t = t0; t < t0 + span_s; t += interval_s) {
    if (t >= hole_from && t < hole_to) continue;
    s.push_back(t, 0.1, 2.0);
  }
  return s;
}

TEST(WindowFit, RecoversTheSimulatedDriftCoefficientsOverDaysTwoAndThree) {
  const double noise_x = 2.01, noise_y = 7.45;
  const core::Series rec = Simulate(noise_x, noise_y);
  const double t0 = rec.t_s.front();
  const WindowSpec w{t0 + kDay, t0 + 2 * kDay, t0 + 3 * kDay};
  auto out =
      RunWindowFit(Load(rec, w.fit_from, w.eval_to), w, core::Limits{}, core::Method::kRefined);
  ASSERT_TRUE(out.ok()) << out.error().message;

  // The plan handed to RunCampaign: no warm-up, the fit window from the first
  // sample given to fit_to, the evaluation window [fit_to, eval_to).
  EXPECT_EQ(out->options.plan.warmup_h, 0);
  EXPECT_NEAR(out->options.plan.fit_h, 24, 1e-9);
  EXPECT_NEAR(out->options.plan.eval_h, 24, 1e-9);
  const json& r = out->result;
  EXPECT_NEAR(r["windows"]["fit"]["from"].get<double>(), w.fit_from, 1e-6);
  EXPECT_NEAR(r["windows"]["fit"]["to"].get<double>(), w.fit_to, 1e-6);
  EXPECT_NEAR(r["windows"]["eval"]["to"].get<double>(), w.eval_to, 1e-6);

  const core::DriftCoefficients truth = Gyro().drift;
  const json& d = r["drift"];
  const auto expect_recovered = [&](const char* key, double value) {
    SCOPED_TRACE(key);
    const double se = d[std::string(key) + "_se"].get<double>();
    ASSERT_GT(se, 0);
    EXPECT_NEAR(d[key].get<double>(), value, kCoefficientSigmas * se);
  };
  expect_recovered("a0_deg_per_h", truth.a0_deg_per_h);
  expect_recovered("a1_per_h", truth.a1_per_h);
  expect_recovered("a2_per_h", truth.a2_per_h);
  expect_recovered("b0_deg_per_h", truth.b0_deg_per_h);
  expect_recovered("b1_per_h", truth.b1_per_h);
  expect_recovered("b2_per_h", truth.b2_per_h);

  EXPECT_NEAR(r["residuals"]["inner"]["std_arcsec"].get<double>(), noise_x,
              kNoiseStdRelTol * noise_x);
  EXPECT_NEAR(r["residuals"]["outer"]["std_arcsec"].get<double>(), noise_y,
              kNoiseStdRelTol * noise_y);
  EXPECT_EQ(r["verdict"]["result"], "pass");
  // The stored result is the answer; the figures are kept apart from it.
  EXPECT_EQ(out->stored, out->result);
  EXPECT_TRUE(out->series.contains("residual_series"));
  EXPECT_FALSE(out->stored.contains("residual_series"));
}

TEST(WindowFit, LimitsParseEveryDocumentedKey) {
  auto l = ParseLimits(json::parse(R"({"residual_std_inner_arcsec": 4.5,
      "residual_std_outer_arcsec": 6.5, "trend_inner_abs_deg_per_h": 0.1,
      "trend_outer_abs_deg_per_h": 0.2, "a0_abs_deg_per_h": 0.3, "b0_abs_deg_per_h": 0.4})"));
  ASSERT_TRUE(l.ok()) << l.error().message;
  EXPECT_EQ(l->residual_std_inner_arcsec, 4.5);
  EXPECT_EQ(l->residual_std_outer_arcsec, 6.5);
  EXPECT_EQ(l->trend_inner_abs_deg_per_h, 0.1);
  EXPECT_EQ(l->trend_outer_abs_deg_per_h, 0.2);
  EXPECT_EQ(l->a0_abs_deg_per_h, 0.3);
  EXPECT_EQ(l->b0_abs_deg_per_h, 0.4);

  // null and {} are the defaults; a partial object keeps the other defaults.
  for (const json& j : {json(nullptr), json::object()}) {
    auto d = ParseLimits(j);
    ASSERT_TRUE(d.ok());
    EXPECT_EQ(d->residual_std_inner_arcsec, core::Limits{}.residual_std_inner_arcsec);
    EXPECT_EQ(d->residual_std_outer_arcsec, core::Limits{}.residual_std_outer_arcsec);
    EXPECT_FALSE(d->a0_abs_deg_per_h.has_value());
    EXPECT_FALSE(d->trend_outer_abs_deg_per_h.has_value());
  }
  auto partial = ParseLimits(json{{"b0_abs_deg_per_h", 0.05}});
  ASSERT_TRUE(partial.ok());
  EXPECT_EQ(partial->b0_abs_deg_per_h, 0.05);
  EXPECT_FALSE(partial->a0_abs_deg_per_h.has_value());
  EXPECT_EQ(partial->residual_std_outer_arcsec, core::Limits{}.residual_std_outer_arcsec);
}

TEST(WindowFit, LimitsRefuseAnUnknownKeyANonNumberAndANonObjectByName) {
  auto bad = ParseLimits(json{{"residual_std_inner_arcsec", 4}, {"a0", 1}});
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().code, core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(bad.error().message,
            "unknown limit 'a0'; valid: residual_std_inner_arcsec, residual_std_outer_arcsec, "
            "trend_inner_abs_deg_per_h, trend_outer_abs_deg_per_h, a0_abs_deg_per_h, "
            "b0_abs_deg_per_h, aging");

  bad = ParseLimits(json{{"b0_abs_deg_per_h", "0.1"}});
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().code, core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(bad.error().message, "limits.b0_abs_deg_per_h must be a number");

  for (const json& j : {json::array({1}), json(8.64), json("x")}) {
    SCOPED_TRACE(j.dump());
    bad = ParseLimits(j);
    ASSERT_FALSE(bad.ok());
    EXPECT_EQ(bad.error().code, core::ErrorCode::kInvalidArgument);
  }
}

// The profile's aging alarm limits (reports/aging_limits.h): accepted
// beside core::Limits' keys, and every unknown name refused with the list.
TEST(WindowFit, LimitsAcceptAgingLimitsAndRefuseUnknownAgingKeys) {
  const json ok = json::parse(R"({"a0_abs_deg_per_h": 0.2, "aging": {
      "a0_deg_per_h": {"max_slope_per_30d": 0.002, "max_jump": 0.01},
      "residual_std_inner_arcsec": {"max_jump": 1.5}}})");
  auto l = ParseLimits(ok);
  ASSERT_TRUE(l.ok()) << l.error().message;
  EXPECT_EQ(l->a0_abs_deg_per_h, 0.2);
  auto aging = ParseAgingLimits(ok["aging"]);
  ASSERT_TRUE(aging.ok());
  ASSERT_EQ(aging->size(), 2u);
  EXPECT_EQ(aging->at("a0_deg_per_h").max_abs_slope_per_30d, 0.002);
  EXPECT_EQ(aging->at("a0_deg_per_h").max_abs_jump, 0.01);
  EXPECT_FALSE(aging->at("residual_std_inner_arcsec").max_abs_slope_per_30d.has_value());
  EXPECT_EQ(aging->at("residual_std_inner_arcsec").max_abs_jump, 1.5);

  auto bad = ParseLimits(json::parse(R"({"aging": {"a0": {"max_jump": 1}}})"));
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().code, core::ErrorCode::kInvalidArgument);
  EXPECT_EQ(bad.error().message,
            "unknown aging coefficient 'a0' in limits.aging; valid: a0_deg_per_h, a1_per_h, "
            "a2_per_h, b0_deg_per_h, b1_per_h, b2_per_h, omega_d_rad_s, "
            "residual_std_inner_arcsec, residual_std_outer_arcsec, warmup_h");
  bad = ParseLimits(json::parse(R"({"aging": {"a0_deg_per_h": {"max_slope": 1}}})"));
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().message,
            "unknown aging limit 'max_slope' in limits.aging.a0_deg_per_h; valid: "
            "max_slope_per_30d, max_jump");
  bad = ParseLimits(json::parse(R"({"aging": {"a0_deg_per_h": {"max_jump": -1}}})"));
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().message, "limits.aging.a0_deg_per_h.max_jump must be a number >= 0");
  for (const char* text : {R"({"aging": 1})", R"({"aging": {"a0_deg_per_h": 0.1}})",
                           R"({"aging": {"b0_deg_per_h": {"max_jump": "1"}}})"}) {
    SCOPED_TRACE(text);
    bad = ParseLimits(json::parse(text));
    ASSERT_FALSE(bad.ok());
    EXPECT_EQ(bad.error().code, core::ErrorCode::kInvalidArgument);
  }
  // A stored profile whose aging limits do not parse is corrupt, not empty.
  EXPECT_EQ(ProfileAgingLimits(R"({"aging": {"zz": {}}})").error().code,
            core::ErrorCode::kCorruptLimits);
  EXPECT_TRUE(ProfileAgingLimits(R"({"a0_abs_deg_per_h": 1})")->empty());
}

TEST(WindowFit, CoverageBelowTheMinimumIsReportedWithItsGaps) {
  const double t0 = 1.7e9, dt = 10;
  // 24 h fit window with a 4 h hole (coverage 20/24), a full 24 h evaluation.
  const double hole_from = t0 + 6 * 3600, hole_to = t0 + 10 * 3600;
  const core::Series s = Regular(t0, 2 * kDay + dt, dt, hole_from, hole_to);
  const WindowSpec w{t0, t0 + kDay, t0 + 2 * kDay};

  const CoverageCheck low = CheckCoverage(s, w, 0.9);
  EXPECT_FALSE(low.sufficient);
  EXPECT_EQ(low.min_coverage, 0.9);
  EXPECT_NEAR(low.fit.coverage, 20.0 / 24, 1e-3);
  EXPECT_NEAR(low.eval.coverage, 1.0, 1e-3);
  ASSERT_EQ(low.fit.gaps.size(), 1u);
  // A gap runs from the last sample before it to the first after it.
  EXPECT_NEAR(low.fit.gaps[0].from_s, hole_from - dt, 1e-6);
  EXPECT_NEAR(low.fit.gaps[0].to_s, hole_to, 1e-6);
  EXPECT_NEAR(low.fit.longest_gap_s, hole_to - hole_from + dt, 1e-6);
  EXPECT_TRUE(low.eval.gaps.empty());

  const json j = InsufficientDataJson(low);
  EXPECT_EQ(j["status"], "insufficient_data");
  EXPECT_EQ(j["min_coverage"], 0.9);
  ASSERT_EQ(j["fit_window"]["gaps"].size(), 1u);
  EXPECT_NEAR(j["fit_window"]["gaps"][0]["duration_s"].get<double>(), hole_to - hole_from + dt,
              1e-6);
  EXPECT_EQ(j["eval_window"]["gap_count"], 0);

  // The same window is sufficient at a minimum below its coverage.
  EXPECT_TRUE(CheckCoverage(s, w, 0.8).sufficient);
  // A full record is sufficient at 0.9.
  EXPECT_TRUE(CheckCoverage(Regular(t0, 2 * kDay + dt, dt), w, 0.9).sufficient);

  // Fewer than two samples: nothing is covered, each whole window is a gap.
  core::Series one;
  one.push_back(t0, 0.1, 2.0);
  const CoverageCheck none = CheckCoverage(one, w, 0.9);
  EXPECT_FALSE(none.sufficient);
  EXPECT_EQ(none.fit.coverage, 0);
  ASSERT_EQ(none.eval.gaps.size(), 1u);
  EXPECT_EQ(none.eval.gaps[0].from_s, w.fit_to);
  EXPECT_EQ(none.eval.gaps[0].to_s, w.eval_to);
}

TEST(WindowFit, EmptyMisorderedAndTooShortWindowsAreErrorsWithTheirCodes) {
  const double t0 = 1.7e9;
  const core::Series s = Regular(t0, 2 * kDay, 60);
  const auto code = [](const core::Result<FitOutcome>& r) {
    return r.ok() ? std::string("ok") : std::string(core::ErrorCodeName(r.error().code));
  };
  // Not fit_from < fit_to < eval_to.
  EXPECT_EQ(
      code(RunWindowFit(s, {t0 + kDay, t0 + kDay, t0 + 2 * kDay}, {}, core::Method::kRefined)),
      "bad_window");
  EXPECT_EQ(code(RunWindowFit(s, {t0, t0 + kDay, t0 + kDay}, {}, core::Method::kRefined)),
            "bad_window");
  // No sample before fit_to.
  EXPECT_EQ(code(RunWindowFit(core::Series{}, {t0, t0 + kDay, t0 + 2 * kDay}, {},
                              core::Method::kRefined)),
            "empty_window");
  EXPECT_EQ(code(RunWindowFit(Load(s, t0 + kDay, t0 + 2 * kDay), {t0, t0 + 3600, t0 + kDay}, {},
                              core::Method::kRefined)),
            "empty_window");
  // A 2 h fit window: below the 6 h the identification needs.
  EXPECT_EQ(code(RunWindowFit(Load(s, t0, t0 + kDay), {t0, t0 + 2 * 3600, t0 + kDay}, {},
                              core::Method::kRefined)),
            "window_too_short");
}

// On a large cone the paper-form curve is not the motion (core/METHOD.md
// §5.4): the exact prediction decides the verdict, and the stored figure
// data show what it judged — the day-3 residuals of the exact trajectory
// (noise-free: a fraction of an arcsecond, where the paper form leaves ~6″)
// and the exact curve as the nominal one.
TEST(WindowFit, LargeConeFiguresShowTheExactPrediction) {
  constexpr double kNoiseFreeArcsec = 0.5;   // |residual| of the exact prediction, noise-free
  constexpr double kPaperFormMinArcsec = 2;  // the paper form's systematic residual exceeds it
  core::SamplingOptions s;
  s.days = 3;
  s.rate_hz = 1;
  s.seed = 3;
  core::ServoOptions g = Gyro();
  g.theta_y0_deg = 8;
  const core::Series rec = core::SimulateServo(s, g).value();
  const double t0 = rec.t_s.front();
  const WindowSpec w{t0 + kDay, t0 + 2 * kDay, t0 + 3 * kDay};
  const core::Series loaded = Load(rec, w.fit_from, w.eval_to);
  auto out = RunWindowFit(loaded, w, core::Limits{}, core::Method::kRefined);
  ASSERT_TRUE(out.ok()) << out.error().message;
  ASSERT_GT(out->result["residuals"]["inner"]["std_arcsec"].get<double>(), 0);
  const json& res = out->series["residual_series"];
  ASSERT_GT(res["t"].size(), 100u);
  double max_abs = 0;
  for (const char* axis : {"inner_arcsec", "outer_arcsec"}) {
    for (const json& v : res[axis]) max_abs = std::max(max_abs, std::abs(v.get<double>()));
  }
  EXPECT_LT(max_abs, kNoiseFreeArcsec);
  EXPECT_EQ(out->series["nominal_series"]["curve"], "exact");
  // The nominal curve follows the record within the same bound: compare it
  // with the raw samples at the nominal times nearest to each.
  const json& nom = out->series["nominal_series"];
  std::size_t j = 0;
  double worst = 0;
  for (std::size_t i = 0; i < nom["t"].size(); ++i) {
    const double t = nom["t"][i].get<double>();
    while (j + 1 < loaded.size() && loaded.t_s[j + 1] <= t) ++j;
    if (std::abs(loaded.t_s[j] - t) > 1e-6) continue;  // only exact sample times
    worst = std::max(worst, std::abs(nom["theta_y"][i].get<double>() - loaded.theta_y_deg[j]) *
                                core::kArcsecPerDeg);
  }
  EXPECT_LT(worst, kNoiseFreeArcsec);
  // Control: the paper-form curve misses this cone by more than the bound.
  auto paper = core::RunCampaign(loaded, out->options);
  ASSERT_TRUE(paper.ok());
  EXPECT_GT(
      std::max(paper->evaluation.inner.max_abs_arcsec, paper->evaluation.outer.max_abs_arcsec),
      kPaperFormMinArcsec);
}

}  // namespace
}  // namespace servodrift::server
