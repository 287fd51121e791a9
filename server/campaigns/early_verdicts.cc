// The early verdict of runs in evaluation (campaigns/early_verdicts.h).
#include "campaigns/early_verdicts.h"

#include <spdlog/spdlog.h>

#include <utility>

#include "campaigns/campaign_schedule.h"
#include "campaigns/stored_window_fit.h"
#include "core/campaign.h"
#include "core/units.h"
#include "metrics/metrics.h"
#include "wire/error_json.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

json AxisJson(const core::EarlyAxis& a) {
  return {{"std_so_far", a.std_so_far},
          {"predicted", a.predicted},
          {"pi_low", a.pi_low},
          {"pi_high", a.pi_high},
          {"p_fail", a.p_fail},
          {"limit", a.limit},
          {"samples", a.n},
          {"expected_samples", a.expected_total}};
}

}  // namespace

json EarlyVerdictToJson(const core::EarlyVerdict& v, const core::EarlyVerdictOptions& options) {
  return {{"status", "ok"},
          {"inner", AxisJson(v.inner)},
          {"outer", AxisJson(v.outer)},
          {"p_fail", v.p_fail},
          {"at_risk", v.at_risk},
          {"stop_recommended", v.stop_recommended},
          {"evaluated_fraction", v.evaluated_fraction},
          {"at", v.at_unix_s},
          {"warn_probability", options.warn_probability},
          {"stop_probability", options.stop_probability},
          {"min_fraction", options.min_fraction}};
}

EarlyVerdicts::EarlyVerdicts(EarlyVerdictServiceOptions options, Metrics* metrics)
    : options_(std::move(options)), metrics_(metrics) {}

void EarlyVerdicts::Observe(const RunInfo& run, const std::vector<WindowResult>& results) {
  if (!enabled()) return;
  bool evaluating = false;
  WindowSpec window;
  if (run.status == RunStatus::kActive && !run.plan.warmup_auto && run.first_t) {
    const ScheduleStatus st = ComputeSchedule(run, results);
    if (st.stage == "evaluating") {
      for (const PlannedWindow& w : PlanWindows(run)) {
        if (w.key == kCampaignWindowKey && !w.complete) {
          evaluating = true;
          window = w.window;
        }
      }
    }
  }
  std::lock_guard lock(mu_);
  auto it = runs_.find(run.id);
  if (!evaluating) {
    if (it != runs_.end()) {
      runs_.erase(it);
      if (metrics_ != nullptr) metrics_->ClearRunFailProbability(run.id);
    }
    return;
  }
  if (it != runs_.end()) {
    const WindowSpec& w = it->second.window;
    if (w.fit_from == window.fit_from && w.fit_to == window.fit_to && w.eval_to == window.eval_to) {
      return;
    }
    runs_.erase(it);  // first_t moved: a new window, a new fit
  }
  Entry e;
  e.window = window;
  e.gyro = run.gyro_serial;
  e.table = run.table_name;
  runs_.emplace(run.id, std::move(e));
}

std::vector<std::int64_t> EarlyVerdicts::Due(Clock::time_point now) const {
  std::vector<std::int64_t> out;
  std::lock_guard lock(mu_);
  for (const auto& [id, e] : runs_) {
    if (e.next <= now && !e.fit_error) out.push_back(id);
  }
  return out;
}

core::Result<EarlyVerdicts::Loaded> EarlyVerdicts::Load(StoreReader& reader,
                                                        std::int64_t run_id) const {
  WindowSpec window;
  bool need_fit = false;
  {
    std::lock_guard lock(mu_);
    auto it = runs_.find(run_id);
    if (it == runs_.end()) return core::Error{core::ErrorCode::kNotFound, "not in evaluation"};
    window = it->second.window;
    need_fit = !it->second.model;
  }
  Loaded out;
  out.window = window;
  auto run = reader.GetRun(run_id);
  if (!run) return run.error();
  out.run = std::move(run).value();
  auto limits = reader.EffectiveLimitsOf(out.run);
  if (!limits) return limits.error();
  out.limits = std::move(limits).value();
  if (need_fit) {
    // The fit's samples and the evaluation ones so far: RunCampaign needs
    // an evaluation window to run.
    auto all = reader.LoadSeries(run_id, TimeRange{window.fit_from, window.eval_to});
    if (!all) return all.error();
    out.fit_samples = std::move(all).value();
    for (std::size_t i = 0; i < out.fit_samples.size(); ++i) {
      const double t = out.fit_samples.t_s[i];
      if (t >= window.fit_to && t < window.eval_to) {
        out.eval_samples.push_back(t, out.fit_samples.theta_x_deg[i],
                                   out.fit_samples.theta_y_deg[i]);
      }
    }
  } else {
    auto eval = reader.LoadSeries(run_id, TimeRange{window.fit_to, window.eval_to});
    if (!eval) return eval.error();
    for (std::size_t i = 0; i < eval->size(); ++i) {
      if (eval->t_s[i] < window.eval_to) {
        out.eval_samples.push_back(eval->t_s[i], eval->theta_x_deg[i], eval->theta_y_deg[i]);
      }
    }
  }
  return out;
}

void EarlyVerdicts::Compute(std::int64_t run_id, Loaded loaded) {
  const auto now = Clock::now();
  auto set_state = [&](auto&& update) {
    std::lock_guard lock(mu_);
    auto it = runs_.find(run_id);
    if (it == runs_.end()) return;  // left evaluation meanwhile
    Entry& e = it->second;
    e.next = now + options_.refresh;
    update(e);
  };
  auto unavailable = [&](const core::Error& err, bool permanent) {
    set_state([&](Entry& e) {
      e.verdict = {{"status", "unavailable"}, {"error", ErrorObject(err)}};
      if (permanent) e.fit_error = err;
    });
    if (metrics_ != nullptr) metrics_->ClearRunFailProbability(run_id);
  };
  core::Result<core::Limits> limits = ParseStoredLimits(loaded.run, loaded.limits);
  if (!limits) return unavailable(limits.error(), false);

  std::optional<core::ModelFit> model;
  std::optional<core::ExactState> exact;
  double exact_step = 120;
  {
    std::lock_guard lock(mu_);
    auto it = runs_.find(run_id);
    if (it == runs_.end()) return;
    model = it->second.model;
    exact = it->second.exact;
    exact_step = it->second.exact_step_s;
  }
  if (!model) {
    if (loaded.fit_samples.empty() || loaded.eval_samples.empty()) {
      return unavailable(
          core::Error{core::ErrorCode::kEmptyWindow, "no samples in the fit or evaluation window"},
          false);
    }
    // As RunWindowFit: windows from the first sample given, warm-up 0.
    core::CampaignOptions copt;
    copt.fit.method = options_.method;
    copt.limits = *limits;
    copt.plan.warmup_h = 0;
    const double first = loaded.fit_samples.t_s.front();
    copt.plan.fit_h = (loaded.window.fit_to - first) / core::kSecondsPerHour;
    copt.plan.eval_h = (loaded.window.eval_to - loaded.window.fit_to) / core::kSecondsPerHour;
    core::Result<core::CampaignResult> fit = core::RunCampaign(loaded.fit_samples, copt);
    if (!fit) return unavailable(fit.error(), true);
    model = fit->model;
    if (fit->verdict_from_exact && fit->exact) {
      exact = fit->exact->state;
      exact_step = fit->exact->step_s;
    }
    set_state([&](Entry& e) {
      e.model = model;
      e.exact = exact;
      e.exact_step_s = exact_step;
    });
  }
  core::EarlyPrediction pred;
  pred.model = &*model;
  pred.exact = exact;
  pred.exact_step_s = exact_step;
  const double interval = loaded.run.sample_interval_s > 0 ? loaded.run.sample_interval_s : 1.0;
  core::Result<core::EarlyVerdict> v =
      core::ComputeEarlyVerdict(pred, loaded.eval_samples, loaded.window.fit_to,
                                loaded.window.eval_to, interval, *limits, options_.verdict);
  if (!v) return unavailable(v.error(), false);
  json j = EarlyVerdictToJson(*v, options_.verdict);
  j["prediction"] = exact ? "exact" : "model";
  set_state([&](Entry& e) { e.verdict = std::move(j); });
  if (metrics_ != nullptr) {
    std::string gyro, table;
    {
      std::lock_guard lock(mu_);
      auto it = runs_.find(run_id);
      if (it == runs_.end()) return;
      gyro = it->second.gyro;
      table = it->second.table;
    }
    metrics_->SetRunFailProbability(run_id, gyro, table, v->p_fail);
  }
}

std::optional<nlohmann::json> EarlyVerdicts::Json(std::int64_t run_id) const {
  std::lock_guard lock(mu_);
  auto it = runs_.find(run_id);
  if (it == runs_.end()) return std::nullopt;
  if (it->second.verdict.is_null()) return json{{"status", "pending"}};
  return it->second.verdict;
}

}  // namespace servodrift::server
