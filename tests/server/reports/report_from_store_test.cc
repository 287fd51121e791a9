// Acceptance reports from the store (reports/report_from_store.h), their HTTP routes
// (api/api.h) and the nightly timer (reports/nightly.h), in-process on a
// database file: Store + IngestWriter + Api::Call, no sockets. Campaign
// results are saved as the scheduler saves them (RunWindowFit on a short plan
// of simulated 0.1 Hz data, then Store::SaveWindowResult).
#include "reports/report_from_store.h"

#include <gtest/gtest.h>
#include <openssl/evp.h>

#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <future>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "api/api.h"
#include "campaigns/window_fit.h"
#include "core/simulator.h"
#include "metrics/metrics.h"
#include "reports/nightly.h"
#include "reports/report_builder.h"
#include "reports/time_zone.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/html_check.h"
#include "support/scoped_tz.h"
#include "support/temp_dir.h"
#include "support/wait_for.h"
#include "support/writer_apply.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;
using test_support::TempDir;
namespace fs = std::filesystem;

constexpr double kH = 3600.0;
constexpr double kRateHz = 0.1;
constexpr char kAdmin[] = "admin-token";
constexpr char kEmptySha256[] = "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855";
constexpr double kTimeTol = 1e-6;

TestPlan ShortPlan() {
  TestPlan p;
  p.warmup_h = 1;
  p.fit_h = 12;
  p.eval_h = 6;
  return p;
}

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class ReportingTest : public ::testing::Test {
 protected:
  void SetUp() override {
    // Whole hours, four days ago: inside the accepted time range.
    t0_ = std::floor(NowUnixSeconds() / kH) * kH - 4 * 86400.0;
    path_ = dir_.file("reports.db");
    auto store = Store::Open(path_);
    ASSERT_TRUE(store.ok()) << store.error().message;
    ASSERT_TRUE((*store)->CreateTable("T1", 45.5).ok());
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), &metrics_);
    ApiOptions o;
    o.admin_token = kAdmin;
    o.fit_threads = 1;
    api_ = std::make_unique<Api>(o, writer_.get(), &metrics_);
  }
  void TearDown() override {
    api_->Stop();
    writer_->Stop();
  }

  // Runs fn on the writer thread and waits for its commit.
  template <typename T>
  T Apply(std::function<T(Store&)> fn) {
    return test_support::ApplyOnWriter(*writer_, std::move(fn));
  }

  std::unique_ptr<StoreReader> Reader() {
    auto r = StoreReader::Open(path_);
    if (!r.ok()) throw std::runtime_error(r.error().message);
    return std::move(r).value();
  }

  std::int64_t MakeRun(const std::string& serial, const std::string& limits = "{}") {
    RunSpec spec;
    spec.gyro_serial = serial;
    spec.gyro_model = "FOG-X";
    spec.table_name = "T1";
    spec.plan = ShortPlan();
    spec.limits_json = limits;
    auto run = Apply<core::Result<CreatedRun>>([spec](Store& s) { return s.CreateRun(spec); });
    if (!run.ok()) throw std::runtime_error(run.error().message);
    return run->id;
  }

  // 20 h of the paper's model form at 0.1 Hz from `start`, a 6 h oscillation,
  // encoder noise 2″ / 3″ (seeded: the same start gives the same samples).
  static core::Series Simulate(double start, double hours = 20) {
    core::SamplingOptions s;
    s.start_unix_s = start;
    s.days = hours / 24.0;
    s.rate_hz = kRateHz;
    s.noise_x_arcsec = 2;
    s.noise_y_arcsec = 3;
    core::ModelFormOptions m;
    m.t0_unix_s = start;
    m.omega_d_rad_s = 2 * 3.14159265358979 / (6 * kH);
    auto series = core::SimulateModelForm(s, m);
    if (!series.ok()) throw std::runtime_error(series.error().message);
    return std::move(series).value();
  }

  void Insert(std::int64_t run, const core::Series& s) {
    std::vector<Sample> all;
    for (std::size_t i = 0; i < s.size(); ++i) {
      all.push_back(Sample{s.t_s[i], s.theta_x_deg[i], s.theta_y_deg[i]});
    }
    InsertSamples(run, all);
  }
  void InsertSamples(std::int64_t run, const std::vector<Sample>& batch) {
    auto res = Apply<core::Result<InsertResult>>(
        [run, batch](Store& st) { return st.InsertSamples(run, batch); });
    ASSERT_TRUE(res.ok()) << res.error().message;
    ASSERT_EQ(res->accepted, static_cast<std::int64_t>(batch.size()));
  }

  // The plan's campaign window of a run whose data starts at `start`.
  static WindowSpec CampaignWindow(double start) {
    return WindowSpec{start + 1 * kH, start + 13 * kH, start + 19 * kH};
  }

  // Fits and stores the run's "campaign" window as the scheduler does;
  // returns the fit id.
  std::int64_t SaveCampaign(std::int64_t run, double start, const std::string& limits = "{}") {
    const WindowSpec w = CampaignWindow(start);
    auto series = Reader()->LoadSeries(run, TimeRange{w.fit_from, w.eval_to});
    if (!series.ok()) throw std::runtime_error(series.error().message);
    auto lim = ParseLimits(json::parse(limits));
    if (!lim.ok()) throw std::runtime_error(lim.error().message);
    auto outcome = RunWindowFit(*series, w, *lim, core::Method::kRefined);
    if (!outcome.ok()) throw std::runtime_error(outcome.error().message);
    json stored = outcome->stored;
    stored["status"] = "ok";
    stored["window_key"] = "campaign";
    return SaveResult(run, w, "ok", stored.dump(), static_cast<std::int64_t>(series->size()),
                      outcome->series.dump());
  }

  std::int64_t SaveResult(std::int64_t run, const WindowSpec& w, const std::string& status,
                          const std::string& result_json, std::int64_t loaded = -1,
                          const std::string& series_json = "{}") {
    WindowResultSpec spec;
    spec.window_key = "campaign";
    spec.status = status;
    spec.loaded_samples = loaded;
    spec.fit.run_id = run;
    spec.fit.method = "refined";
    spec.fit.trigger = "schedule";
    spec.fit.series_json = series_json;
    spec.fit.fit_from = w.fit_from;
    spec.fit.fit_to = w.fit_to;
    spec.fit.eval_from = w.fit_to;
    spec.fit.eval_to = w.eval_to;
    spec.fit.result_json = result_json;
    auto saved = Apply<core::Result<SavedWindowResult>>(
        [spec](Store& s) { return s.SaveWindowResult(spec); });
    if (!saved.ok()) throw std::runtime_error(saved.error().message);
    return saved->fit_id;
  }

  Response Call(const std::string& method, const std::string& target, const std::string& body = "",
                const std::string& token = kAdmin) {
    Request r = MakeRequest(method, target, body);
    if (!token.empty()) r.headers["authorization"] = "Bearer " + token;
    return api_->Call(std::move(r));
  }

  std::string VerdictOf(std::int64_t fit_id) {
    auto f = Reader()->GetFit(fit_id);
    if (!f.ok()) throw std::runtime_error(f.error().message);
    return json::parse(f->result_json)["verdict"]["result"].get<std::string>();
  }

  // Three campaigns: gyro SN-A twice (runs a1, a2), SN-B once with a
  // residual limit its noise cannot meet; SN-C's window had too few samples.
  struct Fleet {
    std::int64_t a1 = 0, a2 = 0, b = 0, c = 0;
    std::int64_t fa1 = 0, fa2 = 0, fb = 0, fc = 0;
  };
  Fleet MakeFleet() {
    Fleet f;
    f.a1 = MakeRun("SN-A");
    f.b = MakeRun("SN-B", R"({"residual_std_inner_arcsec": 0.5})");
    f.a2 = MakeRun("SN-A");
    f.c = MakeRun("SN-C");
    Insert(f.a1, Simulate(t0_));
    Insert(f.b, Simulate(t0_));
    Insert(f.a2, Simulate(t0_ + 86400));
    f.fa1 = SaveCampaign(f.a1, t0_);
    f.fb = SaveCampaign(f.b, t0_, R"({"residual_std_inner_arcsec": 0.5})");
    f.fa2 = SaveCampaign(f.a2, t0_ + 86400);
    f.fc = SaveResult(f.c, CampaignWindow(t0_), "insufficient_data",
                      R"({"status": "insufficient_data", "fit_window": {"coverage": 0.25},
                          "eval_window": {"coverage": 0}})");
    return f;
  }

  TempDir dir_{"servodrift_reporting_"};
  std::string path_;
  double t0_ = 0;
  Metrics metrics_;
  std::unique_ptr<IngestWriter> writer_;
  std::unique_ptr<Api> api_;
};

TEST_F(ReportingTest, StoredFitsCarryFigureSeriesButGetFitOmitsThem) {
  const std::int64_t run = MakeRun("SN-A");
  Insert(run, Simulate(t0_));
  const std::int64_t fid = SaveCampaign(run, t0_);
  auto f = Reader()->GetFit(fid);
  ASSERT_TRUE(f.ok());
  EXPECT_FALSE(json::parse(f->result_json).contains("raw_series"));  // kept apart
  auto series = Reader()->GetFitSeries(fid);
  ASSERT_TRUE(series.ok());
  const json stored = json::parse(*series);
  for (const char* k : {"raw_series", "nominal_series", "residual_series"}) {
    ASSERT_TRUE(stored.contains(k)) << k;
    EXPECT_GT(stored[k]["t"].size(), 100u) << k;
  }
  // The raw series spans the fit and evaluation windows.
  const WindowSpec w = CampaignWindow(t0_);
  EXPECT_GE(stored["raw_series"]["t"].front().get<double>(), w.fit_from - kTimeTol);
  EXPECT_LE(stored["raw_series"]["t"].back().get<double>(), w.eval_to + kTimeTol);
  EXPECT_GT(stored["raw_series"]["t"].back().get<double>(), w.fit_to);

  const Response r = Call("GET", "/api/v1/fits/" + std::to_string(fid));
  ASSERT_EQ(r.status, 200) << r.body;
  const json j = json::parse(r.body);
  EXPECT_FALSE(j.contains("raw_series"));
  EXPECT_FALSE(j.contains("nominal_series"));
  EXPECT_FALSE(j.contains("residual_series"));
  EXPECT_TRUE(j.contains("verdict"));
}

TEST_F(ReportingTest, PostReportListsCampaignsWithVerdictsHistoryAndHashes) {
  const Fleet f = MakeFleet();
  ASSERT_EQ(VerdictOf(f.fb), "fail");
  ASSERT_NE(VerdictOf(f.fa1), "fail");

  const auto t_post = std::chrono::steady_clock::now();
  const Response r = Call("POST", "/api/v1/reports", "{}");
  std::cout << "[ reporting ] POST /api/v1/reports, 3 campaigns: "
            << std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_post)
                   .count()
            << " ms, " << r.body.size() << " bytes\n";
  ASSERT_EQ(r.status, 201) << r.body.substr(0, 500);
  const json body = json::parse(r.body);
  const std::int64_t id = body["id"].get<std::int64_t>();
  EXPECT_EQ(body["kind"], "on_demand");
  // No since asked for: the report starts at its first campaign, not 1970,
  // and its created_at is the stored row's, not null.
  {
    double first = 0;
    for (std::int64_t fit : {f.fa1, f.fa2, f.fb, f.fc}) {
      auto rec = Reader()->GetFit(fit);
      ASSERT_TRUE(rec.ok());
      first = first == 0 ? rec->created_at : std::min(first, rec->created_at);
    }
    EXPECT_EQ(body["since"].get<double>(), first);
    EXPECT_EQ(body["report"]["meta"]["since_from"], "first_campaign");
    ASSERT_TRUE(body["created_at"].is_number()) << body["created_at"];
    const Response again = Call("GET", "/api/v1/reports/" + body["id"].dump(), "", "");
    EXPECT_EQ(json::parse(again.body)["created_at"], body["created_at"]);
    const Response page = Call("GET", "/api/v1/reports/" + body["id"].dump() + ".html", "", "");
    EXPECT_EQ(page.body.find("1970"), std::string::npos);
    EXPECT_NE(page.body.find("from the first campaign (" + UtcIso8601(first).substr(0, 10)),
              std::string::npos);
  }
  const json& rep = body["report"];
  EXPECT_EQ(rep["format"], "servodrift-report/1");
  EXPECT_EQ(rep["meta"]["software_version"], SERVODRIFT_VERSION);
  EXPECT_EQ(rep["meta"]["kind"], "on_demand");

  const json& sum = rep["summary"];
  EXPECT_EQ(sum["campaigns"], 3);
  EXPECT_EQ(sum["gyros"], 2);
  EXPECT_EQ(sum["fail"], 1);
  EXPECT_EQ(sum["not_evaluated"], 1);
  EXPECT_EQ(sum["pass"].get<int>() + sum["marginal"].get<int>(), 2);

  // By serial, then evaluation end: SN-A (a1, a2), SN-B.
  const json& cs = rep["campaigns"];
  ASSERT_EQ(cs.size(), 3u);
  EXPECT_EQ(cs[0]["run"]["id"], f.a1);
  EXPECT_EQ(cs[1]["run"]["id"], f.a2);
  EXPECT_EQ(cs[2]["run"]["id"], f.b);
  EXPECT_EQ(cs[0]["fit"]["id"], f.fa1);
  EXPECT_EQ(cs[2]["serial"], "SN-B");
  EXPECT_EQ(cs[0]["verdict"]["result"], VerdictOf(f.fa1));
  EXPECT_EQ(cs[1]["verdict"]["result"], VerdictOf(f.fa2));
  EXPECT_EQ(cs[2]["verdict"]["result"], "fail");
  EXPECT_EQ(cs[2]["verdict"]["limits"]["residual_std_inner_arcsec"], 0.5);
  EXPECT_TRUE(cs[0]["residuals"]["inner"]["std_arcsec"].is_number());
  EXPECT_TRUE(cs[0]["drift"].is_object());

  // History: SN-A's second run sees the first; the first has none; SN-B none.
  EXPECT_TRUE(cs[0]["history"].empty());
  EXPECT_TRUE(cs[0]["change"].is_null());
  ASSERT_EQ(cs[1]["history"].size(), 1u);
  EXPECT_EQ(cs[1]["history"][0]["fit_id"], f.fa1);
  EXPECT_EQ(cs[1]["history"][0]["run_id"], f.a1);
  EXPECT_EQ(cs[1]["change"]["vs_previous"]["fit_id"], f.fa1);
  EXPECT_TRUE(cs[2]["history"].empty());

  // Figures come from the stored fit.
  for (const json& c : cs) {
    EXPECT_GT(c["figures"]["raw_series"]["t"].size(), 100u);
    EXPECT_GT(c["figures"]["nominal_series"]["t"].size(), 100u);
  }

  // The hash is the one of the stored window samples; runs a1 and b hold the
  // same samples, a2 others.
  const WindowSpec w = CampaignWindow(t0_);
  auto h = SamplesSha256(*Reader(), f.a1, TimeRange{w.fit_from, w.eval_to});
  ASSERT_TRUE(h.ok());
  EXPECT_EQ(h->size(), 64u);
  EXPECT_EQ(cs[0]["samples_sha256"], *h);
  EXPECT_EQ(cs[2]["samples_sha256"], *h);
  EXPECT_NE(cs[1]["samples_sha256"], *h);

  // The window that could not be evaluated is listed, not judged.
  ASSERT_EQ(rep["not_evaluated"].size(), 1u);
  EXPECT_EQ(rep["not_evaluated"][0]["run_id"], f.c);
  EXPECT_EQ(rep["not_evaluated"][0]["status"], "insufficient_data");
  EXPECT_EQ(rep["not_evaluated"][0]["coverage"]["fit"], 0.25);

  // Stored: the list, the JSON and the page.
  const Response list = Call("GET", "/api/v1/reports", "", "");
  ASSERT_EQ(list.status, 200) << list.body;
  const json items = json::parse(list.body)["reports"];
  ASSERT_EQ(items.size(), 1u);
  EXPECT_EQ(items[0]["id"], id);
  EXPECT_EQ(items[0]["kind"], "on_demand");
  EXPECT_EQ(items[0]["summary"]["campaigns"], 3);
  EXPECT_EQ(items[0]["summary"]["fail"], 1);
  EXPECT_TRUE(items[0]["created_at"].is_number());

  const Response one = Call("GET", "/api/v1/reports/" + std::to_string(id), "", "");
  ASSERT_EQ(one.status, 200);
  EXPECT_EQ(one.content_type, "application/json");
  const json got = json::parse(one.body);
  EXPECT_EQ(got["id"], id);
  EXPECT_EQ(got["report"], rep);

  const Response page = Call("GET", "/api/v1/reports/" + std::to_string(id) + ".html", "", "");
  ASSERT_EQ(page.status, 200);
  EXPECT_EQ(page.content_type, "text/html; charset=utf-8");
  EXPECT_EQ(page.body.rfind("<!DOCTYPE html>", 0), 0u);
  const json parsed = test_support::InspectHtml(dir_, page.body);
  ASSERT_TRUE(parsed.is_object());
  EXPECT_EQ(parsed["root"], "html");
  EXPECT_EQ(parsed["scripts"], 0);
  EXPECT_EQ(parsed["external"], 0);
  ASSERT_EQ(parsed["campaigns"].size(), 3u);
  EXPECT_EQ(parsed["campaigns"][2]["h2"], "Gyro SN-B — run #" + std::to_string(f.b));
  EXPECT_GE(parsed["svg"].get<int>(), 12);  // four figures per campaign
}

TEST_F(ReportingTest, ReportRangesAuthAndErrors) {
  const Fleet f = MakeFleet();
  // Nothing was evaluated in 1970: refused, nothing stored.
  Response r = Call("POST", "/api/v1/reports", R"({"since": 0, "until": 1})");
  ASSERT_EQ(r.status, 422) << r.body;
  json j = json::parse(r.body);
  EXPECT_EQ(j["error"]["code"], "empty_period");
  EXPECT_NE(j["error"]["message"].get<std::string>().find("nothing was stored"), std::string::npos);
  EXPECT_EQ(json::parse(Call("GET", "/api/v1/reports", "", "").body)["reports"].size(), 0u);
  // ISO-8601 bounds, the same period as Unix seconds.
  r = Call("POST", "/api/v1/reports",
           R"({"since": "1970-01-01", "until": "1970-01-01T00:00:01Z"})");
  EXPECT_EQ(r.status, 422) << r.body;
  r = Call("POST", "/api/v1/reports",
           json{{"since", "2000-01-01T01:00:00+01:00"}, {"until", UtcIso8601(NowUnixSeconds() + 2)}}
               .dump());
  ASSERT_EQ(r.status, 201) << r.body;
  j = json::parse(r.body);
  EXPECT_EQ(j["since"], 946684800.0);
  EXPECT_EQ(j["report"]["summary"]["campaigns"], 3);
  EXPECT_FALSE(j["report"]["meta"].contains("since_from"));
  // Everything from the beginning up to now.
  r = Call("POST", "/api/v1/reports", json{{"until", NowUnixSeconds() + 1}}.dump());
  ASSERT_EQ(r.status, 201);
  EXPECT_EQ(json::parse(r.body)["report"]["summary"]["campaigns"], 3);

  // Only SN-A's second campaign after it was re-run: the earlier current
  // results are outside [since, until), the replaced one is not current.
  const double mark = NowUnixSeconds();
  // The wall clock must move past `mark` before the re-run is saved; there is
  // nothing else to wait for.
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const std::int64_t rerun = SaveCampaign(f.a2, t0_ + 86400);
  r = Call("POST", "/api/v1/reports", json{{"since", mark}}.dump());
  ASSERT_EQ(r.status, 201);
  j = json::parse(r.body)["report"];
  ASSERT_EQ(j["campaigns"].size(), 1u);
  EXPECT_EQ(j["campaigns"][0]["fit"]["id"], rerun);
  EXPECT_EQ(j["campaigns"][0]["history"].size(), 1u);

  EXPECT_EQ(Call("POST", "/api/v1/reports", "{}", "").status, 401);
  EXPECT_EQ(Call("POST", "/api/v1/reports", "{}", "wrong").status, 401);
  r = Call("POST", "/api/v1/reports", R"({"since": 10, "until": 5})");
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(json::parse(r.body)["error"]["code"], "bad_param");
  r = Call("POST", "/api/v1/reports", R"({"since": "yesterday"})");
  EXPECT_EQ(r.status, 400);
  EXPECT_NE(json::parse(r.body)["error"]["message"].get<std::string>().find(
                "since: expected Unix seconds (1767225600) or an ISO-8601 date-time"),
            std::string::npos)
      << r.body;
  EXPECT_EQ(Call("POST", "/api/v1/reports", "{not json").status, 400);

  for (const char* bad : {"/api/v1/reports/999", "/api/v1/reports/999.html", "/api/v1/reports/abc",
                          "/api/v1/reports/.html"}) {
    r = Call("GET", bad, "", "");
    EXPECT_EQ(r.status, 404) << bad;
    EXPECT_EQ(json::parse(r.body)["error"]["code"], "not_found") << bad;
  }
  // Newest first, limited.
  const Response list = Call("GET", "/api/v1/reports?limit=2", "", "");
  ASSERT_EQ(list.status, 200);
  const json items = json::parse(list.body)["reports"];
  ASSERT_EQ(items.size(), 2u);
  EXPECT_GT(items[0]["id"].get<std::int64_t>(), items[1]["id"].get<std::int64_t>());
  EXPECT_EQ(Call("GET", "/api/v1/reports?limit=0", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/reports?limit=x", "", "").status, 400);
}

TEST_F(ReportingTest, RunReportRoutes) {
  const Fleet f = MakeFleet();
  Response r = Call("GET", "/api/v1/runs/" + std::to_string(f.a2) + "/report", "", "");
  ASSERT_EQ(r.status, 200) << r.body.substr(0, 300);
  EXPECT_EQ(r.content_type, "application/json");
  const json j = json::parse(r.body);
  EXPECT_EQ(j["meta"]["kind"], "run");
  ASSERT_EQ(j["campaigns"].size(), 1u);
  EXPECT_EQ(j["campaigns"][0]["fit"]["id"], f.fa2);
  EXPECT_EQ(j["campaigns"][0]["history"].size(), 1u);
  EXPECT_DOUBLE_EQ(j["meta"]["since"].get<double>(), j["meta"]["until"].get<double>());

  r = Call("GET", "/api/v1/runs/" + std::to_string(f.b) + "/report.html", "", "");
  ASSERT_EQ(r.status, 200);
  EXPECT_EQ(r.content_type, "text/html; charset=utf-8");
  const json parsed = test_support::InspectHtml(dir_, r.body);
  ASSERT_TRUE(parsed.is_object());
  ASSERT_EQ(parsed["campaigns"].size(), 1u);

  // Not stored: the list stays empty.
  EXPECT_TRUE(json::parse(Call("GET", "/api/v1/reports", "", "").body)["reports"].empty());

  // Nothing to report: an insufficient window, a run without results, no run.
  const std::int64_t empty = MakeRun("SN-D");
  for (const std::string& path :
       {"/api/v1/runs/" + std::to_string(f.c) + "/report",
        "/api/v1/runs/" + std::to_string(empty) + "/report.html",
        std::string("/api/v1/runs/999/report"), std::string("/api/v1/runs/x/report")}) {
    r = Call("GET", path, "", "");
    EXPECT_EQ(r.status, 404) << path;
    EXPECT_EQ(json::parse(r.body)["error"]["code"], "not_found") << path;
  }
  r = Call("GET", "/api/v1/runs/" + std::to_string(f.c) + "/report", "", "");
  EXPECT_NE(r.body.find("insufficient_data"), std::string::npos) << r.body;
}

// The history section reads the gyro model's profile aging limits
// (limits.aging): three campaigns of one gyro 30 days apart whose a0 grows by
// 0.01 °/h each, against a 0.002 per 30 days slope limit of model FOG-X.
TEST_F(ReportingTest, RunReportHistoryUsesTheModelsAgingLimits) {
  ASSERT_EQ(Call("PUT", "/api/v1/profiles/FOG-X",
                 R"({"limits": {"aging": {"a0_deg_per_h": {"max_slope_per_30d": 0.002}}}})")
                .status,
            200);
  std::int64_t last = 0;
  for (int i = 0; i < 3; ++i) {
    last = MakeRun("SN-AGE");
    const json fit = {{"status", "ok"},
                      {"window_key", "campaign"},
                      {"drift", {{"a0_deg_per_h", 0.01 + 0.01 * i}, {"a0_deg_per_h_se", 0.001}}},
                      {"verdict", {{"result", "pass"}}}};
    SaveResult(last, CampaignWindow(t0_ + i * 30 * 86400.0), "ok", fit.dump());
  }
  const Response r = Call("GET", "/api/v1/runs/" + std::to_string(last) + "/report", "", "");
  ASSERT_EQ(r.status, 200) << r.body.substr(0, 300);
  const json j = json::parse(r.body);
  ASSERT_EQ(j["campaigns"].size(), 1u);
  const json& a = j["campaigns"][0]["history_stats"]["a0_deg_per_h"]["aging"];
  EXPECT_NEAR(a["slope_per_30d"].get<double>(), 0.01, 1e-9);
  EXPECT_EQ(a["limits"]["slope_per_30d"], 0.002);
  EXPECT_EQ(a["slope_exceeds"], true);
  EXPECT_EQ(a["jump_exceeds"], false);  // no jump limit set
  const Response page =
      Call("GET", "/api/v1/runs/" + std::to_string(last) + "/report.html", "", "");
  EXPECT_NE(page.body.find("slope over 0.002 / 30 d"), std::string::npos);
}

// Notes (schema 0005): a run's report lists all its notes, a range report the
// notes whose time meets its period; both in the JSON and on the HTML page.
TEST_F(ReportingTest, ReportsListTheNotes) {
  const Fleet f = MakeFleet();
  const double now = NowUnixSeconds();
  const auto note = [&](std::int64_t run, double t, const std::string& text) {
    Response r = Call("POST", "/api/v1/runs/" + std::to_string(run) + "/notes",
                      json{{"t_from_s", t}, {"text", text}}.dump());
    ASSERT_EQ(r.status, 201) << r.body;
  };
  note(f.a2, now - 3600, "table bumped <at> 14:02");
  note(f.a2, now - 30 * 86400.0, "long ago");
  note(f.b, now - 60, "door open");
  Response r = Call("GET", "/api/v1/runs/" + std::to_string(f.a2) + "/report", "", "");
  ASSERT_EQ(r.status, 200) << r.body.substr(0, 300);
  json j = json::parse(r.body);
  ASSERT_EQ(j["notes"].size(), 2u);  // every note of the run, by time
  EXPECT_EQ(j["notes"][0]["text"], "long ago");
  EXPECT_EQ(j["notes"][1]["text"], "table bumped <at> 14:02");
  EXPECT_EQ(j["notes"][1]["serial"], "SN-A");
  EXPECT_EQ(j["notes"][1]["author"], "admin");
  EXPECT_TRUE(j["notes"][1]["t_to"].is_null());
  EXPECT_EQ(j["summary"]["notes"], 2);
  r = Call("GET", "/api/v1/runs/" + std::to_string(f.a2) + "/report.html", "", "");
  ASSERT_EQ(r.status, 200);
  EXPECT_NE(r.body.find("Notes (2)"), std::string::npos);
  EXPECT_NE(r.body.find("table bumped &lt;at&gt; 14:02"), std::string::npos);  // escaped
  ASSERT_TRUE(test_support::InspectHtml(dir_, r.body).is_object());
  // A range report: the notes in [since, until) of every run.
  r = Call("POST", "/api/v1/reports", json{{"since", now - 86400}, {"until", now + 1}}.dump());
  ASSERT_EQ(r.status, 201) << r.body;
  j = json::parse(r.body)["report"];
  ASSERT_EQ(j["notes"].size(), 2u);
  EXPECT_EQ(j["notes"][0]["text"], "table bumped <at> 14:02");
  EXPECT_EQ(j["notes"][1]["text"], "door open");
  EXPECT_EQ(j["notes"][1]["run_id"], f.b);
  // A period without campaigns is refused, notes or not (README: empty_period).
  r = Call("POST", "/api/v1/reports", R"({"since": 0, "until": 1})");
  ASSERT_EQ(r.status, 422) << r.body;
  EXPECT_EQ(json::parse(r.body)["error"]["code"], "empty_period");
}

TEST_F(ReportingTest, SamplesHashIsTheStoredRecordsAndFollowsLateSamples) {
  // Known truth: no samples hash as no bytes; two samples as their records.
  const std::int64_t tiny = MakeRun("SN-T");
  auto h = SamplesSha256(*Reader(), tiny, TimeRange{});
  ASSERT_TRUE(h.ok());
  EXPECT_EQ(*h, kEmptySha256);
  const std::vector<Sample> two = {{t0_ + 0.5, 1.25, -2.5}, {t0_ + 1.000001, 0.1, 89.0}};
  InsertSamples(tiny, two);
  std::vector<unsigned char> bytes;
  for (const Sample& s : two) {
    const std::uint64_t words[] = {static_cast<std::uint64_t>(TimeKeyUs(s.t_s)),
                                   std::bit_cast<std::uint64_t>(s.theta_x_deg),
                                   std::bit_cast<std::uint64_t>(s.theta_y_deg)};
    for (std::uint64_t w : words) {
      for (int i = 0; i < 8; ++i) bytes.push_back(static_cast<unsigned char>(w >> (8 * i)));
    }
  }
  std::array<unsigned char, EVP_MAX_MD_SIZE> md{};
  unsigned int len = 0;
  ASSERT_EQ(EVP_Digest(bytes.data(), bytes.size(), md.data(), &len, EVP_sha256(), nullptr), 1);
  std::string expect;
  for (unsigned int i = 0; i < len; ++i) {
    static constexpr char kHex[] = "0123456789abcdef";
    expect += kHex[md[i] >> 4];
    expect += kHex[md[i] & 0xF];
  }
  h = SamplesSha256(*Reader(), tiny, TimeRange{});
  ASSERT_TRUE(h.ok());
  EXPECT_EQ(*h, expect);
  EXPECT_EQ(SamplesSha256(*Reader(), 999, TimeRange{}).error().name(), "not_found");

  // Identical data, identical hash; a late sample inside the window changes it.
  const std::int64_t a = MakeRun("SN-A"), b = MakeRun("SN-B");
  const core::Series s = Simulate(t0_);
  Insert(a, s);
  Insert(b, s);
  SaveCampaign(a, t0_);
  SaveCampaign(b, t0_);
  const auto campaign_hash = [&](std::int64_t run) {
    const Response r = Call("GET", "/api/v1/runs/" + std::to_string(run) + "/report", "", "");
    EXPECT_EQ(r.status, 200) << r.body.substr(0, 300);
    return json::parse(r.body)["campaigns"][0]["samples_sha256"].get<std::string>();
  };
  const std::string ha = campaign_hash(a);
  EXPECT_EQ(ha, campaign_hash(b));
  InsertSamples(b, {Sample{t0_ + 5 * kH + 1.234, 0.01, 0.02}});
  EXPECT_NE(campaign_hash(b), ha);
  EXPECT_EQ(campaign_hash(a), ha);
  // A sample outside the window does not change it.
  InsertSamples(a, {Sample{t0_ + 0.5 * kH + 1.234, 0.01, 0.02}});
  EXPECT_EQ(campaign_hash(a), ha);
}

TEST_F(ReportingTest, SameInputsGiveTheSameReport) {
  MakeFleet();
  ReportRequest req;
  req.until = NowUnixSeconds() + 1;
  req.generated_at = 1.7e9;
  auto r1 = MakeReport(*Reader(), req);
  auto r2 = MakeReport(*Reader(), req);
  ASSERT_TRUE(r1.ok()) << r1.error().message;
  ASSERT_TRUE(r2.ok());
  EXPECT_EQ(r1->json, r2->json);
  EXPECT_EQ(r1->html, r2->html);
  EXPECT_EQ(json::parse(r1->json)["meta"]["generated_at"], 1.7e9);
  req.generated_at = 1.8e9;
  auto r3 = MakeReport(*Reader(), req);
  ASSERT_TRUE(r3.ok());
  EXPECT_NE(r1->json, r3->json);

  req.kind = "weekly";
  EXPECT_EQ(MakeReport(*Reader(), req).error().name(), "invalid_argument");
  req.kind = "on_demand";
  req.since = req.until + 1;
  EXPECT_EQ(MakeReport(*Reader(), req).error().name(), "invalid_argument");
  req.kind = "run";
  EXPECT_EQ(MakeReport(*Reader(), req).error().name(), "invalid_argument");
}

// ":memory:" has no reader connections: reports are read on the writer's
// connection between group commits (IngestWriter::WithStore).
TEST(ReportingMemoryTest, ReportsOnAnInMemoryDatabase) {
  auto store = Store::Open(":memory:");
  ASSERT_TRUE(store.ok()) << store.error().message;
  ASSERT_TRUE((*store)->CreateTable("T1", 45.5).ok());
  RunSpec spec;
  spec.gyro_serial = "SN-M";
  spec.table_name = "T1";
  auto run = (*store)->CreateRun(spec);
  ASSERT_TRUE(run.ok());
  WindowResultSpec w;
  w.window_key = "campaign";
  w.status = "failed";
  w.fit = FitSpec{run->id,    "refined",
                  "schedule", 1e9,
                  1e9 + 10,   1e9 + 10,
                  1e9 + 20,   R"({"status": "failed", "error": {"code": "window_too_short"}})"};
  ASSERT_TRUE((*store)->SaveWindowResult(w).ok());
  Metrics metrics;
  IngestWriter writer(std::move(store).value(), &metrics);
  ApiOptions o;
  o.admin_token = kAdmin;
  Api api(o, &writer, &metrics);
  Request req = MakeRequest("POST", "/api/v1/reports", "{}");
  req.headers["authorization"] = std::string("Bearer ") + kAdmin;
  const Response r = api.Call(std::move(req));
  ASSERT_EQ(r.status, 201) << r.body;
  const json j = json::parse(r.body);
  EXPECT_EQ(j["report"]["summary"]["campaigns"], 0);
  ASSERT_EQ(j["report"]["not_evaluated"].size(), 1u);
  EXPECT_EQ(j["report"]["not_evaluated"][0]["error"]["code"], "window_too_short");
  const Response page = api.Call(
      MakeRequest("GET", "/api/v1/reports/" + std::to_string(j["id"].get<int>()) + ".html"));
  EXPECT_EQ(page.status, 200);
  EXPECT_EQ(page.body.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_EQ(
      api.Call(MakeRequest("GET", "/api/v1/runs/" + std::to_string(run->id) + "/report")).status,
      404);

  NightlyReporter nightly(NightlyOptions{}, &writer);
  auto made = nightly.RunNow();
  ASSERT_TRUE(made.ok()) << made.error().message;
  EXPECT_EQ(made->since, 0);
  api.Stop();
  writer.Stop();
}

// ---------------------------------------------------------------------------
// Nightly

using test_support::ScopedTz;

// Unix seconds of a UTC calendar time.
std::time_t Utc(int y, int mo, int d, int h, int mi, int s = 0) {
  std::tm t{};
  t.tm_year = y - 1900;
  t.tm_mon = mo - 1;
  t.tm_mday = d;
  t.tm_hour = h;
  t.tm_min = mi;
  t.tm_sec = s;
  return ::timegm(&t);
}

TEST(NextReportTimeTest, SameDayNextDayAndYearBoundaryInUtc) {
  // The lab's zone decides, not the process's TZ.
  ScopedTz tz("Asia/Tokyo");
  const LabTimeZone utc;
  EXPECT_EQ(NextReportTime(Utc(2024, 3, 10, 1, 59, 59), 2, 0, utc), Utc(2024, 3, 10, 2, 0));
  // Strictly after: at 02:00:00 the next one is tomorrow's.
  EXPECT_EQ(NextReportTime(Utc(2024, 3, 10, 2, 0), 2, 0, utc), Utc(2024, 3, 11, 2, 0));
  EXPECT_EQ(NextReportTime(Utc(2024, 3, 10, 23, 30), 2, 0, utc), Utc(2024, 3, 11, 2, 0));
  EXPECT_EQ(NextReportTime(Utc(2023, 12, 31, 23, 0), 2, 0, utc), Utc(2024, 1, 1, 2, 0));
  EXPECT_EQ(NextReportTime(Utc(2024, 2, 28, 23, 59), 0, 0, utc), Utc(2024, 2, 29, 0, 0));
  EXPECT_EQ(NextReportTime(Utc(2024, 2, 29, 12, 0), 23, 59, utc), Utc(2024, 2, 29, 23, 59));
}

TEST(NextReportTimeTest, LabZoneAcrossMidnightAndDstChanges) {
  ScopedTz tz("UTC");  // ignored: the zone is passed in
  auto found = LabTimeZone::Find("Europe/Berlin");
  ASSERT_TRUE(found.ok()) << found.error().message;
  const LabTimeZone& berlin = *found;
  // CET = UTC+1: 02:00 local is 01:00 UTC; 22:30 UTC is already tomorrow
  // local, 23:30 local.
  EXPECT_EQ(NextReportTime(Utc(2024, 1, 15, 0, 30), 2, 0, berlin), Utc(2024, 1, 15, 1, 0));
  EXPECT_EQ(NextReportTime(Utc(2024, 1, 15, 22, 30), 2, 0, berlin), Utc(2024, 1, 16, 1, 0));
  EXPECT_EQ(NextReportTime(Utc(2024, 1, 15, 22, 30), 0, 15, berlin), Utc(2024, 1, 15, 23, 15));
  // CEST = UTC+2 in summer.
  EXPECT_EQ(NextReportTime(Utc(2024, 7, 1, 12, 0), 2, 0, berlin), Utc(2024, 7, 2, 0, 0));

  // Spring forward (2024-03-31, 02:00 CET → 03:00 CEST): 02:30 does not
  // exist that night; it is taken at the offset before the change (01:30
  // UTC = 03:30 CEST), so the local day of 23 h still has exactly one
  // report, and the next is 02:30 CEST.
  const std::time_t spring = NextReportTime(Utc(2024, 3, 30, 12, 0), 2, 30, berlin);
  EXPECT_EQ(spring, Utc(2024, 3, 31, 1, 30));
  EXPECT_EQ(NextReportTime(spring, 2, 30, berlin), Utc(2024, 4, 1, 0, 30));
  // A report time outside the skipped hour moves with the offset: 24 h
  // less one between the nights.
  EXPECT_EQ(NextReportTime(Utc(2024, 3, 30, 12, 0), 4, 0, berlin), Utc(2024, 3, 31, 2, 0));
  EXPECT_EQ(Utc(2024, 3, 31, 2, 0) - NextReportTime(Utc(2024, 3, 29, 12, 0), 4, 0, berlin),
            23 * 3600);

  // Fall back (2024-10-27, 03:00 CEST → 02:00 CET): 02:30 happens twice, the
  // report once, at the first (CEST); the local day has 25 h.
  const std::time_t fall = NextReportTime(Utc(2024, 10, 26, 12, 0), 2, 30, berlin);
  EXPECT_EQ(fall, Utc(2024, 10, 27, 0, 30));
  EXPECT_EQ(NextReportTime(fall, 2, 30, berlin), Utc(2024, 10, 28, 1, 30));
  // Between the two occurrences, the second is not a report time.
  EXPECT_EQ(NextReportTime(Utc(2024, 10, 27, 1, 0), 2, 30, berlin), Utc(2024, 10, 28, 1, 30));
  EXPECT_EQ(NextReportTime(Utc(2024, 10, 26, 12, 0), 4, 0, berlin), Utc(2024, 10, 27, 3, 0));
  EXPECT_EQ(NextReportTime(Utc(2024, 10, 26, 12, 0), 4, 0, berlin) -
                NextReportTime(Utc(2024, 10, 25, 12, 0), 4, 0, berlin),
            25 * 3600);
}

TEST_F(ReportingTest, NightlyRunNowStoresChainsAndWritesFiles) {
  const Fleet f = MakeFleet();
  double clock = NowUnixSeconds();
  NightlyOptions o;
  o.reports_dir = dir_.file("out/nightly");  // created on first use
  o.now = [&clock] { return clock; };
  NightlyReporter nightly(o, writer_.get());

  auto first = nightly.RunNow();
  ASSERT_TRUE(first.ok()) << first.error().message;
  EXPECT_EQ(first->since, 0);
  EXPECT_EQ(first->until, clock);
  EXPECT_EQ(first->campaigns, 3);
  auto rec = Reader()->GetReport(first->report_id);
  ASSERT_TRUE(rec.ok());
  EXPECT_EQ(rec->kind, "nightly");
  const fs::path dir(o.reports_dir);
  const std::string base = "report-" + std::to_string(first->report_id);
  EXPECT_EQ(ReadFile(dir / (base + ".json")), rec->json);
  EXPECT_EQ(ReadFile(dir / (base + ".html")), rec->html);
  EXPECT_EQ(json::parse(rec->json)["summary"]["fail"], 1);

  // The next one starts where the last ended: only a window re-run since
  // (saved once the wall clock has moved past the first report's end).
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const std::int64_t rerun = SaveCampaign(f.b, t0_);
  clock = NowUnixSeconds() + 1;
  auto second = nightly.RunNow();
  ASSERT_TRUE(second.ok()) << second.error().message;
  EXPECT_EQ(second->since, first->until);
  EXPECT_EQ(second->until, clock);
  EXPECT_EQ(second->campaigns, 1);
  auto rec2 = Reader()->GetReport(second->report_id);
  ASSERT_TRUE(rec2.ok());
  EXPECT_EQ(json::parse(rec2->json)["campaigns"][0]["fit"]["id"], rerun);
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    EXPECT_NE(e.path().extension().string(), ".tmp") << e.path();
    ++files;
  }
  EXPECT_EQ(files, 4u);

  const json items = json::parse(Call("GET", "/api/v1/reports", "", "").body)["reports"];
  ASSERT_EQ(items.size(), 2u);
  EXPECT_EQ(items[0]["id"], second->report_id);
  EXPECT_EQ(items[0]["kind"], "nightly");
  EXPECT_EQ(items[0]["since"], first->until);
}

// POST /api/v1/reports {"timezone"}: validated (400 with the reason, nothing
// stored), recorded in the report, its HTML printed in it; the stored page is
// what re-rendering the stored JSON gives, whatever the service's zone.
TEST_F(ReportingTest, ReportTimezoneIsValidatedRecordedAndReusedOnRebuild) {
  MakeFleet();
  for (const char* bad : {R"({"timezone": "Mars/Olympus"})", R"({"timezone": "../etc/passwd"})",
                          R"({"timezone": 1})", R"({"timezone": ""})"}) {
    const Response r = Call("POST", "/api/v1/reports", bad);
    ASSERT_EQ(r.status, 400) << bad << ": " << r.body;
    const json e = json::parse(r.body)["error"];
    EXPECT_EQ(e["code"], "invalid_argument") << bad;
    EXPECT_EQ(e["message"].get<std::string>().rfind("timezone: ", 0), 0u) << e["message"];
  }
  EXPECT_NE(json::parse(Call("POST", "/api/v1/reports", R"({"timezone": "Mars/Olympus"})")
                            .body)["error"]["message"]
                .get<std::string>()
                .find("unknown zone 'Mars/Olympus'"),
            std::string::npos);
  EXPECT_EQ(json::parse(Call("GET", "/api/v1/reports", "", "").body)["reports"].size(), 0u);

  Response r = Call("POST", "/api/v1/reports", R"({"timezone": "Europe/Berlin"})");
  ASSERT_EQ(r.status, 201) << r.body;
  const json made = json::parse(r.body);
  EXPECT_EQ(made["report"]["meta"]["timezone"], "Europe/Berlin");
  EXPECT_TRUE(made["report"]["meta"]["until"].is_number()) << "JSON stays Unix seconds";
  const std::string id = made["id"].dump();
  const Response page = Call("GET", "/api/v1/reports/" + id + ".html", "", "");
  ASSERT_EQ(page.status, 200);
  auto berlin = LabTimeZone::Find("Europe/Berlin");
  ASSERT_TRUE(berlin.ok());
  const double until = made["report"]["meta"]["until"].get<double>();
  EXPECT_NE(page.body.find(berlin->Format(until)), std::string::npos);
  EXPECT_NE(page.body.find("Times in Europe/Berlin"), std::string::npos);
  // Rebuilt from the stored JSON (the service's zone is UTC here): the same bytes.
  auto rec = Reader()->GetReport(made["id"].get<std::int64_t>());
  ASSERT_TRUE(rec.ok());
  EXPECT_EQ(RenderReportHtml(json::parse(rec->json)), rec->html);
  EXPECT_EQ(rec->html, page.body);

  // Without the field: the service's zone (UTC), printed "… UTC".
  r = Call("POST", "/api/v1/reports", "{}");
  ASSERT_EQ(r.status, 201) << r.body;
  const json utc = json::parse(r.body);
  EXPECT_EQ(utc["report"]["meta"]["timezone"], "UTC");
  const Response utc_page = Call("GET", "/api/v1/reports/" + utc["id"].dump() + ".html", "", "");
  EXPECT_NE(utc_page.body.find(LabTimeZone().Format(utc["report"]["meta"]["until"].get<double>())),
            std::string::npos);
  EXPECT_EQ(utc_page.body.find("CET (+01:00)"), std::string::npos);

  // MakeReport itself refuses a bad zone.
  ReportRequest rq;
  rq.until = NowUnixSeconds();
  rq.timezone = "Nowhere/Special";
  auto bad = MakeReport(*Reader(), rq);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().name(), "invalid_argument");
}

TEST_F(ReportingTest, NightlyTimerFiresAtTheLabsTimeAndStopsPromptly) {
  MakeFleet();
  // A clock 0.3 s before the next 02:00 in the lab's zone.
  auto berlin = LabTimeZone::Find("Europe/Berlin");
  ASSERT_TRUE(berlin.ok()) << berlin.error().message;
  const double real = NowUnixSeconds();
  const auto target = NextReportTime(static_cast<std::time_t>(real), 2, 0, *berlin);
  const double offset = static_cast<double>(target) - 0.3 - real;
  NightlyOptions o;
  o.zone = *berlin;
  o.now = [offset] { return NowUnixSeconds() + offset; };
  NightlyReporter nightly(o, writer_.get());
  nightly.Start();
  std::vector<ReportRecord> reports;
  bool listed = true;
  test_support::WaitFor(
      [&] {
        auto l = Reader()->ListReports();
        listed = l.ok();
        if (listed) reports = *l;
        return !listed || !reports.empty();
      },
      std::chrono::seconds(30), std::chrono::milliseconds(20));
  ASSERT_TRUE(listed);
  ASSERT_EQ(reports.size(), 1u);
  EXPECT_EQ(reports[0].kind, "nightly");
  EXPECT_GE(reports[0].until, static_cast<double>(target));
  // Made in the lab's zone: recorded, and its times printed in it (02:00
  // CET or CEST, whichever holds at the target).
  auto rec = Reader()->GetReport(reports[0].id);
  ASSERT_TRUE(rec.ok());
  EXPECT_EQ(json::parse(rec->json)["meta"]["timezone"], "Europe/Berlin");
  const std::string local_until = berlin->Format(reports[0].until);
  EXPECT_EQ(local_until.substr(11, 5), "02:00") << local_until;
  EXPECT_NE(rec->html.find(local_until), std::string::npos) << local_until;
  const auto t_stop = std::chrono::steady_clock::now();
  nightly.Stop();  // sleeping towards tomorrow's 02:00
  const double stop_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_stop).count();
  std::cout << "[ reporting ] nightly Stop() while sleeping: " << stop_ms << " ms\n";
  EXPECT_LT(stop_ms, 1000);
  auto l = Reader()->ListReports();
  ASSERT_TRUE(l.ok());
  EXPECT_EQ(l->size(), 1u);
}

}  // namespace
}  // namespace servodrift::server
