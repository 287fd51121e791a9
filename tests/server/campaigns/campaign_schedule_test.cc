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

}  // namespace
}  // namespace servodrift::server
