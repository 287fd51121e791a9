// The campaign schedule of a run as pure functions of its RunInfo and its
// stored window results: which windows the plan defines,
// which are complete, which need a (re-)run, and the stage/progress that
// GET /api/v1/runs/{id} shows. No I/O; thread-safe.
//
// Data time: windows are placed from the run's first sample t0 (first_t) in
// sample timestamps, so an accelerated stream goes through the same path as a
// real three-day test. With W, F, E the plan's warm-up, fit and evaluation
// hours:
//   "campaign": fit [t0+W, t0+W+F), eval [t0+W+F, t0+W+F+E)
//   "day-k" (rolling plans, k ≥ 1, day length D = F): fit day k
//       [t0+W+(k−1)D, t0+W+kD), eval day k+1 [t0+W+kD, t0+W+(k+1)D)
// A window is complete when data time has passed its eval end (the next
// sample is due at or after it: last_t + RunInfo::sample_interval_s ≥ end), or — for "campaign"
// only — when the run is finished or aborted (then what exists is evaluated, still
// coverage-checked). Rolling days are only ever evaluated complete.
//
// warmup_h "auto" (campaigns/warmup_auto.h, core/METHOD.md §6.3): the fit
// window of "campaign" starts at the settling time found from the record,
// W* ∈ [0, M] with M = warmup_max_h. It is complete when data time reaches
// t0+M+F+E (the latest its evaluation can end), or when the run is
// finished; its job loads [t0, t0+M+F+E]. Until it has a result the
// schedule shows its earliest placement (W = 0); stage and progress count
// the warm-up as M. A rolling plan with "auto" lays its days from the
// warm-up W* of the "campaign" window's fresh result (day k: fit
// [t0+W*+(k−1)D, t0+W*+kD), eval the next D); no day window is planned
// before that result exists, and a new one (W* moved) moves every day.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "campaigns/window_fit.h"
#include "storage/store.h"

namespace servodrift::server {

// Rolling windows beyond this many days are not enumerated (a runaway stream
// cannot make the planner allocate without bound).
inline constexpr int kMaxRollingDays = 1000;

struct PlannedWindow {
  std::string key;  // "campaign", "day-1", ...
  // Under warmup_h "auto": the earliest placement (fit from t0).
  WindowSpec window;
  bool complete = false;
  // warmup_h "auto": the fit start is chosen from the samples of
  // [window.fit_from, load_to] when the window is fitted.
  bool warmup_auto = false;
  // The end of the samples the window's job loads, and the data time at which
  // the window completes: window.eval_to, or t0+M+F+E under warmup_auto.
  double load_to = 0;
};

// The plan of POST /api/v1/runs ("plan" object) → TestPlan. Keys: warmup_h
// (hours ≥ 0, or "auto" with warmup_max_h: hours > 0), fit_h, eval_h (hours
// ≥ 0), min_coverage (0 … 1), rolling (bool); missing keys
// keep the defaults. Error "invalid_argument" naming the key: a wrong type or
// range, an unknown key, warmup_h neither a number nor "auto", "auto"
// without warmup_max_h, warmup_max_h without "auto".
core::Result<TestPlan> ParseRunPlan(const nlohmann::json& plan);

// The windows of the run's plan: "campaign" (when the run has samples), then
// for a rolling plan every complete day window and, while the run is active,
// the next incomplete one. Empty for a run without samples. `results` (the
// run's current window results) place the days of a rolling "auto" plan;
// the one-argument form plans as if there were none.
std::vector<PlannedWindow> PlanWindows(const RunInfo& run,
                                       const std::vector<WindowResult>& results);
std::vector<PlannedWindow> PlanWindows(const RunInfo& run);

// Complete windows that need a job: no current result, a stale one, or one
// whose bounds differ from the plan's (first_t moved: earlier samples arrived
// late), by more than 1 µs. Under warmup_h "auto" the result's fit window
// must start within [t0, t0+M] and last F, its evaluation window E.
std::vector<PlannedWindow> WindowsToRun(const RunInfo& run,
                                        const std::vector<WindowResult>& results);

struct ScheduleStatus {
  // warming_up: data time < W (or no samples yet, run active)
  // fitting:    W ≤ data time < W+F
  // evaluating: W+F ≤ data time and the "campaign" window is not complete,
  //             or complete but its current result is missing or stale
  // done:       the "campaign" window has a fresh current result ("ok" or
  //             "failed")
  // insufficient_data: its fresh current result is insufficient_data, or the
  //             run ended without any sample
  // aborted:    the run was aborted (its windows are still evaluated)
  std::string stage;
  double data_time_h = 0;   // last_t + sample interval − first_t
  double plan_total_h = 0;  // W + F + E
  double fraction = 0;      // data_time_h / plan_total_h, clamped to [0, 1]
  // The first incomplete window of an active run (nullopt otherwise).
  std::optional<PlannedWindow> next_window;
};

ScheduleStatus ComputeSchedule(const RunInfo& run, const std::vector<WindowResult>& results);

// What GET /api/v1/runs/{id} shows under "schedule":
// {"stage", "progress": {"data_time_h", "plan_total_h", "fraction"},
//  "next_window": null | {"key", "completes_at_data_t" (Unix s of sample
//    time, null before the first sample), "completes_at_data_h" (hours after
//    t0), "eta_wall_s" (null unless `data_per_wall_s` > 0)},
//  "windows": [{"key", "fit": {"from","to"}, "eval": {"from","to"},
//    "complete", "result": null | {"fit_id", "status", "stale"}}]}.
// Under warmup_h "auto" the "campaign" window also has "warmup": {"auto":
// true, "max_h", "used_h": null | hours} and, once fitted, the fit and
// evaluation bounds of its fresh result (used_h = its fit start − t0).
// `data_per_wall_s` is the recent data-time rate of the stream (data seconds
// per wall second, Scheduler::DataRate); eta = remaining data time / rate.
nlohmann::json RunScheduleJson(const RunInfo& run, const std::vector<WindowResult>& results,
                               std::optional<double> data_per_wall_s = std::nullopt);

}  // namespace servodrift::server
