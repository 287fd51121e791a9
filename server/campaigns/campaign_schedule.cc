// The campaign schedule as pure functions (see campaigns/campaign_schedule.h).
#include "campaigns/campaign_schedule.h"

#include <algorithm>
#include <cmath>

#include "core/units.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using core::kSecondsPerHour;
using nlohmann::json;

constexpr double kBoundTolS = 1e-6;  // bounds equal within 1 µs (the key resolution)

const WindowResult* Find(const std::vector<WindowResult>& results, const std::string& key) {
  for (const WindowResult& r : results) {
    if (r.window_key == key) return &r;
  }
  return nullptr;
}

double PlanTotalH(const TestPlan& p) { return p.warmup_h + p.fit_h + p.eval_h; }

}  // namespace

std::vector<PlannedWindow> PlanWindows(const RunInfo& run) {
  std::vector<PlannedWindow> out;
  if (!run.first_t || !run.last_t) return out;
  const TestPlan& p = run.plan;
  const double t0 = *run.first_t, last = *run.last_t;
  const bool active = run.status == RunStatus::kActive;
  // Data time has passed t when the next sample is due at or after t: a
  // 3-day record at 1 Hz (last sample at 72 h − 1 s) completes a 72 h plan.
  const double reach = last + run.sample_interval_s;
  const auto reached = [reach](double t) { return reach >= t - kBoundTolS; };

  PlannedWindow c;
  c.key = kCampaignWindowKey;
  c.window.fit_from = t0 + p.warmup_h * kSecondsPerHour;
  c.window.fit_to = c.window.fit_from + p.fit_h * kSecondsPerHour;
  c.window.eval_to = c.window.fit_to + p.eval_h * kSecondsPerHour;
  c.complete = reached(c.window.eval_to) || !active;
  out.push_back(c);

  if (p.rolling && p.fit_h > 0) {
    const double day_s = p.fit_h * kSecondsPerHour;
    const double start = t0 + p.warmup_h * kSecondsPerHour;
    for (int k = 1; k <= kMaxRollingDays; ++k) {
      PlannedWindow d;
      d.key = "day-" + std::to_string(k);
      d.window.fit_from = start + (k - 1) * day_s;
      d.window.fit_to = start + k * day_s;
      d.window.eval_to = start + (k + 1) * day_s;
      d.complete = reached(d.window.eval_to);
      if (!d.complete && !active) break;
      out.push_back(d);
      if (!d.complete) break;  // the next one to complete
    }
  }
  return out;
}

std::vector<PlannedWindow> WindowsToRun(const RunInfo& run,
                                        const std::vector<WindowResult>& results) {
  std::vector<PlannedWindow> out;
  for (PlannedWindow& w : PlanWindows(run)) {
    if (!w.complete) continue;
    const WindowResult* r = Find(results, w.key);
    const bool fresh = r != nullptr && !r->stale &&
                       std::abs(r->fit_from - w.window.fit_from) <= kBoundTolS &&
                       std::abs(r->eval_to - w.window.eval_to) <= kBoundTolS;
    if (!fresh) out.push_back(std::move(w));
  }
  return out;
}

ScheduleStatus ComputeSchedule(const RunInfo& run, const std::vector<WindowResult>& results) {
  ScheduleStatus s;
  const TestPlan& p = run.plan;
  s.plan_total_h = PlanTotalH(p);
  const bool active = run.status == RunStatus::kActive;
  if (run.first_t && run.last_t) {
    s.data_time_h = (*run.last_t + run.sample_interval_s - *run.first_t) / kSecondsPerHour;
  }
  s.fraction = s.plan_total_h > 0 ? std::clamp(s.data_time_h / s.plan_total_h, 0.0, 1.0) : 1.0;

  const std::vector<PlannedWindow> windows = PlanWindows(run);
  if (active) {
    for (const PlannedWindow& w : windows) {
      if (!w.complete && (!s.next_window || w.window.eval_to < s.next_window->window.eval_to)) {
        s.next_window = w;
      }
    }
    if (windows.empty()) {  // no sample yet: the campaign window, not yet placed
      PlannedWindow c;
      c.key = kCampaignWindowKey;
      s.next_window = c;
    }
  }

  if (run.status == RunStatus::kAborted) {
    s.stage = "aborted";
    return s;
  }
  if (windows.empty()) {
    s.stage = active ? "warming_up" : "insufficient_data";
    return s;
  }
  const PlannedWindow& c = windows.front();
  if (c.complete) {
    const WindowResult* r = Find(results, c.key);
    const bool fresh = r != nullptr && !r->stale &&
                       std::abs(r->fit_from - c.window.fit_from) <= kBoundTolS &&
                       std::abs(r->eval_to - c.window.eval_to) <= kBoundTolS;
    if (!fresh) {
      s.stage = "evaluating";
    } else {
      s.stage = r->status == "insufficient_data" ? "insufficient_data" : "done";
    }
    return s;
  }
  if (s.data_time_h < p.warmup_h) {
    s.stage = "warming_up";
  } else if (s.data_time_h < p.warmup_h + p.fit_h) {
    s.stage = "fitting";
  } else {
    s.stage = "evaluating";
  }
  return s;
}

json RunScheduleJson(const RunInfo& run, const std::vector<WindowResult>& results,
                     std::optional<double> data_per_wall_s) {
  const ScheduleStatus s = ComputeSchedule(run, results);
  json next = nullptr;
  if (s.next_window) {
    const PlannedWindow& w = *s.next_window;
    if (run.first_t && run.last_t) {
      const double remaining_s = std::max(0.0, w.window.eval_to - *run.last_t);
      json eta = nullptr;
      if (data_per_wall_s && *data_per_wall_s > 0) eta = Num(remaining_s / *data_per_wall_s);
      next = {{"key", w.key},
              {"completes_at_data_t", Num(w.window.eval_to)},
              {"completes_at_data_h", Num((w.window.eval_to - *run.first_t) / kSecondsPerHour)},
              {"eta_wall_s", eta}};
    } else {
      next = {{"key", w.key},
              {"completes_at_data_t", nullptr},
              {"completes_at_data_h", Num(s.plan_total_h)},
              {"eta_wall_s", nullptr}};
    }
  }
  json windows = json::array();
  for (const PlannedWindow& w : PlanWindows(run)) {
    const WindowResult* r = Find(results, w.key);
    windows.push_back(
        {{"key", w.key},
         {"fit", {{"from", Num(w.window.fit_from)}, {"to", Num(w.window.fit_to)}}},
         {"eval", {{"from", Num(w.window.fit_to)}, {"to", Num(w.window.eval_to)}}},
         {"complete", w.complete},
         {"result",
          r == nullptr ? json(nullptr)
                       : json{{"fit_id", r->fit_id}, {"status", r->status}, {"stale", r->stale}}}});
  }
  return {{"stage", s.stage},
          {"progress",
           {{"data_time_h", Num(s.data_time_h)},
            {"plan_total_h", Num(s.plan_total_h)},
            {"fraction", Num(s.fraction)}}},
          {"next_window", next},
          {"windows", windows}};
}

}  // namespace servodrift::server
