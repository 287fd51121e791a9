// The campaign scheduler engine (server/campaigns/scheduler.cc) in-process, on a
// real database file: Store + IngestWriter + Scheduler, simulated streams on
// a short plan (warm-up 1 h, fit 12 h, evaluation 6 h at 0.1 Hz). Checks the
// scheduled result against the manual fit route, one current result per
// window through re-runs, insufficient coverage, late samples, a crash
// mid-job, the attempts cap, fit errors, rolling windows and profile limits.
#include "campaigns/scheduler.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <functional>
#include <future>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "api/api.h"
#include "campaigns/campaign_schedule.h"
#include "campaigns/window_fit.h"
#include "core/simulator.h"
#include "core/units.h"
#include "metrics/metrics.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/temp_dir.h"
#include "support/writer_apply.h"

namespace servodrift::server {
namespace {

using nlohmann::json;
using servodrift::test_support::TempDir;

constexpr double kH = 3600.0;
constexpr double kRateHz = 0.1;
constexpr auto kIdleTimeout = std::chrono::seconds(120);
constexpr char kAdmin[] = "admin-token";
// Tolerances, named for what they bound.
constexpr double kWindowEdgeTolS = 1e-6;  // a window's bounds, s
constexpr double kFitStdTolArcsec = 0.5;  // residual std of a fit of 2″ encoder noise, ″
constexpr double kCoverageTol = 0.01;     // a window's coverage (a fraction)
constexpr double kGapEdgeTolS = 11;       // a gap's edge: one sample interval (kRateHz) and 1 s

SchedulerOptions Fast() {
  SchedulerOptions o;
  o.tick = std::chrono::milliseconds(20);
  o.full_scan_interval = std::chrono::milliseconds(200);
  return o;
}

TestPlan ShortPlan() {
  TestPlan p;
  p.warmup_h = 1;
  p.fit_h = 12;
  p.eval_h = 6;
  return p;
}

class SchedulerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    // Whole hours, three days ago: inside the accepted time range.
    t0_ = std::floor(NowUnixSeconds() / kH) * kH - 3 * 86400.0;
    path_ = dir_.file("sched.db");
    auto store = Store::Open(path_);
    ASSERT_TRUE(store.ok()) << store.error().message;
    ASSERT_TRUE((*store)->CreateTable("T1", 45.5).ok());
  }
  void TearDown() override { Close(); }

  void Open(SchedulerOptions o = Fast()) {
    auto store = Store::Open(path_);
    ASSERT_TRUE(store.ok()) << store.error().message;
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), &metrics_);
    scheduler_ = std::make_unique<Scheduler>(o, writer_.get(), &metrics_);
    auto started = scheduler_->Start();
    ASSERT_TRUE(started.ok()) << started.error().message;
  }
  void Close() {
    if (scheduler_) scheduler_->Stop();
    if (writer_) writer_->Stop();
    scheduler_.reset();
    writer_.reset();
  }

  // Runs fn on the writer thread and waits for its commit.
  template <typename T>
  T Apply(std::function<T(Store&)> fn) {
    return test_support::ApplyOnWriter(*writer_, std::move(fn));
  }

  std::int64_t MakeRun(TestPlan plan, const std::string& limits = "{}",
                       AngleUnit unit = AngleUnit::kDeg) {
    RunSpec spec;
    spec.angle_unit = unit;
    spec.gyro_serial = "G-" + std::to_string(++runs_);
    spec.gyro_model = "FOG-X";
    spec.table_name = "T1";
    spec.plan = plan;
    spec.limits_json = limits;
    auto run = Apply<core::Result<CreatedRun>>([spec](Store& s) { return s.CreateRun(spec); });
    if (!run.ok()) throw std::runtime_error(run.error().message);
    return run->id;
  }

  // `hours` of the paper's model form at 0.1 Hz from t0, a 6 h oscillation
  // (so a 12 h fit window holds two periods), encoder noise 2″ / 3″.
  core::Series Simulate(double hours) const {
    core::SamplingOptions s;
    s.start_unix_s = t0_;
    s.days = hours / 24.0;
    s.rate_hz = kRateHz;
    s.noise_x_arcsec = 2;
    s.noise_y_arcsec = 3;
    core::ModelFormOptions m;
    m.t0_unix_s = t0_;
    m.omega_d_rad_s = 2 * 3.14159265358979 / (6 * kH);
    auto series = core::SimulateModelForm(s, m);
    if (!series.ok()) throw std::runtime_error(series.error().message);
    return std::move(series).value();
  }

  // Inserts the samples with t in [t0 + from_h, t0 + to_h) in batches, as the
  // ingest path does, poking the scheduler after each commit.
  void Insert(std::int64_t run, const core::Series& s, double from_h, double to_h) {
    std::vector<Sample> batch;
    auto flush = [&] {
      if (batch.empty()) return;
      auto res = Apply<core::Result<InsertResult>>(
          [run, batch](Store& st) { return st.InsertSamples(run, batch); });
      ASSERT_TRUE(res.ok()) << res.error().message;
      ASSERT_EQ(res->accepted, static_cast<std::int64_t>(batch.size()));
      scheduler_->Poke(run);
      batch.clear();
    };
    for (std::size_t i = 0; i < s.size(); ++i) {
      if (s.t_s[i] < t0_ + from_h * kH || s.t_s[i] >= t0_ + to_h * kH) continue;
      batch.push_back(Sample{s.t_s[i], s.theta_x_deg[i], s.theta_y_deg[i]});
      if (batch.size() == 1000) flush();
    }
    flush();
  }

  void WaitIdle() { ASSERT_TRUE(scheduler_->WaitIdle(kIdleTimeout)) << "scheduler not idle"; }

  std::unique_ptr<StoreReader> Reader() {
    auto r = StoreReader::Open(path_);
    if (!r.ok()) throw std::runtime_error(r.error().message);
    return std::move(r).value();
  }

  std::vector<WindowResult> Results(std::int64_t run) {
    auto r = Reader()->ListWindowResults(run);
    if (!r.ok()) throw std::runtime_error(r.error().message);
    return std::move(r).value();
  }

  std::int64_t Count(const std::string& sql) {
    auto db = Database::Open(path_);
    if (!db.ok()) throw std::runtime_error(db.error().message);
    auto st = db.value().Prepare(sql);
    if (!st.ok()) throw std::runtime_error(st.error().message);
    auto row = st.value().Step();
    if (!row.ok() || !*row) throw std::runtime_error("no row");
    return st.value().ColumnInt64(0);
  }

  json Stored(std::int64_t fit_id) {
    auto f = Reader()->GetFit(fit_id);
    if (!f.ok()) throw std::runtime_error(f.error().message);
    return json::parse(f->result_json);
  }

  TempDir dir_{"servodrift_sched_"};
  std::string path_;
  double t0_ = 0;
  int runs_ = 0;
  Metrics metrics_;
  std::unique_ptr<IngestWriter> writer_;
  std::unique_ptr<Scheduler> scheduler_;
};

TEST_F(SchedulerTest, ScheduledFitRunsWhenTheWindowCompletesAndMatchesTheManualFit) {
  Open();
  // The gyro model's profile applies: the run names no limits.
  ASSERT_TRUE(Apply<Status>([](Store& s) {
                return s.SetProfile("FOG-X", R"({"residual_std_inner_arcsec": 4.5})");
              }).ok());
  const std::int64_t run = MakeRun(ShortPlan());
  const core::Series series = Simulate(20);

  // 18 h of data: the evaluation window (13–19 h) is not complete yet.
  Insert(run, series, 0, 18);
  WaitIdle();
  EXPECT_TRUE(Results(run).empty());
  auto info = Reader()->GetRun(run);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(RunScheduleJson(*info, {})["stage"], "evaluating");

  Insert(run, series, 18, 20);
  WaitIdle();
  const auto results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  const WindowResult& r = results[0];
  EXPECT_EQ(r.window_key, "campaign");
  EXPECT_EQ(r.status, "ok");
  EXPECT_FALSE(r.stale);
  EXPECT_NEAR(r.fit_from, t0_ + 1 * kH, kWindowEdgeTolS);
  EXPECT_NEAR(r.fit_to, t0_ + 13 * kH, kWindowEdgeTolS);
  EXPECT_NEAR(r.eval_to, t0_ + 19 * kH, kWindowEdgeTolS);
  auto fit = Reader()->GetFit(r.fit_id);
  ASSERT_TRUE(fit.ok());
  EXPECT_EQ(fit->trigger, "schedule");
  EXPECT_EQ(fit->method, "refined");
  EXPECT_TRUE(fit->current);
  const json stored = json::parse(fit->result_json);
  EXPECT_EQ(stored["limits_source"], "profile");
  EXPECT_EQ(stored["verdict"]["limits"]["residual_std_inner_arcsec"], 4.5);
  EXPECT_NEAR(stored["residuals"]["inner"]["std_arcsec"].get<double>(), 2.0, kFitStdTolArcsec);
  EXPECT_EQ(metrics_.scheduled_fits_run.value(), 1u);
  info = Reader()->GetRun(run);
  EXPECT_EQ(RunScheduleJson(*info, results)["stage"], "done");

  // The same window through the shared function and through the manual fit
  // route: identical numbers.
  auto window = Reader()->LoadSeries(run, TimeRange{r.fit_from, r.eval_to});
  ASSERT_TRUE(window.ok());
  core::Limits limits;
  limits.residual_std_inner_arcsec = 4.5;
  auto direct = RunWindowFit(*window, WindowSpec{r.fit_from, r.fit_to, r.eval_to}, limits,
                             core::Method::kRefined);
  ASSERT_TRUE(direct.ok()) << direct.error().message;
  json bare = stored;
  EXPECT_EQ(stored["input"]["angle_unit"], "deg");
  for (const json& w : stored["warnings"]) EXPECT_NE(w["code"], "angle_unit");
  for (const char* extra : {"status", "window_key", "limits_source", "input"}) bare.erase(extra);
  EXPECT_EQ(bare, direct->stored);
  ApiOptions ao;
  ao.admin_token = kAdmin;
  Api api(ao, writer_.get(), &metrics_);
  Request req = MakeRequest("POST", "/api/v1/runs/" + std::to_string(run) + "/fits",
                            json{{"fit", {{"from", r.fit_from}, {"to", r.fit_to}}},
                                 {"eval", {{"from", r.fit_to}, {"to", r.eval_to}}}}
                                .dump());
  req.headers["authorization"] = std::string("Bearer ") + kAdmin;
  const Response manual = api.Call(std::move(req));
  api.Stop();
  ASSERT_EQ(manual.status, 201) << manual.body.substr(0, 400);
  const json mj = json::parse(manual.body);
  for (const char* key : {"model", "drift", "residuals", "verdict"}) {
    EXPECT_EQ(stored[key], mj[key]) << key;
  }

  // Pokes without new data change nothing: still one scheduled result.
  scheduler_->Poke(run);
  WaitIdle();
  EXPECT_EQ(Count("SELECT COUNT(*) FROM fits WHERE trigger = 'schedule'"), 1);
  EXPECT_EQ(Count("SELECT COUNT(*) FROM jobs WHERE state = 'done'"), 1);
}

TEST_F(SchedulerTest, LowCoverageIsInsufficientDataAndLateSamplesReRunTheWindow) {
  Open();
  const std::int64_t run = MakeRun(ShortPlan());
  const core::Series series = Simulate(20);
  // A 3 h hole in the 12 h fit window: coverage 0.75 < 0.9.
  Insert(run, series, 0, 3);
  Insert(run, series, 6, 20);
  WaitIdle();
  auto results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].status, "insufficient_data");
  const std::int64_t first = results[0].fit_id;
  const json j = Stored(first);
  EXPECT_EQ(j["status"], "insufficient_data");
  EXPECT_NEAR(j["fit_window"]["coverage"].get<double>(), 0.75, kCoverageTol);
  EXPECT_NEAR(j["eval_window"]["coverage"].get<double>(), 1.0, kCoverageTol);
  ASSERT_EQ(j["fit_window"]["gaps"].size(), 1u);
  EXPECT_NEAR(j["fit_window"]["gaps"][0]["from"].get<double>(), t0_ + 3 * kH, kGapEdgeTolS);
  EXPECT_NEAR(j["fit_window"]["gaps"][0]["to"].get<double>(), t0_ + 6 * kH, kGapEdgeTolS);
  EXPECT_EQ(metrics_.scheduled_insufficient_data.value(), 1u);
  auto info = Reader()->GetRun(run);
  EXPECT_EQ(RunScheduleJson(*info, results)["stage"], "insufficient_data");

  // The hole arrives late: the result goes stale, the window is re-run.
  Insert(run, series, 3, 6);
  WaitIdle();
  results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].status, "ok");
  EXPECT_FALSE(results[0].stale);
  EXPECT_NE(results[0].fit_id, first);
  auto old = Reader()->GetFit(first);
  EXPECT_FALSE(old->current);
  EXPECT_TRUE(old->stale);
  EXPECT_EQ(Count("SELECT COUNT(*) FROM fits WHERE window_key = 'campaign'"), 2);
  EXPECT_EQ(Count("SELECT COUNT(*) FROM fits WHERE window_key = 'campaign' AND current = 1"), 1);
}

TEST_F(SchedulerTest, AFinishedRunIsEvaluatedWithWhatExists) {
  Open();
  const std::int64_t run = MakeRun(ShortPlan());
  Insert(run, Simulate(20), 0, 15);  // evaluation window 13–19 h only 2 h filled
  WaitIdle();
  EXPECT_TRUE(Results(run).empty());  // active, incomplete: nothing yet
  ASSERT_TRUE(Apply<Status>([run](Store& s) { return s.FinishRun(run); }).ok());
  scheduler_->Poke(run);
  WaitIdle();
  const auto results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].status, "insufficient_data");
  const json j = Stored(results[0].fit_id);
  EXPECT_NEAR(j["eval_window"]["coverage"].get<double>(), 2.0 / 6.0, kCoverageTol);
  const json& gaps = j["eval_window"]["gaps"];
  ASSERT_FALSE(gaps.empty());
  EXPECT_NEAR(gaps.back()["to"].get<double>(), t0_ + 19 * kH,
              kWindowEdgeTolS);  // to the window's end
}

TEST_F(SchedulerTest, AFitErrorIsStoredAsFailedAndNotRetried) {
  Open();
  TestPlan plan;
  plan.warmup_h = 1;
  plan.fit_h = 4;  // < 6 h: window_too_short
  plan.eval_h = 2;
  const std::int64_t run = MakeRun(plan);
  Insert(run, Simulate(8), 0, 8);
  WaitIdle();
  const auto results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].status, "failed");
  EXPECT_EQ(Stored(results[0].fit_id)["error"]["code"], "window_too_short");
  EXPECT_EQ(metrics_.scheduled_fits_failed.value(), 1u);
  scheduler_->Poke(run);
  WaitIdle();
  EXPECT_EQ(Count("SELECT COUNT(*) FROM fits"), 1);
  EXPECT_EQ(Count("SELECT COUNT(*) FROM jobs WHERE state = 'failed'"), 1);
}

// Corrupt stored limits (a run's limits_json, a gyro model's profile) fail
// the window fit the same way on both paths that use it — the scheduler and
// the manual fit route (campaigns/stored_window_fit.h) — never silently
// judged against the defaults.
TEST_F(SchedulerTest, CorruptStoredLimitsFailTheScheduledAndTheManualFitAlike) {
  Open();
  ApiOptions ao;
  ao.admin_token = kAdmin;
  Api api(ao, writer_.get(), &metrics_);
  // The scheduled result of the run's campaign window and the manual fit of
  // the same window: both must fail with one error.
  const auto both = [&](std::int64_t run) {
    const auto results = Results(run);
    EXPECT_EQ(results.size(), 1u);
    if (results.size() != 1u) return std::pair<json, Response>{};
    const WindowResult& r = results[0];
    EXPECT_EQ(r.status, "failed");
    const json scheduled = Stored(r.fit_id);
    Request req = MakeRequest("POST", "/api/v1/runs/" + std::to_string(run) + "/fits",
                              json{{"fit", {{"from", r.fit_from}, {"to", r.fit_to}}},
                                   {"eval", {{"from", r.fit_to}, {"to", r.eval_to}}}}
                                  .dump());
    req.headers["authorization"] = std::string("Bearer ") + kAdmin;
    return std::pair<json, Response>{scheduled, api.Call(std::move(req))};
  };

  // 1. The run's own limits_json is not JSON (Store::CreateRun stores it
  //    verbatim; POST /api/v1/runs would have refused it).
  const std::string bad_run_limits = R"({"residual_std_inner_arcsec": 4.5,)";
  const std::int64_t run = MakeRun(ShortPlan(), bad_run_limits);
  const core::Series series = Simulate(20);
  Insert(run, series, 0, 20);
  WaitIdle();
  auto [scheduled, manual] = both(run);
  EXPECT_EQ(scheduled["status"], "failed");
  EXPECT_EQ(scheduled["error"]["code"], "corrupt_limits");
  const std::string message = scheduled["error"]["message"].get<std::string>();
  EXPECT_NE(message.find("run " + std::to_string(run) + ":"), std::string::npos) << message;
  EXPECT_NE(message.find("limits_json"), std::string::npos) << message;
  EXPECT_NE(message.find(bad_run_limits), std::string::npos) << message;
  EXPECT_TRUE(scheduled.contains("fit_window"));  // coverage was fine: the limits failed it
  EXPECT_FALSE(scheduled.contains("verdict"));
  ASSERT_EQ(manual.status, 422) << manual.body.substr(0, 400);
  const json mj = json::parse(manual.body);
  EXPECT_EQ(mj["error"]["code"], "corrupt_limits");
  EXPECT_EQ(mj["error"]["message"], message);
  EXPECT_EQ(metrics_.scheduled_fits_failed.value(), 1u);
  EXPECT_EQ(metrics_.fits_failed.value(), 1u);

  // 2. The run names no limits, its gyro model's profile row is corrupt.
  ASSERT_TRUE(Apply<Status>([](Store& s) {
                return s.SetProfile("FOG-X", R"({"residual_std_inner_arcsec": 4.5})");
              }).ok());
  {
    auto db = Database::Open(path_);
    ASSERT_TRUE(db.ok()) << db.error().message;
    ASSERT_TRUE(db.value()
                    .Exec("UPDATE acceptance_profiles SET limits_json = "
                          "'{\"residual_std_inner_arcsec\": \"4.5\"}' WHERE model = 'FOG-X'")
                    .ok());
  }
  const std::int64_t run2 = MakeRun(ShortPlan());  // limits "{}": the profile applies
  Insert(run2, series, 0, 20);
  WaitIdle();
  auto [scheduled2, manual2] = both(run2);
  EXPECT_EQ(scheduled2["error"]["code"], "corrupt_limits");
  const std::string message2 = scheduled2["error"]["message"].get<std::string>();
  EXPECT_NE(message2.find("run " + std::to_string(run2) + ":"), std::string::npos) << message2;
  EXPECT_NE(message2.find("profile of its gyro model 'FOG-X'"), std::string::npos) << message2;
  EXPECT_NE(message2.find("must be a number"), std::string::npos) << message2;
  ASSERT_EQ(manual2.status, 422) << manual2.body.substr(0, 400);
  EXPECT_EQ(json::parse(manual2.body)["error"]["message"], message2);
  api.Stop();

  // Nothing was judged against the defaults: no verdict stored anywhere.
  EXPECT_EQ(Count("SELECT COUNT(*) FROM fits WHERE status = 'ok'"), 0);
  EXPECT_EQ(Count("SELECT COUNT(*) FROM fits WHERE trigger = 'manual'"), 0);
}

TEST_F(SchedulerTest, AJobInterruptedByACrashIsReRunAfterRestart) {
  Open();
  const std::int64_t run = MakeRun(ShortPlan());
  Insert(run, Simulate(20), 0, 20);
  WaitIdle();
  auto results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  const WindowResult before = results[0];
  Close();

  // As if the server died mid-job: the result went stale, its re-run was
  // claimed (state running), and nothing was stored.
  auto claim_stale = [&](int attempts) -> std::int64_t {
    auto store = Store::Open(path_);
    EXPECT_TRUE(store.ok());
    EXPECT_TRUE((*store)->db().Exec("UPDATE fits SET stale = 1 WHERE current = 1").ok());
    const json payload = {{"fit_to", before.fit_to}, {"method", "refined"}};
    auto id = (*store)->EnqueueWindowJob(run, "campaign", before.fit_from, before.eval_to,
                                         payload.dump());
    EXPECT_TRUE(id.ok() && id->has_value());
    auto claimed = (*store)->ClaimWindowJob();
    EXPECT_TRUE(claimed.ok() && claimed->has_value());
    EXPECT_TRUE((*store)
                    ->db()
                    .Exec("UPDATE jobs SET attempts = " + std::to_string(attempts) +
                          " WHERE state = 'running'")
                    .ok());
    return **id;
  };
  const std::int64_t job = claim_stale(1);
  Open();  // Start() requeues it
  WaitIdle();
  results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].status, "ok");
  EXPECT_FALSE(results[0].stale);
  EXPECT_NE(results[0].fit_id, before.fit_id);
  EXPECT_FALSE(Reader()->GetFit(before.fit_id)->current);
  auto rec = Reader()->GetJob(job);
  EXPECT_EQ(rec->state, JobState::kDone);
  EXPECT_EQ(rec->attempts, 2);
  EXPECT_EQ(Count("SELECT COUNT(*) FROM fits WHERE window_key = 'campaign' AND current = 1"), 1);
  EXPECT_EQ(Count("SELECT COUNT(*) FROM jobs WHERE state IN ('queued', 'running')"), 0);
  Close();

  // A job that keeps dying: after max_attempts claims the window is stored
  // failed ("attempts_exhausted") instead of being retried forever.
  const std::int64_t doomed = claim_stale(Fast().max_attempts);
  Open();
  WaitIdle();
  results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].status, "failed");
  EXPECT_EQ(Stored(results[0].fit_id)["error"]["code"], "attempts_exhausted");
  EXPECT_EQ(Reader()->GetJob(doomed)->state, JobState::kFailed);
  EXPECT_EQ(Count("SELECT COUNT(*) FROM fits WHERE window_key = 'campaign' AND current = 1"), 1);
}

TEST_F(SchedulerTest, RollingPlansFitEveryCompleteDay) {
  Open();
  TestPlan plan;
  plan.warmup_h = 1;
  plan.fit_h = 12;  // day length
  plan.eval_h = 6;
  plan.rolling = true;
  const std::int64_t run = MakeRun(plan, R"({"residual_std_outer_arcsec": 20})");
  Insert(run, Simulate(38), 0, 38);  // day-1 (1–13, 13–25), day-2 (13–25, 25–37)
  WaitIdle();
  const auto results = Results(run);
  ASSERT_EQ(results.size(), 3u);
  std::vector<std::string> keys;
  for (const WindowResult& r : results) {
    keys.push_back(r.window_key);
    EXPECT_EQ(r.status, "ok") << r.window_key << ": " << Stored(r.fit_id).dump().substr(0, 200);
    EXPECT_EQ(Stored(r.fit_id)["limits_source"], "run");
  }
  EXPECT_EQ(keys, (std::vector<std::string>{"campaign", "day-1", "day-2"}));
  EXPECT_NEAR(results[2].fit_from, t0_ + 13 * kH, kWindowEdgeTolS);
  EXPECT_NEAR(results[2].eval_to, t0_ + 37 * kH, kWindowEdgeTolS);
  // day-1 and campaign share the fit window (1–13 h): the same model.
  EXPECT_EQ(Stored(results[0].fit_id)["model"], Stored(results[1].fit_id)["model"]);
  auto info = Reader()->GetRun(run);
  const json sched = RunScheduleJson(*info, results, scheduler_->DataRate(run));
  EXPECT_EQ(sched["next_window"]["key"], "day-3");
  EXPECT_EQ(sched["stage"], "done");
}

// warmup_h "auto" through the scheduler (campaigns/warmup_auto.h,
// core/METHOD.md §6.3): an exact-kinematics record at 0.1 Hz (encoder noise
// 2″ / 3″) whose inner axis starts 300″ off and settles onto the
// trajectory, D e^{−t/τ} with τ = 1.5 h: the excursion falls below 1″ at
// 1.5 h × ln 300 = 8.6 h. (A step D (1 − e^{−t/τ}) would leave a lasting
// offset of the inner angle, which the kinematics read as Earth rate on the
// outer drift, 15°/h × sin 300″ ≈ 0.02 °/h of b0.) The plan:
// warm-up "auto" at most 12 h, fit 24 h, evaluation 24 h, so the window
// completes at 60 h of data.
constexpr double kTransientArcsec = 300;
constexpr double kTransientTauH = 1.5;
constexpr double kSettledArcsec = 1.0;  // RobustOptions::settled_arcsec
constexpr double kAutoMaxH = 12;
// Drift coefficients within this many standard errors of the truth.
constexpr double kSeTol = 4;
constexpr double kRadPerDeg = 3.14159265358979323846 / 180;

core::ServoOptions TransientServo() {
  core::ServoOptions o;
  o.drift.a0_deg_per_h = 0.01;
  o.drift.b0_deg_per_h = -0.005;
  o.drift.a2_per_h = 2e-5;
  o.drift.b1_per_h = -2e-5;
  return o;
}

core::Series TransientRecord(double t0, double hours) {
  core::SamplingOptions s;
  s.start_unix_s = t0;
  s.days = hours / 24.0;
  s.rate_hz = kRateHz;
  s.noise_x_arcsec = 2;
  s.noise_y_arcsec = 3;
  s.seed = 5;
  auto series = core::SimulateServo(s, TransientServo());
  if (!series.ok()) throw std::runtime_error(series.error().message);
  core::Series out = std::move(series).value();
  for (std::size_t i = 0; i < out.size(); ++i) {
    const double u_h = (out.t_s[i] - t0) / kH;
    out.theta_x_deg[i] += kTransientArcsec * std::exp(-u_h / kTransientTauH) / 3600.0;
  }
  return out;
}

core::Series InRadians(core::Series s) {
  for (double& x : s.theta_x_deg) x *= kRadPerDeg;
  for (double& y : s.theta_y_deg) y *= kRadPerDeg;
  return s;
}

bool HasWarning(const json& stored, const std::string& code) {
  for (const json& w : stored["warnings"]) {
    if (w["code"] == code) return true;
  }
  return false;
}

TEST_F(SchedulerTest, WarmupAutoStartsTheFitWindowOnceTheTransientHasSettled) {
  Open();
  TestPlan plan;
  plan.warmup_h = 0;
  plan.warmup_auto = true;
  plan.warmup_max_h = kAutoMaxH;
  const double hours = kAutoMaxH + plan.fit_h + plan.eval_h;  // 60 h
  const core::Series record = TransientRecord(t0_, hours);
  const std::int64_t run = MakeRun(plan);
  // The same record in radians, declared so.
  const std::int64_t rad_run = MakeRun(plan, "{}", AngleUnit::kRad);
  // A fixed plan with the fit window from the first sample, for contrast.
  TestPlan fixed = plan;
  fixed.warmup_auto = false;
  fixed.warmup_max_h = 0;
  const std::int64_t fixed_run = MakeRun(fixed);
  // A maximum before the settling time: the transient is named.
  TestPlan short_max = plan;
  short_max.warmup_max_h = 3;
  const std::int64_t short_run = MakeRun(short_max);

  // One hour short of the latest evaluation end: not complete yet.
  Insert(run, record, 0, hours - 1);
  WaitIdle();
  EXPECT_TRUE(Results(run).empty());
  auto info = Reader()->GetRun(run);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(RunScheduleJson(*info, {})["stage"], "evaluating");
  Insert(run, record, hours - 1, hours);
  Insert(rad_run, InRadians(record), 0, hours);
  Insert(fixed_run, record, 0, hours);
  Insert(short_run, record, 0, hours);
  WaitIdle();

  const auto results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  const WindowResult& r = results[0];
  ASSERT_EQ(r.status, "ok") << Stored(r.fit_id).dump().substr(0, 400);
  // The fit window starts after the transient: its excursion left at the
  // start is below 2″ (D e^{−W/τ} < 2ε), and at most warmup_max_h.
  const double used_h = (r.fit_from - t0_) / kH;
  std::cout << "warm-up auto: fit window from " << used_h << " h (transient below 1″ at "
            << kTransientTauH * std::log(kTransientArcsec / kSettledArcsec) << " h)\n";
  EXPECT_GT(used_h, kTransientTauH * std::log(kTransientArcsec / (2 * kSettledArcsec)));
  EXPECT_LE(used_h, kAutoMaxH + 1e-9);
  EXPECT_NEAR(r.fit_to - r.fit_from, plan.fit_h * kH, 1e-6);
  EXPECT_NEAR(r.eval_to - r.fit_to, plan.eval_h * kH, 1e-6);
  const json stored = Stored(r.fit_id);
  EXPECT_EQ(stored["options"]["warmup_h"], "auto");
  EXPECT_EQ(stored["options"]["warmup_max_h"], kAutoMaxH);
  EXPECT_NEAR(stored["robustness"]["warmup_used_h"].get<double>(), used_h, 1e-9);
  EXPECT_NEAR(stored["windows"]["fit"]["from"].get<double>(), r.fit_from, 1e-6);
  EXPECT_TRUE(HasWarning(stored, "warmup_auto")) << stored["warnings"].dump();
  EXPECT_FALSE(HasWarning(stored, "warmup_unsettled")) << stored["warnings"].dump();
  EXPECT_EQ(stored["verdict"]["result"], "pass");
  const core::DriftCoefficients truth = TransientServo().drift;
  const std::pair<const char*, double> coefficients[] = {
      {"a0_deg_per_h", truth.a0_deg_per_h}, {"a1_per_h", truth.a1_per_h},
      {"a2_per_h", truth.a2_per_h},         {"b0_deg_per_h", truth.b0_deg_per_h},
      {"b1_per_h", truth.b1_per_h},         {"b2_per_h", truth.b2_per_h}};
  for (const auto& [name, value] : coefficients) {
    const double est = stored["drift"][name].get<double>();
    const double se = stored["drift"][std::string(name) + "_se"].get<double>();
    EXPECT_LT(std::abs(est - value), kSeTol * se) << name << " " << est << " ± " << se;
  }
  // The schedule shows the chosen window and its warm-up.
  info = Reader()->GetRun(run);
  const json schedule = RunScheduleJson(*info, results);
  EXPECT_EQ(schedule["stage"], "done");
  EXPECT_NEAR(schedule["windows"][0]["warmup"]["used_h"].get<double>(), used_h, 1e-9);
  EXPECT_NEAR(schedule["windows"][0]["fit"]["from"].get<double>(), r.fit_from, 1e-6);

  // Without "auto" the transient is in the fit window: named, and it biases
  // the coefficients.
  const auto fixed_results = Results(fixed_run);
  ASSERT_EQ(fixed_results.size(), 1u);
  const json fixed_stored = Stored(fixed_results[0].fit_id);
  EXPECT_TRUE(HasWarning(fixed_stored, "warmup_unsettled")) << fixed_stored["warnings"].dump();
  for (const auto& [name, value] : coefficients) {
    const double se = stored["drift"][std::string(name) + "_se"].get<double>();
    std::cout << name << ": auto " << (stored["drift"][name].get<double>() - value) / se
              << " SE, from the first sample "
              << (fixed_stored["drift"][name].get<double>() - value) / se << " SE\n";
  }
  EXPECT_GT(std::abs(fixed_stored["drift"]["a0_deg_per_h"].get<double>() - truth.a0_deg_per_h),
            kSeTol * stored["drift"]["a0_deg_per_h_se"].get<double>());

  // Not settled within warmup_max_h = 3 h: warmup_unsettled with the
  // settling time, and warmup_auto saying the maximum was reached.
  const auto short_results = Results(short_run);
  ASSERT_EQ(short_results.size(), 1u);
  ASSERT_EQ(short_results[0].status, "ok");
  EXPECT_LE(short_results[0].fit_from - t0_, short_max.warmup_max_h * kH + 1e-6);
  const json short_stored = Stored(short_results[0].fit_id);
  bool unsettled = false;
  for (const json& w : short_stored["warnings"]) {
    if (w["code"] != "warmup_unsettled") continue;
    unsettled = true;
    EXPECT_GT(w["value"].get<double>(), short_max.warmup_max_h) << w.dump();
  }
  EXPECT_TRUE(unsettled) << short_stored["warnings"].dump();
  EXPECT_TRUE(HasWarning(short_stored, "warmup_auto")) << short_stored["warnings"].dump();

  // The radian record declared "rad": converted on ingest, the same window,
  // verdict and coefficients.
  const auto rad_results = Results(rad_run);
  ASSERT_EQ(rad_results.size(), 1u);
  ASSERT_EQ(rad_results[0].status, "ok");
  EXPECT_NEAR(rad_results[0].fit_from, r.fit_from, 1e-6);
  const json rad_stored = Stored(rad_results[0].fit_id);
  EXPECT_EQ(rad_stored["verdict"]["result"], stored["verdict"]["result"]);
  EXPECT_EQ(rad_stored["input"]["angle_unit"], "rad");
  EXPECT_FALSE(HasWarning(rad_stored, "angle_unit"));
  for (const auto& [name, value] : coefficients) {
    const double se = stored["drift"][std::string(name) + "_se"].get<double>();
    EXPECT_NEAR(rad_stored["drift"][name].get<double>(), stored["drift"][name].get<double>(),
                1e-6 * se)
        << name;
  }
}

// A rolling plan under warmup_h "auto": the campaign window chooses the
// warm-up from the transient's settling, and day-1 starts there too.
TEST_F(SchedulerTest, RollingAutoWarmupStartsTheDaysAfterTheTransient) {
  Open();
  TestPlan plan;
  plan.warmup_h = 0;
  plan.warmup_auto = true;
  plan.warmup_max_h = kAutoMaxH;
  plan.rolling = true;                                        // day length = fit_h = 24 h
  const double hours = kAutoMaxH + plan.fit_h + plan.eval_h;  // 60 h
  const std::int64_t run = MakeRun(plan);
  Insert(run, TransientRecord(t0_, hours), 0, hours);
  WaitIdle();
  const auto results = Results(run);
  ASSERT_EQ(results.size(), 2u);  // campaign and day-1 (eval ends before 60 h)
  EXPECT_EQ(results[0].window_key, "campaign");
  EXPECT_EQ(results[1].window_key, "day-1");
  const double used_h = (results[0].fit_from - t0_) / kH;
  std::cout << "rolling warm-up auto: days from " << used_h << " h\n";
  EXPECT_GT(used_h, kTransientTauH * std::log(kTransientArcsec / (2 * kSettledArcsec)));
  EXPECT_LE(used_h, kAutoMaxH + 1e-9);
  EXPECT_NEAR(results[1].fit_from, results[0].fit_from, kWindowEdgeTolS);
  EXPECT_NEAR(results[1].fit_to, results[0].fit_from + plan.fit_h * kH, kWindowEdgeTolS);
  EXPECT_NEAR(results[1].eval_to, results[0].fit_from + 2 * plan.fit_h * kH, kWindowEdgeTolS);
  const json day = Stored(results[1].fit_id);
  EXPECT_EQ(results[1].status, "ok") << day.dump().substr(0, 400);
  EXPECT_FALSE(HasWarning(day, "warmup_unsettled")) << day["warnings"].dump();
  EXPECT_EQ(day["verdict"]["result"], "pass");
  auto info = Reader()->GetRun(run);
  ASSERT_TRUE(info.ok());
  const json sched = RunScheduleJson(*info, results);
  EXPECT_EQ(sched["windows"][1]["key"], "day-1");
  EXPECT_NEAR(sched["windows"][1]["fit"]["from"].get<double>(), results[0].fit_from,
              kWindowEdgeTolS);
  EXPECT_EQ(sched["next_window"]["key"], "day-2");
}

// A run declared in degrees whose samples are radians: stored as sent (they
// pass the ±90° rule), fitted, and named by the angle_unit warning as
// `servodrift fit` names it.
TEST_F(SchedulerTest, RadiansDeclaredAsDegreesGetTheAngleUnitWarning) {
  Open();
  TestPlan plan;
  plan.warmup_h = 12;
  const double hours = plan.warmup_h + plan.fit_h + plan.eval_h;
  const std::int64_t run = MakeRun(plan);
  Insert(run, InRadians(TransientRecord(t0_, hours)), 0, hours);
  WaitIdle();
  const auto results = Results(run);
  ASSERT_EQ(results.size(), 1u);
  ASSERT_EQ(results[0].status, "ok") << Stored(results[0].fit_id).dump().substr(0, 400);
  const json stored = Stored(results[0].fit_id);
  EXPECT_EQ(stored["input"]["angle_unit"], "deg");
  ASSERT_FALSE(stored["warnings"].empty());
  EXPECT_EQ(stored["warnings"][0]["code"], "angle_unit");
  EXPECT_NE(stored["warnings"][0]["message"].get<std::string>().find("\"angle_unit\": \"rad\""),
            std::string::npos);
}

}  // namespace
}  // namespace servodrift::server

namespace servodrift::server {
namespace {

// The early verdict (campaigns/early_verdicts.h): while the evaluation window
// streams, the scheduler predicts the end-of-window residual std; a gyro at
// 2″ / 3″ against a 1″ limit is called (stop recommended) a third into the
// window; the gauge carries it; once the window completes it goes away.
TEST_F(SchedulerTest, EarlyVerdictWhileTheEvaluationWindowStreams) {
  SchedulerOptions o = Fast();
  o.early.refresh = std::chrono::milliseconds(50);
  Open(o);
  const std::int64_t run =
      MakeRun(ShortPlan(), R"({"residual_std_inner_arcsec":1,"residual_std_outer_arcsec":50})");
  const core::Series s = Simulate(19);
  Insert(run, s, 0, 12);  // warm-up and most of the fit window: not evaluating
  WaitIdle();
  EXPECT_FALSE(scheduler_->EarlyVerdict(run).has_value());
  Insert(run, s, 12, 15);  // 2 h of the 6 h evaluation window
  WaitIdle();
  std::optional<json> ev;
  for (int i = 0; i < 1200; ++i) {
    ev = scheduler_->EarlyVerdict(run);
    if (ev && (*ev)["status"] != "pending") break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_TRUE(ev.has_value());
  ASSERT_EQ((*ev)["status"], "ok") << ev->dump();
  EXPECT_NEAR((*ev)["evaluated_fraction"].get<double>(), 2.0 / 6.0, 0.01);
  EXPECT_NEAR((*ev)["inner"]["std_so_far"].get<double>(), 2, kFitStdTolArcsec);
  EXPECT_EQ((*ev)["inner"]["limit"], 1);
  EXPECT_LE((*ev)["inner"]["pi_low"].get<double>(), (*ev)["inner"]["predicted"].get<double>());
  EXPECT_GE((*ev)["inner"]["pi_high"].get<double>(), (*ev)["inner"]["predicted"].get<double>());
  EXPECT_EQ((*ev)["inner"]["p_fail"], 1);
  EXPECT_EQ((*ev)["outer"]["p_fail"], 0);
  EXPECT_EQ((*ev)["p_fail"], 1);
  EXPECT_EQ((*ev)["at_risk"], true);
  EXPECT_EQ((*ev)["stop_recommended"], true);
  EXPECT_EQ((*ev)["stop_probability"], 0.99);
  EXPECT_EQ(metrics_.RunFailProbability(run), 1.0);
  const std::string prom = metrics_.RenderPrometheus();
  EXPECT_NE(prom.find("servodrift_run_fail_probability{run=\"" + std::to_string(run) +
                      "\",gyro=\"G-1\",table=\"T1\"} 1"),
            std::string::npos)
      << prom;

  Insert(run, s, 15, 19);  // the window completes: scheduled fit, stage done
  WaitIdle();
  for (int i = 0; i < 200 && scheduler_->EarlyVerdict(run).has_value(); ++i) {
    scheduler_->Poke(run);
    WaitIdle();
  }
  EXPECT_FALSE(scheduler_->EarlyVerdict(run).has_value());
  EXPECT_FALSE(metrics_.RunFailProbability(run).has_value());
}

}  // namespace
}  // namespace servodrift::server
