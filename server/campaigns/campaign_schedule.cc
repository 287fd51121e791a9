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

double PlanTotalH(const TestPlan& p) { return p.latest_warmup_h() + p.fit_h + p.eval_h; }

// Whether `r` is a fresh result of window `w`: not stale, and its bounds those
// of the plan (under warmup_h "auto": a fit start in [t0, t0+M], then F and E).
bool Fresh(const RunInfo& run, const PlannedWindow& w, const WindowResult* r) {
  if (r == nullptr || r->stale) return false;
  if (!w.warmup_auto) {
    return std::abs(r->fit_from - w.window.fit_from) <= kBoundTolS &&
           std::abs(r->eval_to - w.window.eval_to) <= kBoundTolS;
  }
  const TestPlan& p = run.plan;
  return r->fit_from >= w.window.fit_from - kBoundTolS &&
         r->fit_from <= w.window.fit_from + p.warmup_max_h * kSecondsPerHour + kBoundTolS &&
         std::abs(r->fit_to - r->fit_from - p.fit_h * kSecondsPerHour) <= kBoundTolS &&
         std::abs(r->eval_to - r->fit_to - p.eval_h * kSecondsPerHour) <= kBoundTolS;
}

}  // namespace

core::Result<TestPlan> ParseRunPlan(const json& p) {
  TestPlan plan;
  const auto bad = [](const std::string& m) {
    return core::Error{core::ErrorCode::kInvalidArgument, m};
  };
  if (!p.is_object()) return bad("plan: expected an object");
  for (auto it = p.begin(); it != p.end(); ++it) {
    const std::string& k = it.key();
    if (k != "warmup_h" && k != "warmup_max_h" && k != "fit_h" && k != "eval_h" &&
        k != "min_coverage" && k != "rolling") {
      return bad("plan: unknown key '" + k +
                 "'; valid: warmup_h, warmup_max_h, fit_h, eval_h, min_coverage, rolling");
    }
  }
  if (auto it = p.find("warmup_h"); it != p.end() && it->is_string()) {
    if (*it != "auto") {
      return bad(R"(plan.warmup_h: expected hours ≥ 0 or "auto", got ")" + it->get<std::string>() +
                 "\"");
    }
    plan.warmup_auto = true;
    plan.warmup_h = 0;
    auto max = p.find("warmup_max_h");
    if (max == p.end()) {
      return bad(
          "plan.warmup_max_h: required with warmup_h \"auto\" (the latest fit-window "
          "start, hours after the first sample)");
    }
    if (!max->is_number() || !(max->get<double>() > 0) || !std::isfinite(max->get<double>())) {
      return bad("plan.warmup_max_h: expected hours > 0");
    }
    plan.warmup_max_h = max->get<double>();
  } else if (p.contains("warmup_max_h")) {
    return bad("plan.warmup_max_h: only with warmup_h \"auto\"");
  }
  for (auto [key, dst] : {std::pair<const char*, double*>{"warmup_h", &plan.warmup_h},
                          {"fit_h", &plan.fit_h},
                          {"eval_h", &plan.eval_h}}) {
    auto it = p.find(key);
    if (it == p.end() || (plan.warmup_auto && dst == &plan.warmup_h)) continue;
    if (!it->is_number() || !(it->get<double>() >= 0) || !std::isfinite(it->get<double>())) {
      return bad(
          std::string("plan.") + key +
          (dst == &plan.warmup_h ? ": expected hours ≥ 0 or \"auto\"" : ": expected hours ≥ 0"));
    }
    *dst = it->get<double>();
  }
  if (auto it = p.find("min_coverage"); it != p.end()) {
    if (!it->is_number() || !(it->get<double>() >= 0 && it->get<double>() <= 1)) {
      return bad("plan.min_coverage: expected 0 … 1");
    }
    plan.min_coverage = it->get<double>();
  }
  if (auto it = p.find("rolling"); it != p.end()) {
    if (!it->is_boolean()) return bad("plan.rolling: expected true or false");
    plan.rolling = it->get<bool>();
  }
  return plan;
}

std::vector<PlannedWindow> PlanWindows(const RunInfo& run) { return PlanWindows(run, {}); }

std::vector<PlannedWindow> PlanWindows(const RunInfo& run,
                                       const std::vector<WindowResult>& results) {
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
  c.warmup_auto = p.warmup_auto;
  c.load_to = p.warmup_auto ? t0 + PlanTotalH(p) * kSecondsPerHour : c.window.eval_to;
  c.complete = reached(c.load_to) || !active;
  out.push_back(c);

  if (p.rolling && p.fit_h > 0) {
    // The days start after the warm-up: the plan's, or under "auto" the
    // settling time the "campaign" window's fresh result chose (in [t0,
    // t0+M]); none is planned before it has one.
    double start = c.window.fit_from;
    if (p.warmup_auto) {
      const WindowResult* r = Find(results, c.key);
      if (!Fresh(run, c, r)) return out;
      start = r->fit_from;
    }
    const double day_s = p.fit_h * kSecondsPerHour;
    for (int k = 1; k <= kMaxRollingDays; ++k) {
      PlannedWindow d;
      d.key = "day-" + std::to_string(k);
      d.window.fit_from = start + (k - 1) * day_s;
      d.window.fit_to = start + k * day_s;
      d.window.eval_to = start + (k + 1) * day_s;
      d.load_to = d.window.eval_to;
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
  for (PlannedWindow& w : PlanWindows(run, results)) {
    if (!w.complete) continue;
    if (!Fresh(run, w, Find(results, w.key))) out.push_back(std::move(w));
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

  const std::vector<PlannedWindow> windows = PlanWindows(run, results);
  if (active) {
    for (const PlannedWindow& w : windows) {
      if (!w.complete && (!s.next_window || w.load_to < s.next_window->load_to)) {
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
    if (!Fresh(run, c, r)) {
      s.stage = "evaluating";
    } else {
      s.stage = r->status == "insufficient_data" ? "insufficient_data" : "done";
    }
    return s;
  }
  if (s.data_time_h < p.latest_warmup_h()) {
    s.stage = "warming_up";
  } else if (s.data_time_h < p.latest_warmup_h() + p.fit_h) {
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
      const double remaining_s = std::max(0.0, w.load_to - *run.last_t);
      json eta = nullptr;
      if (data_per_wall_s && *data_per_wall_s > 0) eta = Num(remaining_s / *data_per_wall_s);
      next = {{"key", w.key},
              {"completes_at_data_t", Num(w.load_to)},
              {"completes_at_data_h", Num((w.load_to - *run.first_t) / kSecondsPerHour)},
              {"eta_wall_s", eta}};
    } else {
      next = {{"key", w.key},
              {"completes_at_data_t", nullptr},
              {"completes_at_data_h", Num(s.plan_total_h)},
              {"eta_wall_s", nullptr}};
    }
  }
  json windows = json::array();
  for (const PlannedWindow& w : PlanWindows(run, results)) {
    const WindowResult* r = Find(results, w.key);
    WindowSpec shown = w.window;
    json warmup;
    if (w.warmup_auto) {
      // The windows the settling time chose, once a fresh result has them.
      json used = nullptr;
      if (Fresh(run, w, r)) {
        shown = WindowSpec{r->fit_from, r->fit_to, r->eval_to};
        used = Num((r->fit_from - w.window.fit_from) / kSecondsPerHour);
      }
      warmup = {{"auto", true}, {"max_h", Num(run.plan.warmup_max_h)}, {"used_h", used}};
    }
    json entry = {
        {"key", w.key},
        {"fit", {{"from", Num(shown.fit_from)}, {"to", Num(shown.fit_to)}}},
        {"eval", {{"from", Num(shown.fit_to)}, {"to", Num(shown.eval_to)}}},
        {"complete", w.complete},
        {"result", r == nullptr
                       ? json(nullptr)
                       : json{{"fit_id", r->fit_id}, {"status", r->status}, {"stale", r->stale}}}};
    if (w.warmup_auto) entry["warmup"] = std::move(warmup);
    windows.push_back(std::move(entry));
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
