// The campaign schedule as pure functions (server/campaigns/campaign_schedule.cc): window
// placement in data time, completeness, rolling days, which windows need a
// run, stage / progress / next window.
#include "campaigns/campaign_schedule.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace servodrift::server {
namespace {

constexpr double kT0 = 1.7e9;
constexpr double kH = 3600.0;
constexpr double kTol = 1e-6;
constexpr double kDerivedTol = 1e-9;  // hours and fractions derived from times near kT0
constexpr double kExactTol = 1e-12;   // exact ones: a plan's total hours, a complete fraction
constexpr double kEtaTolS = 1e-6;     // a wall-clock ETA, s

RunInfo MakeRun(double data_h, RunStatus status = RunStatus::kActive, bool rolling = false) {
  RunInfo r;
  r.id = 7;
  r.plan = TestPlan{1, 4, 2};
  r.plan.rolling = rolling;
  r.status = status;
  r.first_t = kT0;
  r.last_t = kT0 + data_h * kH;
  return r;
}

WindowResult ResultFor(const PlannedWindow& w, std::string status = "ok", bool stale = false) {
  WindowResult r;
  r.fit_id = 1;
  r.window_key = w.key;
  r.status = std::move(status);
  r.stale = stale;
  r.fit_from = w.window.fit_from;
  r.fit_to = w.window.fit_to;
  r.eval_to = w.window.eval_to;
  return r;
}

TEST(PlanWindows, CampaignWindowIsPlacedFromTheFirstSample) {
  const auto w = PlanWindows(MakeRun(2));
  ASSERT_EQ(w.size(), 1u);
  EXPECT_EQ(w[0].key, "campaign");
  EXPECT_NEAR(w[0].window.fit_from, kT0 + 1 * kH, kTol);
  EXPECT_NEAR(w[0].window.fit_to, kT0 + 5 * kH, kTol);
  EXPECT_NEAR(w[0].window.eval_to, kT0 + 7 * kH, kTol);
  EXPECT_FALSE(w[0].complete);
  EXPECT_TRUE(PlanWindows(MakeRun(7))[0].complete);  // last_t == eval end
  EXPECT_FALSE(PlanWindows(MakeRun(6.99))[0].complete);
  // A finished or aborted run completes its window with what exists.
  EXPECT_TRUE(PlanWindows(MakeRun(2, RunStatus::kFinished))[0].complete);
  EXPECT_TRUE(PlanWindows(MakeRun(2, RunStatus::kAborted))[0].complete);
  RunInfo empty = MakeRun(0);
  empty.first_t.reset();
  empty.last_t.reset();
  EXPECT_TRUE(PlanWindows(empty).empty());
}

TEST(PlanWindows, RollingModeFitsDayKAndEvaluatesDayKPlusOne) {
  // Day length 4 h after 1 h warm-up; 14 h of data: day-1 (1–5, 5–9) and
  // day-2 (5–9, 9–13) are complete, day-3 (9–13, 13–17) is next.
  const auto w = PlanWindows(MakeRun(14, RunStatus::kActive, true));
  ASSERT_EQ(w.size(), 4u);
  EXPECT_EQ(w[0].key, "campaign");
  EXPECT_TRUE(w[0].complete);
  for (int k = 1; k <= 3; ++k) {
    const PlannedWindow& d = w[static_cast<std::size_t>(k)];
    EXPECT_EQ(d.key, "day-" + std::to_string(k));
    EXPECT_NEAR(d.window.fit_from, kT0 + (1 + 4.0 * (k - 1)) * kH, kTol);
    EXPECT_NEAR(d.window.fit_to, kT0 + (1 + 4.0 * k) * kH, kTol);
    EXPECT_NEAR(d.window.eval_to, kT0 + (1 + 4.0 * (k + 1)) * kH, kTol);
    EXPECT_EQ(d.complete, k < 3);
  }
  // Finished: only complete days remain.
  const auto f = PlanWindows(MakeRun(14, RunStatus::kFinished, true));
  ASSERT_EQ(f.size(), 3u);
  EXPECT_EQ(f.back().key, "day-2");
  // Not rolling: the campaign window only.
  EXPECT_EQ(PlanWindows(MakeRun(14)).size(), 1u);
}

TEST(WindowsToRun, CompleteWindowsWithoutAFreshResult) {
  const RunInfo run = MakeRun(14, RunStatus::kActive, true);
  const auto planned = PlanWindows(run);
  ASSERT_EQ(WindowsToRun(run, {}).size(), 3u);  // campaign, day-1, day-2
  std::vector<WindowResult> results = {ResultFor(planned[0]), ResultFor(planned[1], "failed"),
                                       ResultFor(planned[2], "insufficient_data", true)};
  auto todo = WindowsToRun(run, results);
  ASSERT_EQ(todo.size(), 1u);
  EXPECT_EQ(todo[0].key, "day-2");  // stale
  // Bounds moved (an earlier first sample arrived late): re-run.
  results[2].stale = false;
  results[0].fit_from -= 10;
  todo = WindowsToRun(run, results);
  ASSERT_EQ(todo.size(), 1u);
  EXPECT_EQ(todo[0].key, "campaign");
}

TEST(ComputeSchedule, StagesFollowDataTimeAndResults) {
  EXPECT_EQ(ComputeSchedule(MakeRun(0.5), {}).stage, "warming_up");
  EXPECT_EQ(ComputeSchedule(MakeRun(3), {}).stage, "fitting");
  EXPECT_EQ(ComputeSchedule(MakeRun(6), {}).stage, "evaluating");
  const RunInfo complete = MakeRun(7.5);
  EXPECT_EQ(ComputeSchedule(complete, {}).stage, "evaluating");  // result pending
  const PlannedWindow c = PlanWindows(complete)[0];
  EXPECT_EQ(ComputeSchedule(complete, {ResultFor(c)}).stage, "done");
  EXPECT_EQ(ComputeSchedule(complete, {ResultFor(c, "failed")}).stage, "done");
  EXPECT_EQ(ComputeSchedule(complete, {ResultFor(c, "ok", true)}).stage, "evaluating");
  EXPECT_EQ(ComputeSchedule(complete, {ResultFor(c, "insufficient_data")}).stage,
            "insufficient_data");
  EXPECT_EQ(ComputeSchedule(MakeRun(3, RunStatus::kAborted), {}).stage, "aborted");
  RunInfo none = MakeRun(0, RunStatus::kFinished);
  none.first_t.reset();
  none.last_t.reset();
  EXPECT_EQ(ComputeSchedule(none, {}).stage, "insufficient_data");
  none.status = RunStatus::kActive;
  EXPECT_EQ(ComputeSchedule(none, {}).stage, "warming_up");

  const ScheduleStatus s = ComputeSchedule(MakeRun(3.5), {});
  EXPECT_NEAR(s.data_time_h, 3.5, kDerivedTol);
  EXPECT_NEAR(s.plan_total_h, 7, kExactTol);
  EXPECT_NEAR(s.fraction, 0.5, kDerivedTol);
  ASSERT_TRUE(s.next_window);
  EXPECT_EQ(s.next_window->key, "campaign");
  EXPECT_NEAR(ComputeSchedule(MakeRun(30), {}).fraction, 1.0, kExactTol);
  EXPECT_FALSE(ComputeSchedule(MakeRun(30), {}).next_window);
  EXPECT_FALSE(ComputeSchedule(MakeRun(3, RunStatus::kFinished), {}).next_window);
}

TEST(RunScheduleJson, ShowsProgressNextWindowAndEta) {
  const RunInfo run = MakeRun(14, RunStatus::kActive, true);
  const auto planned = PlanWindows(run);
  const nlohmann::json j = RunScheduleJson(run, {ResultFor(planned[0])}, 3600.0);
  EXPECT_EQ(j["stage"], "done");
  EXPECT_NEAR(j["progress"]["data_time_h"].get<double>(), 14, kDerivedTol);
  EXPECT_NEAR(j["progress"]["fraction"].get<double>(), 1.0, kExactTol);
  // day-3 completes at data hour 17: 3 h of data left at 3600 data s per wall s.
  EXPECT_EQ(j["next_window"]["key"], "day-3");
  EXPECT_NEAR(j["next_window"]["completes_at_data_h"].get<double>(), 17, kDerivedTol);
  EXPECT_NEAR(j["next_window"]["completes_at_data_t"].get<double>(), kT0 + 17 * kH, kTol);
  EXPECT_NEAR(j["next_window"]["eta_wall_s"].get<double>(), 3.0, kEtaTolS);
  ASSERT_EQ(j["windows"].size(), 4u);
  EXPECT_EQ(j["windows"][0]["result"]["status"], "ok");
  EXPECT_TRUE(j["windows"][1]["result"].is_null());
  EXPECT_FALSE(j["windows"][3]["complete"].get<bool>());
  // Without a rate, no ETA.
  EXPECT_TRUE(RunScheduleJson(run, {})["next_window"]["eta_wall_s"].is_null());
}

// warmup_h "auto" (campaigns/warmup_auto.h): warm-up at most 3 h, fit 4 h,
// evaluation 2 h.
RunInfo MakeAutoRun(double data_h, RunStatus status = RunStatus::kActive) {
  RunInfo r = MakeRun(data_h, status);
  r.plan.warmup_h = 0;
  r.plan.warmup_auto = true;
  r.plan.warmup_max_h = 3;
  return r;
}

TEST(ParseRunPlan, TakesNumbersOrAutoWithAMaximum) {
  using nlohmann::json;
  auto fixed = ParseRunPlan(json{{"warmup_h", 2}, {"fit_h", 5}, {"eval_h", 6}});
  ASSERT_TRUE(fixed.ok()) << fixed.error().message;
  EXPECT_FALSE(fixed->warmup_auto);
  EXPECT_EQ(fixed->warmup_h, 2);
  EXPECT_EQ(fixed->fit_h, 5);
  EXPECT_EQ(fixed->eval_h, 6);
  auto defaults = ParseRunPlan(json::object());
  ASSERT_TRUE(defaults.ok());
  EXPECT_EQ(defaults->warmup_h, 24);
  EXPECT_FALSE(defaults->warmup_auto);

  auto automatic = ParseRunPlan(json{{"warmup_h", "auto"}, {"warmup_max_h", 30}, {"fit_h", 24}});
  ASSERT_TRUE(automatic.ok()) << automatic.error().message;
  EXPECT_TRUE(automatic->warmup_auto);
  EXPECT_EQ(automatic->warmup_h, 0);
  EXPECT_EQ(automatic->warmup_max_h, 30);
  EXPECT_EQ(automatic->latest_warmup_h(), 30);
  // What is stored reads back the same.
  const TestPlan back = ParsePlan(PlanJson(*automatic));
  EXPECT_TRUE(back.warmup_auto);
  EXPECT_EQ(back.warmup_h, 0);
  EXPECT_EQ(back.warmup_max_h, 30);
  EXPECT_EQ(json::parse(PlanJson(*automatic))["warmup_h"], "auto");

  const auto error_of = [](const json& p) {
    auto r = ParseRunPlan(p);
    EXPECT_FALSE(r.ok()) << p.dump();
    if (r.ok()) return std::string();
    EXPECT_EQ(r.error().code, core::ErrorCode::kInvalidArgument);
    return r.error().message;
  };
  EXPECT_NE(error_of({{"warmup_h", "automatic"}, {"warmup_max_h", 30}}).find("\"automatic\""),
            std::string::npos);
  EXPECT_NE(error_of({{"warmup_h", "auto"}}).find("warmup_max_h: required"), std::string::npos);
  EXPECT_NE(error_of({{"warmup_h", "auto"}, {"warmup_max_h", -1}}).find("warmup_max_h"),
            std::string::npos);
  EXPECT_NE(error_of({{"warmup_h", "auto"}, {"warmup_max_h", 0}}).find("warmup_max_h"),
            std::string::npos);
  EXPECT_NE(error_of({{"warmup_h", "auto"}, {"warmup_max_h", "36"}}).find("warmup_max_h"),
            std::string::npos);
  EXPECT_NE(error_of({{"warmup_h", 24}, {"warmup_max_h", 36}}).find("only with"),
            std::string::npos);
  EXPECT_NE(error_of({{"warmup_h", -1}}).find("plan.warmup_h"), std::string::npos);
  EXPECT_NE(error_of({{"warmup_h", true}}).find("plan.warmup_h"), std::string::npos);
  EXPECT_NE(error_of({{"fit_h", -2}}).find("plan.fit_h"), std::string::npos);
  EXPECT_NE(error_of({{"min_coverage", 2}}).find("plan.min_coverage"), std::string::npos);
  // Rolling plans take "auto" too (their days start at the chosen warm-up).
  auto rolling_auto =
      ParseRunPlan(json{{"warmup_h", "auto"}, {"warmup_max_h", 3}, {"rolling", true}});
  ASSERT_TRUE(rolling_auto.ok());
  EXPECT_TRUE(rolling_auto->rolling && rolling_auto->warmup_auto);
  EXPECT_NE(error_of({{"warmup", 24}}).find("unknown key 'warmup'"), std::string::npos);
  EXPECT_FALSE(ParseRunPlan(json::array()).ok());
}

TEST(PlanWindows, AutoWarmupCompletesWhenTheLatestEvaluationCanEnd) {
  // Earliest placement: fit 0–4 h, evaluation 4–6 h; the job loads 0–9 h
  // (M + F + E) and the window completes when data time reaches 9 h.
  auto w = PlanWindows(MakeAutoRun(8.9));
  ASSERT_EQ(w.size(), 1u);
  EXPECT_TRUE(w[0].warmup_auto);
  EXPECT_NEAR(w[0].window.fit_from, kT0, kTol);
  EXPECT_NEAR(w[0].window.fit_to, kT0 + 4 * kH, kTol);
  EXPECT_NEAR(w[0].window.eval_to, kT0 + 6 * kH, kTol);
  EXPECT_NEAR(w[0].load_to, kT0 + 9 * kH, kTol);
  EXPECT_FALSE(w[0].complete);
  EXPECT_TRUE(PlanWindows(MakeAutoRun(9))[0].complete);
  EXPECT_TRUE(PlanWindows(MakeAutoRun(5, RunStatus::kFinished))[0].complete);
  // A fixed plan loads its window only.
  EXPECT_NEAR(PlanWindows(MakeRun(2))[0].load_to, kT0 + 7 * kH, kTol);

  // Stage and progress count the warm-up as its maximum.
  EXPECT_EQ(ComputeSchedule(MakeAutoRun(2.5), {}).stage, "warming_up");
  EXPECT_EQ(ComputeSchedule(MakeAutoRun(3.5), {}).stage, "fitting");
  EXPECT_EQ(ComputeSchedule(MakeAutoRun(7.5), {}).stage, "evaluating");
  EXPECT_NEAR(ComputeSchedule(MakeAutoRun(4.5), {}).plan_total_h, 9, 1e-12);
  const nlohmann::json j = RunScheduleJson(MakeAutoRun(4.5), {});
  EXPECT_NEAR(j["next_window"]["completes_at_data_h"].get<double>(), 9, 1e-9);
  EXPECT_EQ(j["windows"][0]["warmup"]["auto"], true);
  EXPECT_EQ(j["windows"][0]["warmup"]["max_h"], 3);
  EXPECT_TRUE(j["windows"][0]["warmup"]["used_h"].is_null());
}

TEST(WindowsToRun, AnAutoWarmupResultIsFreshWhereverTheSettlingPutIt) {
  const RunInfo run = MakeAutoRun(12);
  const PlannedWindow c = PlanWindows(run)[0];
  ASSERT_EQ(WindowsToRun(run, {}).size(), 1u);
  // The settling time chose a fit window from 2.5 h: 2.5–6.5 h, 6.5–8.5 h.
  WindowResult r = ResultFor(c);
  r.fit_from = kT0 + 2.5 * kH;
  r.fit_to = kT0 + 6.5 * kH;
  r.eval_to = kT0 + 8.5 * kH;
  EXPECT_TRUE(WindowsToRun(run, {r}).empty());
  EXPECT_EQ(ComputeSchedule(run, {r}).stage, "done");
  const nlohmann::json j = RunScheduleJson(run, {r});
  EXPECT_NEAR(j["windows"][0]["warmup"]["used_h"].get<double>(), 2.5, 1e-9);
  EXPECT_NEAR(j["windows"][0]["fit"]["from"].get<double>(), r.fit_from, kTol);
  EXPECT_NEAR(j["windows"][0]["eval"]["to"].get<double>(), r.eval_to, kTol);
  // The earliest placement (a failed fit is stored there) is fresh too.
  EXPECT_TRUE(WindowsToRun(run, {ResultFor(c, "failed")}).empty());
  // Stale, a start past the maximum or before the first sample, or windows
  // of other lengths: re-run.
  WindowResult stale = r;
  stale.stale = true;
  EXPECT_EQ(WindowsToRun(run, {stale}).size(), 1u);
  WindowResult late = r;
  late.fit_from += 1 * kH;  // 3.5 h > 3 h
  late.fit_to += 1 * kH;
  late.eval_to += 1 * kH;
  EXPECT_EQ(WindowsToRun(run, {late}).size(), 1u);
  WindowResult early = r;
  early.fit_from = kT0 - 60;
  early.fit_to = early.fit_from + 4 * kH;
  early.eval_to = early.fit_to + 2 * kH;
  EXPECT_EQ(WindowsToRun(run, {early}).size(), 1u);
  WindowResult longer = r;
  longer.eval_to += 60;
  EXPECT_EQ(WindowsToRun(run, {longer}).size(), 1u);
}

// A rolling plan under warmup_h "auto": its days start at the warm-up the
// "campaign" window's fresh result chose, and none is planned before it.
TEST(PlanWindows, RollingAutoDaysStartAtTheChosenWarmup) {
  RunInfo run = MakeAutoRun(12);  // W* ∈ [0, 3] h, F = D = 4 h, E = 2 h
  run.plan.rolling = true;
  // No result yet: the campaign window alone (complete at 9 h).
  ASSERT_EQ(PlanWindows(run, {}).size(), 1u);
  ASSERT_EQ(WindowsToRun(run, {}).size(), 1u);
  EXPECT_EQ(ComputeSchedule(run, {}).stage, "evaluating");
  const PlannedWindow c = PlanWindows(run)[0];
  WindowResult r = ResultFor(c);
  r.fit_from = kT0 + 2.5 * kH;
  r.fit_to = kT0 + 6.5 * kH;
  r.eval_to = kT0 + 8.5 * kH;
  // Days from 2.5 h: day-1 fit 2.5–6.5 h, eval 6.5–10.5 h (complete at 12 h
  // of data); day-2 eval to 14.5 h, the next to complete.
  const auto w = PlanWindows(run, {r});
  ASSERT_EQ(w.size(), 3u);
  EXPECT_EQ(w[1].key, "day-1");
  EXPECT_NEAR(w[1].window.fit_from, kT0 + 2.5 * kH, kTol);
  EXPECT_NEAR(w[1].window.fit_to, kT0 + 6.5 * kH, kTol);
  EXPECT_NEAR(w[1].window.eval_to, kT0 + 10.5 * kH, kTol);
  EXPECT_TRUE(w[1].complete);
  EXPECT_FALSE(w[1].warmup_auto);  // a fixed window once placed
  EXPECT_EQ(w[2].key, "day-2");
  EXPECT_NEAR(w[2].window.fit_from, kT0 + 6.5 * kH, kTol);
  EXPECT_FALSE(w[2].complete);
  const auto todo = WindowsToRun(run, {r});
  ASSERT_EQ(todo.size(), 1u);
  EXPECT_EQ(todo[0].key, "day-1");
  const nlohmann::json j = RunScheduleJson(run, {r});
  EXPECT_EQ(j["windows"].size(), 3u);
  EXPECT_EQ(j["next_window"]["key"], "day-2");
  // A day fitted from the chosen warm-up is fresh; one fitted before the
  // campaign moved (a new W*) is re-run from the new start.
  WindowResult day = ResultFor(w[1]);
  EXPECT_TRUE(WindowsToRun(run, {r, day}).empty());
  WindowResult moved = r;
  moved.fit_from += 0.5 * kH;
  moved.fit_to += 0.5 * kH;
  moved.eval_to += 0.5 * kH;
  const auto again = WindowsToRun(run, {moved, day});
  ASSERT_EQ(again.size(), 1u);
  EXPECT_EQ(again[0].key, "day-1");
  EXPECT_NEAR(again[0].window.fit_from, kT0 + 3 * kH, kTol);
  // A stale campaign result places no day.
  WindowResult stale = r;
  stale.stale = true;
  EXPECT_EQ(PlanWindows(run, {stale}).size(), 1u);
  // At the cap (the transient never settled): the days start at t0 + M.
  WindowResult capped = r;
  capped.fit_from = kT0 + 3 * kH;
  capped.fit_to = capped.fit_from + 4 * kH;
  capped.eval_to = capped.fit_to + 2 * kH;
  EXPECT_NEAR(PlanWindows(run, {capped})[1].window.fit_from, kT0 + 3 * kH, kTol);
}

}  // namespace
}  // namespace servodrift::server
