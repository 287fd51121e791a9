// API handlers called directly (no socket) on an in-memory store: tables,
// runs, sample ingest semantics (duplicates, conflicts, garbage → exact
// counts and statuses), auth, decimated and CSV reads, fits, OpenAPI.
#include "api/api.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <future>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "core/simulator.h"
#include "metrics/metrics.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/api_fixture.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr const char* kAdmin = test_support::kAdminToken;

// Tolerances, named for what they bound.
constexpr double kFitStdTolArcsec = 0.5;  // residual std of a fit of 2″ encoder noise, ″
constexpr double kNominalFollowsXDeg = 30.0 / 3600;  // nominal curve vs the data, inner axis: 30″
constexpr double kNominalFollowsYDeg = 60.0 / 3600;  // the same, outer axis (noisier): 60″
constexpr double kIntervalTolS = 1e-9;               // sample interval and gap threshold, s

std::string Fixed(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

std::string CsvLine(double t, double x, double y) {
  return Fixed(t, 6) + "," + Fixed(x, 9) + "," + Fixed(y, 9) + "\n";
}

class ApiTest : public test_support::ApiFixture {
 protected:
  void SetUp() override {
    ASSERT_NO_FATAL_FAILURE(ApiFixture::SetUp());
    // Whole seconds, four days ago: inside the accepted time range.
    t0_ = std::floor(NowUnixSeconds() / 86400.0) * 86400.0 - 4 * 86400.0;
  }

  // Creates table "T1" and a run; returns {id, token}.
  std::pair<std::int64_t, std::string> MakeRun(const std::string& serial = "G-1") {
    Response t = Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45.5})");
    EXPECT_TRUE(t.status == 201 || t.status == 409) << t.body;
    Response r = Call("POST", "/api/v1/runs",
                      json{{"gyro", serial},
                           {"table", "T1"},
                           {"plan", {{"warmup_h", 24}, {"fit_h", 24}, {"eval_h", 24}}},
                           {"limits", {{"residual_std_inner_arcsec", 8.64}}}}
                          .dump());
    EXPECT_EQ(r.status, 201) << r.body;
    const json j = Body(r);
    return {j["id"].get<std::int64_t>(), j["ingest_token"].get<std::string>()};
  }

  double t0_ = 0;
};

TEST_F(ApiTest, HealthReadyMetrics) {
  EXPECT_EQ(Call("GET", "/healthz", "", "").status, 200);
  Response ready = Call("GET", "/readyz", "", "");
  EXPECT_EQ(ready.status, 200) << ready.body;
  EXPECT_EQ(Body(ready)["status"], "ready");
  Response m = Call("GET", "/metrics", "", "");
  EXPECT_EQ(m.status, 200);
  EXPECT_NE(m.content_type.find("text/plain"), std::string::npos);
  EXPECT_NE(m.body.find("servodrift_samples_accepted_total 0"), std::string::npos);
  EXPECT_NE(m.body.find("servodrift_commit_latency_seconds_bucket{le=\"+Inf\"}"),
            std::string::npos);
}

TEST_F(ApiTest, TablesAndRuns) {
  Response t = Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45.5})");
  ASSERT_EQ(t.status, 201) << t.body;
  EXPECT_EQ(Body(t)["name"], "T1");
  EXPECT_EQ(Body(t)["ingest_token"].get<std::string>().size(), 64u);
  EXPECT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 1})").status, 409);
  EXPECT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T2"})").status, 400);
  EXPECT_EQ(Call("POST", "/api/v1/tables", "{not json").status, 400);
  EXPECT_EQ(Call("POST", "/api/v1/tables", R"({"name": "T3", "latitude_deg": 0})", "").status, 401);
  Response list = Call("GET", "/api/v1/tables", "", "");
  ASSERT_EQ(list.status, 200);
  ASSERT_EQ(Body(list)["tables"].size(), 1u);
  EXPECT_EQ(Body(list)["tables"][0]["latitude_deg"], 45.5);

  Response bad = Call("POST", "/api/v1/runs", R"({"gyro": "G", "table": "nope"})");
  EXPECT_EQ(bad.status, 404) << bad.body;
  EXPECT_EQ(
      Call("POST", "/api/v1/runs", R"({"gyro": "G", "table": "T1", "limits": {"x": 1}})").status,
      400);
  auto [id, token] = MakeRun();
  EXPECT_EQ(token.size(), 64u);
  Response run = Call("GET", "/api/v1/runs/" + std::to_string(id), "", "");
  ASSERT_EQ(run.status, 200) << run.body;
  const json r = Body(run);
  EXPECT_EQ(r["status"], "active");
  EXPECT_EQ(r["stage"], "warming_up");  // no samples yet
  EXPECT_EQ(r["schedule"]["stage"], "warming_up");
  EXPECT_EQ(r["schedule"]["progress"]["plan_total_h"], 72.0);
  EXPECT_EQ(r["gyro"]["serial"], "G-1");
  EXPECT_EQ(r["samples"], 0);
  EXPECT_TRUE(r["last_t"].is_null());
  EXPECT_EQ(Call("GET", "/api/v1/runs/999", "", "").status, 404);
  EXPECT_EQ(Call("GET", "/api/v1/runs/abc", "", "").status, 404);

  Response runs = Call("GET", "/api/v1/runs?gyro=G-1&status=active", "", "");
  ASSERT_EQ(runs.status, 200) << runs.body;
  EXPECT_EQ(Body(runs)["runs"].size(), 1u);
  EXPECT_EQ(Call("GET", "/api/v1/runs?status=bogus", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/runs?limit=x", "", "").status, 400);

  // Finish: then ingest is refused.
  Response fin = Call("POST", "/api/v1/runs/" + std::to_string(id) + "/finish");
  EXPECT_EQ(fin.status, 200) << fin.body;
  EXPECT_EQ(Call("POST", "/api/v1/runs/" + std::to_string(id) + "/finish").status, 409);
  Response late = Call("POST", "/api/v1/runs/" + std::to_string(id) + "/samples",
                       "t,theta_x,theta_y\n" + CsvLine(t0_, 0, 0), token);
  EXPECT_EQ(late.status, 409) << late.body;
}

// The plan's warmup_h "auto" and the run's angle unit
// (campaigns/campaign_schedule.h ParseRunPlan, Store::InsertSamples).
TEST_F(ApiTest, PlanWarmupAutoAndAngleUnitAreValidatedAndShown) {
  MakeRun();
  const auto create = [&](const json& extra) {
    json body = {{"gyro", "G-auto"}, {"table", "T1"}};
    body.update(extra);
    return Call("POST", "/api/v1/runs", body.dump());
  };
  const auto refused = [&](const json& extra, const std::string& needle) {
    Response r = create(extra);
    EXPECT_EQ(r.status, 400) << extra.dump() << " " << r.body;
    if (r.status != 400) return;
    const json e = Body(r)["error"];
    EXPECT_EQ(e["code"], "invalid_argument");
    EXPECT_NE(e["message"].get<std::string>().find(needle), std::string::npos) << e.dump();
  };
  refused({{"plan", {{"warmup_h", "auto"}}}}, "warmup_max_h: required");
  refused({{"plan", {{"warmup_h", "auto"}, {"warmup_max_h", -3}}}}, "warmup_max_h");
  refused({{"plan", {{"warmup_h", "soon"}, {"warmup_max_h", 3}}}}, "\"soon\"");
  refused({{"plan", {{"warmup_h", 24}, {"warmup_max_h", 3}}}}, "only with");
  refused({{"plan", {{"warmup_h", -1}}}}, "plan.warmup_h");
  refused({{"plan", {{"fit", 1}}}}, "unknown key 'fit'");
  refused({{"angle_unit", "grad"}}, "angle_unit");
  // A table's unit: its runs' default.
  Response bad_table =
      Call("POST", "/api/v1/tables", R"({"name": "T-bad", "latitude_deg": 1, "angle_unit": "x"})");
  EXPECT_EQ(bad_table.status, 400) << bad_table.body;
  Response arcsec_table =
      Call("POST", "/api/v1/tables",
           R"({"name": "T-arcsec", "latitude_deg": 1, "angle_unit": "arcsec"})");
  ASSERT_EQ(arcsec_table.status, 201) << arcsec_table.body;
  const json tables = Body(Call("GET", "/api/v1/tables", "", ""))["tables"];
  ASSERT_EQ(tables.size(), 2u);
  EXPECT_EQ(tables[0]["name"], "T-arcsec");
  EXPECT_EQ(tables[0]["angle_unit"], "arcsec");
  EXPECT_EQ(tables[1]["angle_unit"], "deg");
  Response on_arcsec = Call("POST", "/api/v1/runs", R"({"gyro": "G-s", "table": "T-arcsec"})");
  ASSERT_EQ(on_arcsec.status, 201) << on_arcsec.body;
  EXPECT_EQ(Body(Call("GET", "/api/v1/runs/" + std::to_string(Body(on_arcsec)["id"].get<int>()), "",
                      ""))["angle_unit"],
            "arcsec");
  refused({{"angle_unit", 1}}, "angle_unit");

  Response ok =
      create({{"plan", {{"warmup_h", "auto"}, {"warmup_max_h", 30}}}, {"angle_unit", "rad"}});
  ASSERT_EQ(ok.status, 201) << ok.body;
  const std::int64_t id = Body(ok)["id"].get<std::int64_t>();
  const std::string token = Body(ok)["ingest_token"].get<std::string>();
  const json run = Body(Call("GET", "/api/v1/runs/" + std::to_string(id), "", ""));
  EXPECT_EQ(run["plan"]["warmup_h"], "auto");
  EXPECT_EQ(run["plan"]["warmup_max_h"], 30);
  EXPECT_EQ(run["angle_unit"], "rad");
  EXPECT_EQ(run["schedule"]["progress"]["plan_total_h"], 78);
  // Samples in radians are stored in degrees.
  Response in =
      Call("POST", "/api/v1/runs/" + std::to_string(id) + "/samples",
           "t,theta_x,theta_y\n" + CsvLine(t0_, 0.0349065850, -0.0087266463), token, "text/csv");
  ASSERT_EQ(in.status, 200) << in.body;
  Response exported =
      Call("GET", "/api/v1/runs/" + std::to_string(id) + "/samples?format=csv", "", "");
  ASSERT_TRUE(static_cast<bool>(exported.stream));
  std::string csv;
  while (auto c = exported.stream()) csv += *c;
  const std::string row = csv.substr(csv.find('\n') + 1);  // t,theta_x,theta_y
  const std::size_t c1 = row.find(','), c2 = row.find(',', c1 + 1);
  ASSERT_NE(c2, std::string::npos) << csv;
  EXPECT_NEAR(std::stod(row.substr(c1 + 1, c2 - c1 - 1)), 2.0, 1e-7) << csv;
  EXPECT_NEAR(std::stod(row.substr(c2 + 1)), -0.5, 1e-7) << csv;
  // The default unit is degrees.
  EXPECT_EQ(Body(Call("GET", "/api/v1/runs/1", "", ""))["angle_unit"], "deg");
}

TEST_F(ApiTest, IngestCsvWithDuplicatesConflictsAndGarbage) {
  auto [id, token] = MakeRun();
  const std::string url = "/api/v1/runs/" + std::to_string(id) + "/samples";
  std::string first = "t,theta_x,theta_y\n";
  for (int i = 0; i < 5; ++i) first += CsvLine(t0_ + i, 0.1 * i, -0.1 * i);
  const std::string run_url = "/api/v1/runs/" + std::to_string(id);
  EXPECT_EQ(Body(Call("GET", run_url, "", ""))["samples"], 0);  // now cached
  Response r = Call("POST", url, first, token, "text/csv");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(Body(r), json::parse(R"({"accepted":5,"duplicates":0,"rejected":[],
                                     "rejected_total":0})"));
  // The commit invalidated the cached run: the answer after an ack is fresh.
  EXPECT_EQ(Body(Call("GET", run_url, "", ""))["samples"], 5);

  // Line numbers count the header as line 1.
  std::string second = "t,theta_x,theta_y\n";
  second += CsvLine(t0_ + 1, 0.1, -0.1);   // 2: duplicate
  second += CsvLine(t0_ + 2, 0.2, -0.2);   // 3: duplicate
  second += CsvLine(t0_ + 3, 5.0, 5.0);    // 4: conflict
  second += "garbage,line\n";              // 5: parse error
  second += CsvLine(t0_ + 10, 91.0, 0.0);  // 6: |theta_x| > 90
  second += CsvLine(t0_ + 5, 0.5, -0.5);   // 7: new
  second += "\n";                          // 8: blank, skipped
  second += CsvLine(t0_ - 1, -0.1, 0.1);   // 9: new, out of order
  second += CsvLine(t0_ + 5, 0.5, -0.5);   // 10: duplicate within the batch
  r = Call("POST", url, second, token, "text/csv");
  ASSERT_EQ(r.status, 400) << r.body;
  const json j = Body(r);
  EXPECT_EQ(j["accepted"], 2);
  EXPECT_EQ(j["duplicates"], 3);
  EXPECT_EQ(j["rejected_total"], 3);
  ASSERT_EQ(j["rejected"].size(), 3u);
  EXPECT_EQ(j["rejected"][0]["line"], 4);
  EXPECT_NE(j["rejected"][0]["error"].get<std::string>().find("conflict"), std::string::npos);
  EXPECT_EQ(j["rejected"][1]["line"], 5);
  EXPECT_EQ(j["rejected"][2]["line"], 6);
  EXPECT_NE(j["rejected"][2]["error"].get<std::string>().find("90"), std::string::npos);

  // The stored value of the conflicting timestamp was kept.
  Response run = Call("GET", "/api/v1/runs/" + std::to_string(id), "", "");
  EXPECT_EQ(Body(run)["samples"], 7);
  EXPECT_EQ(Body(run)["first_t"], t0_ - 1);
  EXPECT_EQ(Body(run)["last_t"], t0_ + 5);
  Response all = Call("GET", url + "?max_points=100", "", "");
  ASSERT_EQ(all.status, 200) << all.body;
  EXPECT_EQ(Body(all)["theta_x"][4], 0.3);

  EXPECT_EQ(metrics_.samples_accepted.value(), 7u);
  EXPECT_EQ(metrics_.samples_duplicate.value(), 3u);
  EXPECT_EQ(metrics_.samples_rejected.value(), 3u);
}

TEST_F(ApiTest, IngestNdjsonAndMediaTypes) {
  auto [id, token] = MakeRun();
  const std::string url = "/api/v1/runs/" + std::to_string(id) + "/samples";
  const std::string body =
      json{{"t", t0_}, {"theta_x", 1.0}, {"theta_y", 2.0}}.dump() + "\n" + "{\"t\": \"soon\"}\n" +
      "[1,2,3]\n" + json{{"t", t0_ + 1}, {"theta_x", 1.5}, {"theta_y", 2.5}}.dump() + "\n{broken\n";
  Response r = Call("POST", url, body, token, "application/x-ndjson");
  ASSERT_EQ(r.status, 400) << r.body;
  const json j = Body(r);
  EXPECT_EQ(j["accepted"], 2);
  EXPECT_EQ(j["rejected_total"], 3);
  EXPECT_EQ(j["rejected"][0]["line"], 2);
  EXPECT_EQ(j["rejected"][1]["line"], 3);
  EXPECT_EQ(j["rejected"][2]["line"], 5);
  EXPECT_EQ(Call("POST", url, "x", token, "application/xml").status, 415);
}

TEST_F(ApiTest, IngestNeedsTheRunToken) {
  auto [id, token] = MakeRun();
  auto [other, other_token] = MakeRun("G-2");
  const std::string url = "/api/v1/runs/" + std::to_string(id) + "/samples";
  const std::string body = "t,theta_x,theta_y\n" + CsvLine(t0_, 0, 0);
  EXPECT_EQ(Call("POST", url, body, "").status, 401);
  EXPECT_EQ(Call("POST", url, body, "wrong").status, 401);
  EXPECT_EQ(Call("POST", url, body, other_token).status, 401);  // another run's token
  EXPECT_EQ(Call("POST", url, body, token).status, 200);
  EXPECT_EQ(Call("POST", "/api/v1/runs/424242/samples", body, token).status, 401);
}

TEST_F(ApiTest, DecimatedSamplesKeepSpikesAndCsvStreams) {
  auto [id, token] = MakeRun();
  const std::string url = "/api/v1/runs/" + std::to_string(id) + "/samples";
  constexpr int kN = 5000;
  std::string body = "t,theta_x,theta_y\n";
  for (int i = 0; i < kN; ++i) {
    const double spike = i == 3217 ? 45.0 : 0.0;
    body += CsvLine(t0_ + i, std::sin(i * 0.01) + spike, std::cos(i * 0.01));
  }
  ASSERT_EQ(Call("POST", url, body, token).status, 200);

  Response d = Call("GET", url + "?max_points=100", "", "");
  ASSERT_EQ(d.status, 200) << d.body;
  json j = Body(d);
  EXPECT_LE(j["t"].size(), 100u);
  EXPECT_GE(j["t"].size(), 50u);
  EXPECT_EQ(j["source_count"], kN);
  EXPECT_TRUE(j["decimated"].get<bool>());
  double max_x = -1e9;
  for (const json& v : j["theta_x"]) max_x = std::max(max_x, v.get<double>());
  EXPECT_GT(max_x, 44.0);  // the spike survived

  // A sub-range.
  d = Call("GET",
           url + "?from=" + Fixed(t0_ + 100, 0) + "&to=" + Fixed(t0_ + 199, 0) + "&max_points=1000",
           "", "");
  ASSERT_EQ(d.status, 200);
  j = Body(d);
  EXPECT_EQ(j["source_count"], 100);
  EXPECT_EQ(j["t"].size(), 100u);
  EXPECT_EQ(j["t"][0], t0_ + 100);
  EXPECT_EQ(Call("GET", url + "?from=abc", "", "").status, 400);

  // CSV: header then every sample, in chunks, identical to what was sent.
  Response csv = Call("GET", url + "?format=csv", "", "");
  ASSERT_EQ(csv.status, 200);
  EXPECT_EQ(csv.content_type, "text/csv");
  ASSERT_TRUE(static_cast<bool>(csv.stream));
  std::string text;
  int chunks = 0;
  while (auto c = csv.stream()) {
    text += *c;
    ++chunks;
  }
  EXPECT_EQ(text, body);
  EXPECT_GE(chunks, 1);
}

TEST_F(ApiTest, FitOnStoredWindow) {
  auto [id, token] = MakeRun("G-FIT");
  core::SamplingOptions s;
  s.start_unix_s = t0_ - 86400.0;  // 3 days ending two days before now
  s.days = 3;
  s.rate_hz = 0.1;
  s.noise_x_arcsec = 2;
  s.noise_y_arcsec = 7;
  core::ModelFormOptions m;
  m.t0_unix_s = s.start_unix_s + 86400.0;
  auto series = core::SimulateModelForm(s, m);
  ASSERT_TRUE(series.ok()) << series.error().message;
  std::string body = "t,theta_x,theta_y\n";
  for (std::size_t i = 0; i < series->size(); ++i) {
    body += CsvLine(series->t_s[i], series->theta_x_deg[i], series->theta_y_deg[i]);
  }
  const std::string run_url = "/api/v1/runs/" + std::to_string(id);
  Response in = Call("POST", run_url + "/samples", body, token);
  ASSERT_EQ(in.status, 200) << in.body.substr(0, 500);

  Response f = Call("POST", run_url + "/fits", R"({"method": "refined"})");
  ASSERT_EQ(f.status, 201) << f.body.substr(0, 500);
  const json fit = Body(f);
  ASSERT_TRUE(fit.contains("id"));
  EXPECT_EQ(fit["method"], "refined");
  EXPECT_TRUE(fit["verdict"]["result"].is_string());
  EXPECT_NEAR(fit["residuals"]["inner"]["std_arcsec"].get<double>(), 2.0, kFitStdTolArcsec);
  EXPECT_EQ(metrics_.fits_run.value(), 1u);

  const std::string fid = std::to_string(fit["id"].get<std::int64_t>());
  Response one = Call("GET", "/api/v1/fits/" + fid, "", "");
  ASSERT_EQ(one.status, 200);
  EXPECT_FALSE(Body(one).contains("residual_series"));
  EXPECT_EQ(Body(one)["model"], fit["model"]);
  EXPECT_EQ(Body(one)["status"], "ok");  // as in the fits list; the run page reads it
  Response res = Call("GET", "/api/v1/fits/" + fid + "/residuals?max_points=200", "", "");
  ASSERT_EQ(res.status, 200);
  EXPECT_LE(Body(res)["t"].size(), 200u);
  EXPECT_GT(Body(res)["t"].size(), 100u);
  // The figure data: days 2–3 recorded, the nominal curve over the same span
  // (close to the data: the residual std is ~2″/7″), the residuals decimated.
  Response ser = Call("GET", "/api/v1/fits/" + fid + "/series?max_points=300", "", "");
  ASSERT_EQ(ser.status, 200) << ser.body.substr(0, 300);
  const json sj = Body(ser);
  const json& raw = sj["raw_series"];
  const json& nominal = sj["nominal_series"];
  ASSERT_TRUE(raw.is_object());
  ASSERT_TRUE(nominal.is_object());
  ASSERT_GT(raw["t"].size(), 100u);
  EXPECT_EQ(raw["theta_x"].size(), raw["t"].size());
  ASSERT_GE(nominal["t"].size(), 2u);
  EXPECT_EQ(nominal["t"].front(), raw["t"].front());
  EXPECT_EQ(nominal["t"].back(), raw["t"].back());
  EXPECT_NEAR(nominal["theta_x"].front().get<double>(), raw["theta_x"].front().get<double>(),
              kNominalFollowsXDeg);
  EXPECT_NEAR(nominal["theta_y"].back().get<double>(), raw["theta_y"].back().get<double>(),
              kNominalFollowsYDeg);
  EXPECT_LE(sj["residual_series"]["t"].size(), 300u);
  EXPECT_GT(sj["residual_series"]["t"].size(), 100u);
  EXPECT_EQ(sj["residual_series"]["source_count"], Body(res)["source_count"]);
  EXPECT_EQ(Call("GET", "/api/v1/fits/" + fid + "/series?max_points=1", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/fits/999999/series", "", "").status, 404);
  Response list = Call("GET", run_url + "/fits", "", "");
  ASSERT_EQ(list.status, 200);
  ASSERT_EQ(Body(list)["fits"].size(), 1u);
  EXPECT_EQ(Body(list)["fits"][0]["verdict"], fit["verdict"]["result"]);
  Response run = Call("GET", run_url, "", "");
  EXPECT_EQ(Body(run)["latest_fit"]["id"], fit["id"]);
  // Samples every 10 s up to 72 h − 10 s: the next is due at 72 h, so the
  // campaign window is complete; without a scheduler its result is pending.
  EXPECT_EQ(Body(run)["stage"], "evaluating");
  EXPECT_EQ(Body(run)["schedule"]["windows"][0]["complete"], true);
  EXPECT_TRUE(Body(run)["schedule"]["next_window"].is_null());
  // Without a scheduler no early verdict is kept: the field is null.
  EXPECT_TRUE(Body(run)["schedule"].contains("early_verdict"));
  EXPECT_TRUE(Body(run)["schedule"]["early_verdict"].is_null());
  Response gyro = Call("GET", "/api/v1/gyros/G-FIT", "", "");
  ASSERT_EQ(gyro.status, 200) << gyro.body;
  EXPECT_EQ(Body(gyro)["runs"][0]["fits"].size(), 1u);
  EXPECT_EQ(Call("GET", "/api/v1/gyros/NOPE", "", "").status, 404);
  // A serial with '/' is addressed percent-encoded.
  MakeRun("ESG/0101");
  Response slash = Call("GET", "/api/v1/gyros/ESG%2F0101", "", "");
  ASSERT_EQ(slash.status, 200) << slash.body;
  EXPECT_EQ(Body(slash)["serial"], "ESG/0101");
  EXPECT_EQ(Body(slash)["runs"].size(), 1u);

  // A window that is too short is 422, not a crash; bad windows 400.
  Response shortw =
      Call("POST", run_url + "/fits", json{{"fit", {{"from", t0_}, {"to", t0_ + 600}}}}.dump());
  EXPECT_EQ(shortw.status, 422) << shortw.body;
  Response badw =
      Call("POST", run_url + "/fits", json{{"fit", {{"from", t0_}, {"to", t0_ - 1}}}}.dump());
  EXPECT_EQ(badw.status, 400) << badw.body;
  EXPECT_EQ(Call("POST", run_url + "/fits", R"({"method": "magic"})").status, 400);
  EXPECT_EQ(Call("POST", run_url + "/fits", "{}", "").status, 401);
}

TEST_F(ApiTest, AcceptanceProfilesPerGyroModel) {
  const std::string limits =
      R"({"limits": {"residual_std_inner_arcsec": 5, "a0_abs_deg_per_h": 0.1}})";
  EXPECT_EQ(Call("PUT", "/api/v1/profiles/EG-7", limits, "").status, 401);
  Response put = Call("PUT", "/api/v1/profiles/EG-7", limits);
  ASSERT_EQ(put.status, 200) << put.body;
  EXPECT_EQ(Call("PUT", "/api/v1/profiles/EG-7", R"({"limits": {"nope": 1}})").status, 400);
  EXPECT_EQ(Call("PUT", "/api/v1/profiles/EG-7", R"({"limits": 3})").status, 400);
  Response list = Call("GET", "/api/v1/profiles", "", "");
  ASSERT_EQ(list.status, 200);
  ASSERT_EQ(Body(list)["profiles"].size(), 1u);
  EXPECT_EQ(Body(list)["profiles"][0]["model"], "EG-7");
  EXPECT_EQ(Body(list)["profiles"][0]["limits"]["residual_std_inner_arcsec"], 5);
  // Plans take the coverage floor and the rolling mode; bad values are 400.
  Call("POST", "/api/v1/tables", R"({"name": "TP", "latitude_deg": 10})");
  Response run = Call("POST", "/api/v1/runs",
                      R"({"gyro": "G-P", "table": "TP", "plan": {"min_coverage": 0.8,
                          "rolling": true}})");
  ASSERT_EQ(run.status, 201) << run.body;
  Response got = Call("GET", "/api/v1/runs/" + std::to_string(Body(run)["id"].get<int>()), "", "");
  EXPECT_EQ(Body(got)["plan"]["min_coverage"], 0.8);
  EXPECT_EQ(Body(got)["plan"]["rolling"], true);
  EXPECT_EQ(
      Call("POST", "/api/v1/runs", R"({"gyro": "G-P", "table": "TP", "plan": {"min_coverage": 2}})")
          .status,
      400);
  EXPECT_EQ(
      Call("POST", "/api/v1/runs", R"({"gyro": "G-P", "table": "TP", "plan": {"rolling": 1}})")
          .status,
      400);
}

TEST_F(ApiTest, GapsOfARunListHolesWithEstimates) {
  auto [id, token] = MakeRun();
  const std::string run_url = "/api/v1/runs/" + std::to_string(id);
  // 1 Hz over 20 blocks (the typical interval is the median of the newest
  // 16); samples 100..109 (10 s) and 300 (1 s) missing.
  std::string body = "t,theta_x,theta_y\n";
  for (int i = 0; i < 20000; ++i) {
    if ((i >= 100 && i < 110) || i == 300) continue;
    body += CsvLine(t0_ + i, 0.001 * i, 0);
  }
  ASSERT_EQ(Call("POST", run_url + "/samples", body, token).status, 200);

  Response r = Call("GET", run_url + "/gaps", "", "");
  ASSERT_EQ(r.status, 200) << r.body;
  json j = Body(r);
  EXPECT_EQ(j["run"], id);
  EXPECT_EQ(j["samples"], 20000 - 11);
  EXPECT_DOUBLE_EQ(j["first_t"].get<double>(), t0_);
  EXPECT_DOUBLE_EQ(j["last_t"].get<double>(), t0_ + 19999);
  EXPECT_NEAR(j["interval_s"].get<double>(), 1.0, kIntervalTolS);
  EXPECT_NEAR(j["threshold_s"].get<double>(), 1.5, kIntervalTolS);
  EXPECT_FALSE(j["truncated"].get<bool>());
  ASSERT_EQ(j["gaps"].size(), 2u);
  EXPECT_DOUBLE_EQ(j["gaps"][0]["from"].get<double>(), t0_ + 99);
  EXPECT_DOUBLE_EQ(j["gaps"][0]["to"].get<double>(), t0_ + 110);
  EXPECT_DOUBLE_EQ(j["gaps"][0]["missing_s"].get<double>(), 11);
  EXPECT_EQ(j["gaps"][0]["missing_samples_est"], 10);
  EXPECT_DOUBLE_EQ(j["gaps"][1]["from"].get<double>(), t0_ + 299);
  EXPECT_EQ(j["gaps"][1]["missing_samples_est"], 1);

  r = Call("GET", run_url + "/gaps?max_gaps=1", "", "");
  ASSERT_EQ(r.status, 200) << r.body;
  j = Body(r);
  EXPECT_EQ(j["gaps"].size(), 1u);
  EXPECT_TRUE(j["truncated"].get<bool>());
  EXPECT_DOUBLE_EQ(j["complete_through"].get<double>(), t0_ + 299);

  EXPECT_EQ(Call("GET", run_url + "/gaps?max_gaps=-1", "", "").status, 400);
  EXPECT_EQ(Call("GET", run_url + "/gaps?max_gaps=x", "", "").status, 400);
  EXPECT_EQ(Call("GET", "/api/v1/runs/999/gaps", "", "").status, 404);
  bool read_auth = false;
  for (const Route& route : api_->router().routes()) {
    if (route.pattern == "/api/v1/runs/{id}/gaps") read_auth = route.auth == Auth::kRead;
  }
  EXPECT_TRUE(read_auth);
}

TEST_F(ApiTest, OpenApiDescribesEveryRoute) {
  Response r = Call("GET", "/api/v1/openapi.json", "", "");
  ASSERT_EQ(r.status, 200);
  const json doc = Body(r);
  std::set<std::pair<std::string, std::string>> documented, routed;
  for (const auto& [path, ops] : doc["paths"].items()) {
    for (const auto& [method, op] : ops.items()) {
      std::string up = method;
      for (char& c : up) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
      // A documented alias (GET /api/v1/reports/{id}.html) is served by a route.
      if (op.contains("x-served-by")) {
        documented.emplace(up, op["x-served-by"].get<std::string>());
        continue;
      }
      documented.emplace(up, path);
    }
  }
  for (const Route& route : api_->router().routes()) routed.emplace(route.method, route.pattern);
  EXPECT_EQ(documented, routed);
  EXPECT_TRUE(routed.count({"PUT", "/api/v1/profiles/{model}"}));
  EXPECT_TRUE(routed.count({"GET", "/api/v1/runs/{id}"}));
  EXPECT_TRUE(routed.count({"POST", "/api/v1/reports"}));
}

// POST /api/v1/tables/{name}/token: admin only, a new token each time, the
// old one refused by the store from then on; 404 for an unknown table.
TEST_F(ApiTest, RotateTableTokenReturnsANewTokenAndTheOldOneStopsWorking) {
  Response t = Call("POST", "/api/v1/tables", R"({"name": "TR", "latitude_deg": 45.5})");
  ASSERT_EQ(t.status, 201) << t.body;
  const std::string old_token = Body(t)["ingest_token"].get<std::string>();
  EXPECT_EQ(Call("POST", "/api/v1/tables/TR/token", "", "").status, 401);
  EXPECT_EQ(Call("POST", "/api/v1/tables/TR/token", "", old_token).status, 401);
  Response r = Call("POST", "/api/v1/tables/TR/token");
  ASSERT_EQ(r.status, 200) << r.body;
  const json b = Body(r);
  EXPECT_EQ(b["table"], "TR");
  const std::string fresh = b["token"].get<std::string>();
  EXPECT_EQ(fresh.size(), 64u);
  EXPECT_NE(fresh, old_token);
  std::promise<std::pair<bool, bool>> checked;
  ASSERT_TRUE(writer_->TrySubmit(
      [&](Store& s) {
        auto o = s.reader().CheckTableToken("TR", old_token);
        auto n = s.reader().CheckTableToken("TR", fresh);
        checked.set_value({o.ok() && *o, n.ok() && *n});
      },
      [](const Status&) {}));
  const auto [old_ok, new_ok] = checked.get_future().get();
  EXPECT_FALSE(old_ok);
  EXPECT_TRUE(new_ok);
  EXPECT_EQ(Call("POST", "/api/v1/tables/nope/token").status, 404);
}

}  // namespace
}  // namespace servodrift::server
