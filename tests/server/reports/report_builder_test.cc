// Acceptance reports: figure series of a real simulated campaign, the report
// JSON (determinism, history deltas, verdict counts) and the HTML page
// (parsed by Python's XML and HTML parsers, escaping, figures).
#include "reports/report_builder.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "core/simulator.h"
#include "reports/fit_format.h"
#include "support/html_check.h"
#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr double kExactTol = 1e-12;
constexpr double kTimeTolS = 1e-6;    // figure times (Unix s), to 1 µs
constexpr double kStatTol = 1e-9;     // a coverage or z score computed from stored values
constexpr double kAspectTolPx = 1.0;  // width vs height of an equal-aspect SVG panel, px
constexpr int kFigurePoints = 2000;

// One simulated 3-day, 1 Hz campaign shared by the tests (~0.1 s), and the
// stored fit JSON a fit handler would save for it.
class ReportTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    core::SamplingOptions sampling;
    sampling.days = 3;
    sampling.rate_hz = 1;
    sampling.noise_x_arcsec = 2.01;
    sampling.noise_y_arcsec = 7.45;
    sampling.seed = 7;
    core::ModelFormOptions model;  // the paper's α, β; ωd = ωe
    model.t0_unix_s = sampling.start_unix_s + 86400.0;
    auto record = core::SimulateModelForm(sampling, model);
    ASSERT_TRUE(record.ok()) << record.error().message;
    record_ = new core::Series(std::move(record).value());
    const core::CampaignOptions options;
    auto result = core::RunCampaign(*record_, options);
    ASSERT_TRUE(result.ok()) << result.error().name() << ": " << result.error().message;
    result_ = new core::CampaignResult(std::move(result).value());

    json stored = CampaignToJson(*result_, options);
    stored.update(FigureSeries(*record_, *result_, kFigurePoints));
    const core::Evaluation& ev = result_->evaluation;
    const Decimated3 res = MinMaxDecimate(ev.t_s, ev.inner_arcsec, ev.outer_arcsec, 20'000);
    stored["residual_series"] = {{"t", res.t}, {"inner_arcsec", res.a}, {"outer_arcsec", res.b}};
    fit_json_ = new std::string(stored.dump());
  }
  static void TearDownTestSuite() {
    delete record_;
    delete result_;
    delete fit_json_;
    record_ = nullptr;
    result_ = nullptr;
    fit_json_ = nullptr;
  }
  void SetUp() override { ASSERT_NE(fit_json_, nullptr) << "campaign failed in SetUpTestSuite"; }

  // A campaign of the simulated fit for gyro `serial`.
  static ReportCampaign Campaign(const std::string& serial, std::int64_t run_id,
                                 std::int64_t fit_id) {
    ReportCampaign c;
    c.run.id = run_id;
    c.run.gyro_id = 3;
    c.run.gyro_serial = serial;
    c.run.gyro_model = "DTG-2";
    c.run.table_id = 1;
    c.run.table_name = "lab-1";
    c.run.latitude_deg = 45.75;
    c.run.status = RunStatus::kFinished;
    c.run.created_at = result_->fit_window.from_s - 86400;
    c.fit.id = fit_id;
    c.fit.run_id = run_id;
    c.fit.method = "refined";
    c.fit.trigger = "auto";
    c.fit.fit_from = result_->fit_window.from_s;
    c.fit.fit_to = result_->fit_window.to_s;
    c.fit.eval_from = result_->eval_window.from_s;
    c.fit.eval_to = result_->eval_window.to_s;
    c.fit.created_at = c.fit.eval_to + 60;
    c.fit.result_json = *fit_json_;
    c.samples_sha256 = std::string(64, 'a');
    return c;
  }

  static ReportMeta Meta() {
    ReportMeta m;
    m.software_version = "0.1.0";
    m.generated_at = 1767499200;
    m.since = 1767412800;
    m.until = 1767499200;
    m.kind = "nightly";
    return m;
  }

  static core::Series* record_;
  static core::CampaignResult* result_;
  static std::string* fit_json_;
};
core::Series* ReportTest::record_ = nullptr;
core::CampaignResult* ReportTest::result_ = nullptr;
std::string* ReportTest::fit_json_ = nullptr;

std::vector<double> Doubles(const json& a) {
  std::vector<double> v;
  for (const json& x : a) v.push_back(x.get<double>());
  return v;
}

// ---------------------------------------------------------------------------
// MinMaxDecimate

TEST(MinMaxDecimateTest, ShortInputIsReturnedUnchanged) {
  const std::vector<double> t = {1, 2, 3}, a = {4, 5, 6}, b = {7, 8, 9};
  const Decimated3 d = MinMaxDecimate(t, a, b, 10);
  EXPECT_EQ(d.t, t);
  EXPECT_EQ(d.a, a);
  EXPECT_EQ(d.b, b);
}

TEST(MinMaxDecimateTest, KeepsEveryBucketsExtremesAndTheCap) {
  constexpr std::size_t kN = 100'000;
  std::vector<double> t(kN), a(kN), b(kN);
  for (std::size_t i = 0; i < kN; ++i) {
    t[i] = static_cast<double>(i);
    a[i] = std::sin(static_cast<double>(i) * 1e-3);
    b[i] = std::cos(static_cast<double>(i) * 1e-3);
  }
  a[31'337] = 50;   // a single-sample spike up
  b[77'777] = -40;  // and one down
  const Decimated3 d = MinMaxDecimate(t, a, b, 1000);
  ASSERT_LE(d.t.size(), 1000u);
  ASSERT_GE(d.t.size(), 998u);
  EXPECT_EQ(*std::max_element(d.a.begin(), d.a.end()), 50);
  EXPECT_EQ(*std::min_element(d.b.begin(), d.b.end()), -40);
  EXPECT_TRUE(std::is_sorted(d.t.begin(), d.t.end()));
  EXPECT_EQ(d.t.front(), 0);
  EXPECT_EQ(d.t.back(), static_cast<double>(kN - 1));
}

// ---------------------------------------------------------------------------
// FigureSeries

TEST_F(ReportTest, FigureSeriesCoversDaysTwoAndThreeWithinTheCap) {
  const json f = FigureSeries(*record_, *result_, 500);
  const std::vector<double> rt = Doubles(f["raw_series"]["t"]);
  const std::vector<double> rx = Doubles(f["raw_series"]["theta_x"]);
  const std::vector<double> ry = Doubles(f["raw_series"]["theta_y"]);
  ASSERT_LE(rt.size(), 500u);
  ASSERT_GE(rt.size(), 400u);
  ASSERT_EQ(rx.size(), rt.size());
  ASSERT_EQ(ry.size(), rt.size());
  const std::size_t begin = result_->fit_window.begin, end = result_->eval_window.end;
  EXPECT_EQ(rt.front(), record_->t_s[begin]);
  EXPECT_EQ(rt.back(), record_->t_s[end - 1]);
  EXPECT_GE(rt.front(), result_->fit_window.from_s);
  EXPECT_LT(rt.back(), result_->eval_window.to_s);
  // The extremes of days 2–3 survive the decimation exactly.
  const auto x0 = record_->theta_x_deg.begin() + static_cast<std::ptrdiff_t>(begin);
  const auto x1 = record_->theta_x_deg.begin() + static_cast<std::ptrdiff_t>(end);
  EXPECT_EQ(*std::max_element(rx.begin(), rx.end()), *std::max_element(x0, x1));
  EXPECT_EQ(*std::min_element(rx.begin(), rx.end()), *std::min_element(x0, x1));

  const std::vector<double> nt = Doubles(f["nominal_series"]["t"]);
  const std::vector<double> nx = Doubles(f["nominal_series"]["theta_x"]);
  const std::vector<double> ny = Doubles(f["nominal_series"]["theta_y"]);
  ASSERT_EQ(nt.size(), 500u);
  ASSERT_EQ(nx.size(), 500u);
  ASSERT_EQ(ny.size(), 500u);
  EXPECT_EQ(nt.front(), rt.front());
  EXPECT_NEAR(nt.back(), rt.back(), kTimeTolS);
  const double step = (nt.back() - nt.front()) / 499.0;
  for (std::size_t i = 0; i < nt.size(); i += 97) {
    EXPECT_NEAR(nt[i] - nt.front(), step * static_cast<double>(i), kTimeTolS) << i;
    const core::AnglePair p = core::EvaluateModel(result_->model, nt[i]);
    EXPECT_NEAR(nx[i], p.theta_x_deg, kExactTol);
    EXPECT_NEAR(ny[i], p.theta_y_deg, kExactTol);
  }
  // The nominal curve follows the data: its extremes lie within the noise
  // (≤ ~35″ for 4.5σ of the outer axis's 7.45″; 0.02° = 72″) of the measured ones.
  constexpr double kFollowTolDeg = 2e-2;
  EXPECT_NEAR(*std::max_element(nx.begin(), nx.end()), *std::max_element(x0, x1), kFollowTolDeg);
  EXPECT_NEAR(*std::min_element(ny.begin(), ny.end()), *std::min_element(ry.begin(), ry.end()),
              kFollowTolDeg);
}

TEST_F(ReportTest, FigureSeriesKeepsASpike) {
  core::Series spiked = *record_;
  const std::size_t i = result_->eval_window.begin + 12'345;
  spiked.theta_y_deg[i] = 30.0;
  const json f = FigureSeries(spiked, *result_, 300);
  const std::vector<double> ry = Doubles(f["raw_series"]["theta_y"]);
  EXPECT_EQ(*std::max_element(ry.begin(), ry.end()), 30.0);
}

// ---------------------------------------------------------------------------
// BuildReport

TEST_F(ReportTest, ReportIsDeterministicAndSortedBySerial) {
  std::vector<ReportCampaign> in = {Campaign("SN-B", 11, 21), Campaign("SN-A", 10, 20)};
  in[0].history.push_back(Campaign("SN-B", 5, 9).fit);
  const json r1 = BuildReport(Meta(), in);
  const json r2 = BuildReport(Meta(), in);
  std::reverse(in.begin(), in.end());
  const json r3 = BuildReport(Meta(), in);
  EXPECT_EQ(r1.dump(), r2.dump());
  EXPECT_EQ(r1.dump(), r3.dump()) << "input order must not matter";

  ASSERT_EQ(r1["campaigns"].size(), 2u);
  EXPECT_EQ(r1["campaigns"][0]["serial"], "SN-A");
  EXPECT_EQ(r1["campaigns"][1]["serial"], "SN-B");
  EXPECT_EQ(r1["format"], "servodrift-report/1");
  EXPECT_EQ(r1["meta"]["kind"], "nightly");
  EXPECT_EQ(r1["meta"]["generated_at"], 1767499200.0);
  EXPECT_EQ(r1["meta"]["software_version"], "0.1.0");

  const json& c = r1["campaigns"][0];
  EXPECT_EQ(c["run"]["id"], 10);
  EXPECT_EQ(c["fit"]["id"], 20);
  EXPECT_EQ(c["table"]["name"], "lab-1");
  EXPECT_EQ(c["samples_sha256"], std::string(64, 'a'));
  EXPECT_EQ(c["method"], "refined");
  EXPECT_TRUE(c["options"].is_object());
  EXPECT_EQ(c["verdict"]["result"], "pass");
  EXPECT_EQ(c["verdict"]["checks"].size(), 2u);
  EXPECT_EQ(c["verdict"]["limits"]["residual_std_inner_arcsec"], 8.64);
  EXPECT_NEAR(c["residuals"]["inner"]["std_arcsec"].get<double>(),
              result_->evaluation.inner.std_arcsec, kExactTol);
  EXPECT_NEAR(c["windows"]["eval"]["coverage"].get<double>(), 1.0, kStatTol);
  EXPECT_NEAR(c["drift"]["a0_deg_per_h"].get<double>(), result_->drift.a0_deg_per_h.value,
              kExactTol);
  EXPECT_TRUE(c["model"]["inner"].contains("alpha0_deg_se"));
  EXPECT_TRUE(c["change"].is_null()) << "no history";
  EXPECT_TRUE(r1["campaigns"][1]["change"].is_object());
  // Figure series copied, and the 20 000-point residual series capped.
  EXPECT_LE(c["figures"]["residual_series"]["t"].size(), static_cast<std::size_t>(kFigurePoints));
  EXPECT_GE(c["figures"]["residual_series"]["t"].size(), kFigurePoints - 2u);
  EXPECT_EQ(c["figures"]["raw_series"]["t"].size(),
            json::parse(*fit_json_)["raw_series"]["t"].size());
  EXPECT_EQ(c["figures"]["nominal_series"]["theta_x"].size(), kFigurePoints);
}

// A fit JSON with the compared quantities set to chosen numbers.
std::string SyntheticFit(double std_inner, double a0, double a0_se, const std::string& verdict) {
  json j = {
      {"method", "refined"},
      {"residuals",
       {{"inner", {{"mean_arcsec", 0.1}, {"std_arcsec", std_inner}}},
        {"outer", {{"mean_arcsec", -0.2}, {"std_arcsec", 7.0}}}}},
      {"drift", {{"a0_deg_per_h", a0}, {"a0_deg_per_h_se", a0_se}}},
      {"verdict", {{"result", verdict}, {"limits", json::object()}, {"checks", json::array()}}}};
  return j.dump();
}

TEST(BuildReportTest, HistoryDeltasAgainstPreviousAndMean) {
  ReportCampaign c;
  c.run.gyro_serial = "G1";
  c.fit.id = 30;
  c.fit.result_json = SyntheticFit(2.0, 0.010, 0.0003, "pass");
  FitRecord oldest, previous;
  oldest.id = 10;
  oldest.run_id = 1;
  oldest.result_json = SyntheticFit(3.0, 0.014, 0.0002, "fail");
  previous.id = 20;
  previous.run_id = 2;
  previous.eval_to = 1767400000;
  previous.method = "refined";
  previous.result_json = SyntheticFit(2.5, 0.011, 0.0004, "marginal");
  c.history = {oldest, previous};
  // A third earlier fit that lacks a0: it counts in the std mean only.
  FitRecord partial;
  partial.id = 5;
  json pj = json::parse(SyntheticFit(3.5, 0, 0, "pass"));
  pj.erase("drift");
  partial.result_json = pj.dump();
  c.history.insert(c.history.begin(), partial);

  const json r = BuildReport(ReportMeta{}, std::span<const ReportCampaign>(&c, 1));
  const json& ch = r["campaigns"][0]["change"];
  ASSERT_TRUE(ch.is_object());
  EXPECT_EQ(ch["vs_previous"]["fit_id"], 20);
  EXPECT_EQ(ch["vs_previous"]["run_id"], 2);
  const json& p = ch["vs_previous"]["values"];
  EXPECT_NEAR(p["residual_std_inner_arcsec"]["delta"].get<double>(), -0.5, kExactTol);
  EXPECT_NEAR(p["residual_std_inner_arcsec"]["previous"].get<double>(), 2.5, kExactTol);
  EXPECT_TRUE(p["residual_std_inner_arcsec"]["z"].is_null()) << "no SE for a residual std";
  EXPECT_NEAR(p["a0_deg_per_h"]["delta"].get<double>(), -0.001, kExactTol);
  EXPECT_NEAR(p["a0_deg_per_h"]["z"].get<double>(), -2.0, kStatTol);  // −0.001 / √(3² + 4²)e-4
  EXPECT_TRUE(p["b0_deg_per_h"]["delta"].is_null()) << "absent in both fits";

  const json& m = ch["vs_mean"]["values"];
  EXPECT_EQ(ch["vs_mean"]["count"], 3);
  EXPECT_EQ(m["residual_std_inner_arcsec"]["n"], 3);
  EXPECT_NEAR(m["residual_std_inner_arcsec"]["mean"].get<double>(), 3.0, kExactTol);
  EXPECT_NEAR(m["residual_std_inner_arcsec"]["delta"].get<double>(), -1.0, kExactTol);
  EXPECT_NEAR(m["residual_std_inner_arcsec"]["std"].get<double>(), 0.5, kExactTol);
  EXPECT_EQ(m["a0_deg_per_h"]["n"], 2);
  EXPECT_NEAR(m["a0_deg_per_h"]["mean"].get<double>(), 0.0125, kExactTol);
  EXPECT_NEAR(m["a0_deg_per_h"]["delta"].get<double>(), -0.0025, kExactTol);
  EXPECT_NEAR(m["a0_deg_per_h"]["std"].get<double>(), std::sqrt(2 * 0.0015 * 0.0015), kExactTol);

  const json& hist = r["campaigns"][0]["history"];
  ASSERT_EQ(hist.size(), 3u);
  EXPECT_EQ(hist[1]["verdict"], "fail");
  EXPECT_EQ(hist[2]["verdict"], "marginal");
  EXPECT_TRUE(hist[0]["a0_deg_per_h"].is_null());
}

// The history section judges the aging with the gyro model's profile
// limits (ReportCampaign::aging_limits): a0 rises by 0.006 °/h per 30 days
// over four campaigns, over a 0.002 slope limit; its jumps of 0.006 stay
// under a 0.01 jump limit. Without limits nothing is flagged.
TEST(BuildReportTest, HistoryStatsAgingAlarmFromProfileLimits) {
  constexpr double kT0 = 1.75e9, kMonth = 30 * 86400.0;
  ReportCampaign c;
  c.run.gyro_serial = "G-AGE";
  c.fit.id = 40;
  c.fit.fit_from = kT0 + 3 * kMonth;
  c.fit.result_json = SyntheticFit(2.0, 0.028, 0.001, "pass");
  for (int i = 0; i < 3; ++i) {
    FitRecord f;
    f.id = 10 + i;
    f.run_id = 1 + i;
    f.fit_from = kT0 + i * kMonth;
    f.result_json = SyntheticFit(2.0, 0.010 + 0.006 * i, 0.001, "pass");
    c.history.push_back(f);
  }
  const json plain = BuildReport(ReportMeta{}, std::span<const ReportCampaign>(&c, 1));
  const json& pa = plain["campaigns"][0]["history_stats"]["a0_deg_per_h"]["aging"];
  EXPECT_NEAR(pa["slope_per_30d"].get<double>(), 0.006, kExactTol);
  EXPECT_EQ(pa["slope_exceeds"], false);
  EXPECT_TRUE(pa["limits"]["slope_per_30d"].is_null());

  c.aging_limits["a0_deg_per_h"] = core::AgingLimits{0.002, 0.01};
  const json r = BuildReport(ReportMeta{}, std::span<const ReportCampaign>(&c, 1));
  const json& a = r["campaigns"][0]["history_stats"]["a0_deg_per_h"]["aging"];
  EXPECT_EQ(a["slope_exceeds"], true);
  EXPECT_EQ(a["jump_exceeds"], false);
  EXPECT_EQ(a["limits"]["slope_per_30d"], 0.002);
  EXPECT_EQ(a["limits"]["jump"], 0.01);
  const std::string html = RenderReportHtml(r);
  EXPECT_NE(html.find("Aging alarm"), std::string::npos);
  EXPECT_NE(html.find("slope over 0.002 / 30 d"), std::string::npos);
  EXPECT_EQ(RenderReportHtml(plain).find("slope over"), std::string::npos);
}

TEST(BuildReportTest, SummaryCountsVerdicts) {
  std::vector<ReportCampaign> in(5);
  const char* verdicts[] = {"pass", "fail", "marginal", "pass", "pass"};
  const char* serials[] = {"A", "B", "C", "A", "D"};
  for (int i = 0; i < 5; ++i) {
    in[static_cast<std::size_t>(i)].run.gyro_serial = serials[i];
    in[static_cast<std::size_t>(i)].fit.id = i;
    in[static_cast<std::size_t>(i)].fit.result_json = SyntheticFit(2, 0, 0, verdicts[i]);
  }
  in[4].fit.result_json = "{not json";
  const json r = BuildReport(ReportMeta{}, in);
  EXPECT_EQ(r["summary"]["campaigns"], 5);
  EXPECT_EQ(r["summary"]["gyros"], 4);
  EXPECT_EQ(r["summary"]["pass"], 2);
  EXPECT_EQ(r["summary"]["fail"], 1);
  EXPECT_EQ(r["summary"]["marginal"], 1);
  EXPECT_EQ(r["summary"]["unknown"], 1);
  const json& bad = r["campaigns"][4];
  EXPECT_EQ(bad["serial"], "D");
  EXPECT_TRUE(bad.contains("error"));
  EXPECT_TRUE(bad["figures"]["raw_series"].is_null());
  // Renders without throwing even with the broken fit.
  EXPECT_NE(RenderReportHtml(r).find("unknown"), std::string::npos);
}

// ---------------------------------------------------------------------------
// SVG kit

TEST(SvgTest, NiceTicksAreRoundAndInRange) {
  EXPECT_EQ(svg::NiceTicks(0, 10), (std::vector<double>{0, 2, 4, 6, 8, 10}));
  const std::vector<double> t = svg::NiceTicks(-0.37, 1.42);
  ASSERT_GE(t.size(), 4u);
  const double step = t[1] - t[0];
  EXPECT_NEAR(step, 0.2, kExactTol);
  for (double v : t) {
    EXPECT_GE(v, -0.37);
    EXPECT_LE(v, 1.42);
    EXPECT_NEAR(std::remainder(v, step), 0.0, kExactTol) << v;
  }
  EXPECT_NE(std::find(t.begin(), t.end(), 0.0), t.end());
  EXPECT_EQ(svg::NiceTicks(3, 3), (std::vector<double>{3}));
  EXPECT_TRUE(svg::NiceTicks(0, std::nan("")).empty());
  EXPECT_EQ(svg::TickLabel(0.25, 0.05), "0.25");
  EXPECT_EQ(svg::TickLabel(-3, 1), "-3");
  EXPECT_EQ(svg::TickLabel(24, 6), "24");
  EXPECT_EQ(svg::TickLabel(0, 0.1), "0.0");
  EXPECT_EQ(svg::TickLabel(-0.0, 1), "0");
  EXPECT_EQ(svg::TickLabel(2e-5, 1e-5), "2.00e-05");
}

TEST(SvgTest, EscapesMarkup) {
  EXPECT_EQ(svg::Escape("<a href=\"x\">&'</a>"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;&lt;/a&gt;");
  EXPECT_EQ(svg::Escape(std::string("a\x01z")), "a?z");
}

// The pixel bounding box of the first polyline of an SVG text.
struct Box {
  double x0 = 1e9, x1 = -1e9, y0 = 1e9, y1 = -1e9;
};
Box FirstPolylineBox(const std::string& s) {
  Box b;
  const std::size_t p = s.find("points=\"");
  if (p == std::string::npos) return b;
  std::istringstream in(s.substr(p + 8, s.find('"', p + 8) - p - 8));
  double x, y;
  char comma;
  while (in >> x >> comma >> y) {
    b.x0 = std::min(b.x0, x);
    b.x1 = std::max(b.x1, x);
    b.y0 = std::min(b.y0, y);
    b.y1 = std::max(b.y1, y);
  }
  return b;
}

TEST(SvgTest, EqualAspectDrawsACircleRound) {
  svg::Panel p;
  p.equal_aspect = true;
  svg::Line l;
  for (int i = 0; i <= 360; ++i) {
    l.x.push_back(2 + std::cos(i * std::numbers::pi / 180));
    l.y.push_back(-1 + std::sin(i * std::numbers::pi / 180));
  }
  p.lines.push_back(l);
  const std::string s = svg::Render(std::span<const svg::Panel>(&p, 1), "circle", 720, 250);
  const Box b = FirstPolylineBox(s);
  EXPECT_GT(b.x1 - b.x0, 100);
  EXPECT_NEAR(b.x1 - b.x0, b.y1 - b.y0, kAspectTolPx);
}

TEST(SvgTest, LogAxesUseDecadesAndSkipNonPositive) {
  svg::Panel p;
  p.log_x = p.log_y = true;
  p.lines.push_back({{1, 10, 100, 0, 1000}, {1e-2, 5e-3, 2e-3, 1, 1e-3}, "#000", 1, false, true});
  p.whiskers.push_back({10, 4e-3, 6e-3, "#000"});
  const std::string s = svg::Render(std::span<const svg::Panel>(&p, 1), "adev");
  EXPECT_NE(s.find(">10<tspan dy=\"-5\" font-size=\"8\">-3</tspan>"), std::string::npos);
  EXPECT_NE(s.find(">10<tspan dy=\"-5\" font-size=\"8\">3</tspan>"), std::string::npos);
  // The 0 splits the line into a 3-point and a 1-point piece: one polyline.
  std::size_t polylines = 0;
  for (std::size_t at = s.find("<polyline"); at != std::string::npos;
       at = s.find("<polyline", at + 1)) {
    ++polylines;
  }
  EXPECT_EQ(polylines, 1u);
  std::size_t circles = 0;
  for (std::size_t at = s.find("<circle"); at != std::string::npos;
       at = s.find("<circle", at + 1)) {
    ++circles;
  }
  EXPECT_EQ(circles, 4u);
}

// ---------------------------------------------------------------------------
// HTML

TEST_F(ReportTest, HtmlParsesEscapesAndHasFourFiguresPerCampaign) {
  const std::string evil = "<script>alert('x')</script> & \"q\"";
  std::vector<ReportCampaign> in = {Campaign(evil, 12, 22), Campaign("SN-A", 10, 20)};
  in[0].history.push_back(Campaign(evil, 4, 8).fit);
  in[0].run.table_name = "<b>table</b>";
  const auto start = std::chrono::steady_clock::now();
  const json report = BuildReport(Meta(), in);
  const std::string html = RenderReportHtml(report);
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  std::cout << "[ report ] 2 campaigns: BuildReport+RenderReportHtml " << ms << " ms, HTML "
            << html.size() << " bytes, JSON " << report.dump().size() << " bytes\n";

  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("<b>table"), std::string::npos);
  EXPECT_NE(html.find("&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt; &amp; &quot;q&quot;"),
            std::string::npos);
  EXPECT_NE(html.find("@page"), std::string::npos);
  EXPECT_NE(html.find("size: A4"), std::string::npos);
  EXPECT_NE(html.find("page-break-before"), std::string::npos);

  test_support::TempDir dir("report_test_");
  const json parsed = test_support::InspectHtml(dir, html);
  ASSERT_TRUE(parsed.is_object());
  EXPECT_EQ(parsed["root"], "html");
  EXPECT_EQ(parsed["scripts"], 0);
  EXPECT_EQ(parsed["external"], 0);
  EXPECT_EQ(parsed["styles"], 1);
  EXPECT_FALSE(parsed["html_tags"].contains("script"));
  ASSERT_EQ(parsed["campaigns"].size(), 2u);
  // Sorted: "<script>…" sorts before "SN-A" ('<' < 'S').
  EXPECT_EQ(parsed["campaigns"][0]["h2"], "Gyro " + evil + " — run #12");
  EXPECT_EQ(parsed["campaigns"][1]["h2"], "Gyro SN-A — run #10");
  for (const json& c : parsed["campaigns"]) {
    EXPECT_GE(c["svg"].get<int>(), 4);
    // 2 (Fig. a: raw + nominal) × 2 panels + 2 (b) + 2 (c) + 2 (d).
    EXPECT_GE(c["polylines"].get<int>(), 10);
    EXPECT_GE(c["min_points"].get<int>(), 2);
  }
}

TEST_F(ReportTest, OneCampaignReportSizeAndTime) {
  const ReportCampaign c = Campaign("SN-1", 1, 1);
  const auto start = std::chrono::steady_clock::now();
  const json report = BuildReport(Meta(), std::span<const ReportCampaign>(&c, 1));
  const auto mid = std::chrono::steady_clock::now();
  const std::string html = RenderReportHtml(report);
  const auto end = std::chrono::steady_clock::now();
  const auto ms = [](auto d) { return std::chrono::duration<double, std::milli>(d).count(); };
  std::cout << "[ report ] 1 campaign: BuildReport " << ms(mid - start) << " ms, Render "
            << ms(end - mid) << " ms, HTML " << html.size() << " bytes, JSON "
            << report.dump().size() << " bytes\n";
  // A page of a few hundred kB at most: the figures are decimated.
  EXPECT_LT(html.size(), 600'000u);
  EXPECT_GT(html.size(), 20'000u);
  EXPECT_EQ(html, RenderReportHtml(report)) << "rendering is deterministic";
  // The Allan whiskers are labelled with the confidence they are computed at,
  // and the noise terms are listed (value ± SE or why not identified).
  EXPECT_NE(html.find("with 95 % confidence whiskers"), std::string::npos);
  EXPECT_NE(html.find("Random-drift noise terms"), std::string::npos);
  EXPECT_NE(html.find("white angle / quantisation noise Q"), std::string::npos);
}

TEST(RenderReportHtmlTest, NotEvaluatedWindowsAreListed) {
  json r = BuildReport(ReportMeta{}, {});
  r["not_evaluated"] = json::array(
      {{{"run_id", 7},
        {"serial", "GX-<9>"},
        {"fit_id", 12},
        {"status", "insufficient_data"},
        {"coverage", {{"fit", 0.41}, {"eval", nullptr}}},
        {"error",
         {{"code", "insufficient_data"}, {"message", "fit window coverage 0.41 < 0.9"}}}}});
  const std::string html = RenderReportHtml(r);
  EXPECT_NE(html.find("Not evaluated (1)"), std::string::npos);
  EXPECT_NE(html.find("GX-&lt;9&gt;"), std::string::npos);  // escaped
  EXPECT_NE(html.find("insufficient_data"), std::string::npos);
  EXPECT_NE(html.find("0.410"), std::string::npos);
  EXPECT_NE(html.find("fit window coverage 0.41 &lt; 0.9"), std::string::npos);
  EXPECT_EQ(RenderReportHtml(BuildReport(ReportMeta{}, {})).find("Not evaluated"),
            std::string::npos);
}

TEST(RenderReportHtmlTest, EmptyReportStillRenders) {
  const json r = BuildReport(ReportMeta{}, {});
  EXPECT_EQ(r["summary"]["campaigns"], 0);
  EXPECT_TRUE(r["campaigns"].empty());
  const std::string html = RenderReportHtml(r);
  EXPECT_NE(html.find("No evaluation completed in this period."), std::string::npos);
  EXPECT_EQ(html.find("<svg"), std::string::npos);
}

// A plan with warmup_h "auto" (campaigns/warmup_auto.h): the report names it,
// its maximum and the warm-up the settling time chose.
TEST_F(ReportTest, AnAutoWarmupPlanShowsItsMaximumAndTheWarmupUsed) {
  ReportCampaign c = Campaign("SN-W", 12, 22);
  c.run.plan.warmup_h = 0;
  c.run.plan.warmup_auto = true;
  c.run.plan.warmup_max_h = 30;
  json fit = json::parse(*fit_json_);
  fit["robustness"]["warmup_used_h"] = 9.5;
  c.fit.result_json = fit.dump();
  std::vector<ReportCampaign> in = {c};
  const json r = BuildReport(Meta(), in);
  const json& plan = r["campaigns"][0]["run"]["plan"];
  EXPECT_EQ(plan["warmup_h"], "auto");
  EXPECT_EQ(plan["warmup_max_h"], 30);
  EXPECT_EQ(plan["warmup_used_h"], 9.5);
  const std::string html = RenderReportHtml(r);
  EXPECT_NE(html.find("warm-up auto (at most 30 h, used 9.5 h)"), std::string::npos);
  // A fixed plan keeps its number.
  std::vector<ReportCampaign> fixed = {Campaign("SN-F", 13, 23)};
  const json f = BuildReport(Meta(), fixed);
  EXPECT_TRUE(f["campaigns"][0]["run"]["plan"]["warmup_h"].is_number());
  EXPECT_FALSE(f["campaigns"][0]["run"]["plan"].contains("warmup_max_h"));
}

}  // namespace
}  // namespace servodrift::server

namespace servodrift::server {
namespace {

// A campaign with warnings is visibly marked: the warnings box on its page,
// the codes in the summary table, the count in the summary.
TEST_F(ReportTest, WarningsAreShownAndCounted) {
  ReportCampaign clean = Campaign("SN-A", 10, 20);
  ReportCampaign warned = Campaign("SN-B", 11, 21);
  json fit = json::parse(*fit_json_);
  fit["warnings"] = json::array(
      {{{"code", "outliers"}, {"message", "3 isolated glitch(es) excluded"}, {"value", 3}},
       {{"code", "level_shift"}, {"message", "evaluation window, outer axis: level shift"}}});
  fit["verdict"]["reasons"] = json::array({"evaluation window, outer axis: level shift"});
  warned.fit.result_json = fit.dump();
  std::vector<ReportCampaign> in = {clean, warned};
  const json r = BuildReport(Meta(), in);
  EXPECT_EQ(r["summary"]["with_warnings"], 1);
  EXPECT_TRUE(r["campaigns"][0]["warnings"].empty());
  ASSERT_EQ(r["campaigns"][1]["warnings"].size(), 2u);
  EXPECT_EQ(r["campaigns"][1]["verdict"]["reasons"].size(), 1u);
  const std::string html = RenderReportHtml(r);
  EXPECT_NE(html.find("class=\"warnings\""), std::string::npos);
  EXPECT_NE(html.find("Warnings (2)"), std::string::npos);
  EXPECT_NE(html.find("outliers, level_shift"), std::string::npos);
  EXPECT_NE(html.find("1 with warnings"), std::string::npos);
  EXPECT_NE(html.find("Because: evaluation window"), std::string::npos);
  // Only the warned campaign has a box.
  EXPECT_EQ(html.find("class=\"warnings\""), html.rfind("class=\"warnings\""));
}

// A fit JSON lacking a field the report shows (here: a renamed key) is the
// campaign's error, named in the JSON and on the page, and the cell is an
// explicit "—": never a silently blank cell (reports/stored_fit.h).
TEST_F(ReportTest, MissingFitFieldIsReportedNotBlanked) {
  ReportCampaign c = Campaign("SN-M", 12, 22);
  json fit = json::parse(*fit_json_);
  fit["residuals"]["outer"]["sd_arcsec"] = fit["residuals"]["outer"]["std_arcsec"];
  fit["residuals"]["outer"].erase("std_arcsec");
  c.fit.result_json = fit.dump();
  const json r = BuildReport(Meta(), std::span<const ReportCampaign>(&c, 1));
  const json& rc = r["campaigns"][0];
  ASSERT_TRUE(rc.contains("error")) << rc.dump().substr(0, 400);
  const std::string error = rc["error"].get<std::string>();
  EXPECT_NE(error.find("residuals.outer.std_arcsec: missing"), std::string::npos) << error;
  // The fields that are there are still shown.
  EXPECT_TRUE(rc["residuals"]["inner"]["std_arcsec"].is_number());
  EXPECT_NE(rc["verdict"]["result"], "unknown");
  const std::string html = RenderReportHtml(r);
  EXPECT_NE(html.find("residuals.outer.std_arcsec: missing"), std::string::npos);
  EXPECT_NE(html.find("—"), std::string::npos);

  // The intact fit has no error.
  const ReportCampaign ok = Campaign("SN-M", 12, 22);
  const json r_ok = BuildReport(Meta(), std::span<const ReportCampaign>(&ok, 1));
  EXPECT_FALSE(r_ok["campaigns"][0].contains("error")) << r_ok["campaigns"][0]["error"];
}

// A history fit with a mistyped quantity: its entry says why the value is
// null.
TEST(BuildReportTest, MistypedHistoryFitIsReported) {
  ReportCampaign c;
  c.run.gyro_serial = "G2";
  c.fit.id = 31;
  c.fit.result_json = SyntheticFit(2.0, 0.010, 0.0003, "pass");
  FitRecord previous;
  previous.id = 21;
  json pj = json::parse(SyntheticFit(2.5, 0.011, 0.0004, "pass"));
  pj["drift"]["a0_deg_per_h"] = "0.011";
  previous.result_json = pj.dump();
  c.history = {previous};
  const json r = BuildReport(ReportMeta{}, std::span<const ReportCampaign>(&c, 1));
  const json& rc = r["campaigns"][0];
  EXPECT_FALSE(rc.contains("error"));
  const json& h = rc["history"][0];
  EXPECT_TRUE(h["a0_deg_per_h"].is_null());
  ASSERT_TRUE(h.contains("error"));
  EXPECT_NE(h["error"].get<std::string>().find("drift.a0_deg_per_h: expected a number"),
            std::string::npos);
  EXPECT_TRUE(rc["change"]["vs_previous"]["values"]["a0_deg_per_h"]["delta"].is_null());
}

// Times printed in the lab's zone: a report made for Europe/Berlin records
// the zone and prints a winter time with CET (+01:00) and a summer time with
// CEST (+02:00) — campaign, notes, sign-off and warnings alike; the JSON
// keeps Unix seconds.
TEST_F(ReportTest, BerlinReportPrintsWinterAndSummerTimesWithTheirOffsets) {
  ReportCampaign c = Campaign("SN-TZ", 30, 40);
  const double summer = 1783080120;  // 2026-07-03 12:02:00 UTC
  const double winter = 1767445320;  // 2026-01-03 13:02:00 UTC
  c.signoff = SignoffRecord{1, 30, 40, "accept", "ok", "qa-anna", "qa", "pass", summer};
  json fit = json::parse(*fit_json_);
  fit["warnings"] = json::array({{{"code", "level_shift"},
                                  {"message", "outer axis: level shift"},
                                  {"from", winter},
                                  {"to", winter + 3600}}});
  c.fit.result_json = fit.dump();
  ReportMeta meta = Meta();
  meta.timezone = "Europe/Berlin";
  std::vector<ReportCampaign> in = {c};
  json r = BuildReport(meta, in);
  EXPECT_EQ(r["meta"]["timezone"], "Europe/Berlin");
  EXPECT_EQ(r["meta"]["until"], 1767499200) << "JSON stays Unix seconds";
  r["notes"] = json::array({{{"id", 1},
                             {"run_id", 30},
                             {"serial", "SN-TZ"},
                             {"t_from", summer},
                             {"t_to", nullptr},
                             {"text", "table bumped"},
                             {"author", "op"},
                             {"created_at", summer}}});
  const std::string html = RenderReportHtml(r);
  test_support::TempDir dir("report_tz_");
  EXPECT_TRUE(test_support::InspectHtml(dir, html).is_object()) << "well-formed";
  // meta.until 2026-01-04 04:00 UTC: winter.
  EXPECT_NE(html.find("2026-01-04 05:00:00 CET (+01:00)"), std::string::npos);
  // The note and the sign-off in July: summer.
  EXPECT_NE(html.find("<td>2026-07-03 14:02:00 CEST (+02:00)</td>"), std::string::npos);
  EXPECT_NE(html.find("on 2026-07-03 14:02:00 CEST (+02:00)"), std::string::npos);
  // The warning's span, in the zone.
  EXPECT_NE(html.find("(2026-01-03 14:02:00 CET (+01:00) → 2026-01-03 15:02:00 CET (+01:00))"),
            std::string::npos);
  // The windows of the campaign (January) and the zone named once.
  EXPECT_NE(html.find("Times in Europe/Berlin"), std::string::npos);
  const std::size_t utc_at = html.find(":00 UTC");
  EXPECT_EQ(utc_at, std::string::npos)
      << "no time left in UTC: " << html.substr(utc_at == std::string::npos ? 0 : utc_at - 80, 120);
  EXPECT_EQ(html.find("Z — ok"), std::string::npos) << "no ISO UTC sign-off time";
}

// UTC, the default, prints as before: a report without meta.timezone (made
// before it was recorded), with "UTC" and the default meta render the same
// bytes, with "… UTC" times and no offset.
TEST_F(ReportTest, UtcDefaultRendersTheSameBytesWithOrWithoutTheRecordedZone) {
  ReportCampaign c = Campaign("SN-U", 31, 41);
  c.signoff = SignoffRecord{1, 31, 41, "accept", "ok", "qa-anna", "qa", "pass", 1767445320};
  std::vector<ReportCampaign> in = {c};
  const json r = BuildReport(Meta(), in);
  EXPECT_EQ(r["meta"]["timezone"], "UTC");
  json old = r;
  old["meta"].erase("timezone");
  ReportMeta explicit_utc = Meta();
  explicit_utc.timezone = "UTC";
  const std::string html = RenderReportHtml(r);
  EXPECT_EQ(RenderReportHtml(old), html);
  EXPECT_EQ(RenderReportHtml(BuildReport(explicit_utc, in)), html);
  EXPECT_NE(html.find("2026-01-04 04:00:00 UTC"), std::string::npos);
  EXPECT_NE(html.find("on 2026-01-03T13:02:00Z"), std::string::npos) << "sign-off as before";
  EXPECT_EQ(html.find("(+00:00)"), std::string::npos);
  EXPECT_EQ(html.find("Times in"), std::string::npos);
}

// The page is a function of the stored JSON: re-rendered under another TZ it
// is byte-identical, in the recorded zone; a recorded zone this machine does
// not know prints UTC and says so.
TEST_F(ReportTest, RebuildUsesTheRecordedZoneOnly) {
  std::vector<ReportCampaign> in = {Campaign("SN-R", 32, 42)};
  ReportMeta meta = Meta();
  meta.timezone = "America/New_York";
  const json r = BuildReport(meta, in);
  const std::string stored_html = RenderReportHtml(r);
  const std::string stored_json = r.dump();
  const char* old_tz = std::getenv("TZ");
  const std::string saved = old_tz ? old_tz : "";
  ::setenv("TZ", "Asia/Tokyo", 1);
  ::tzset();
  const std::string rebuilt = RenderReportHtml(json::parse(stored_json));
  if (old_tz) {
    ::setenv("TZ", saved.c_str(), 1);
  } else {
    ::unsetenv("TZ");
  }
  ::tzset();
  EXPECT_EQ(rebuilt, stored_html);
  EXPECT_NE(rebuilt.find("2026-01-03 23:00:00 EST (-05:00)"), std::string::npos);
  json unknown = r;
  unknown["meta"]["timezone"] = "Mars/Olympus";
  const std::string fallback = RenderReportHtml(unknown);
  EXPECT_NE(fallback.find("Time zone &#39;Mars/Olympus&#39; is not in this machine"),
            std::string::npos);
  EXPECT_NE(fallback.find("2026-01-04 04:00:00 UTC"), std::string::npos);
}

}  // namespace
}  // namespace servodrift::server
