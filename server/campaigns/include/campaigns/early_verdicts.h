// The early verdict of runs in their evaluation stage (core/early_verdict.h,
// core/METHOD.md §10), kept by the scheduler (campaigns/scheduler.h).
//
// While a run's "campaign" window is evaluating (ComputeSchedule stage
// "evaluating", run active, a plan without warmup_h "auto"), the scheduler's
// early thread refreshes its verdict at most every `refresh`:
//  1. once per window: the fit of the fit window as the scheduled fit does
//     it (core::RunCampaign on [fit_from, the samples so far], the
//     prediction the verdict would judge — exact or paper-form, §5.3); the
//     fitted model is kept in memory, not stored;
//  2. each refresh: the evaluation samples so far (StoreReader::LoadSeries)
//     and core::ComputeEarlyVerdict against the run's limits. Cost: one load
//     of the evaluation samples and O(samples) arithmetic (measured in
//     tests/bench/early_verdict_bench.cc).
// The result is GET /api/v1/runs/{id}'s schedule.early_verdict and the
// Prometheus gauge servodrift_run_fail_probability{run,gyro,table}; both go
// away when the run leaves evaluation. Thread-safe.
#pragma once

#include <chrono>
#include <cstdint>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "campaigns/window_fit.h"
#include "core/early_verdict.h"
#include "core/identification.h"
#include "storage/store.h"

namespace servodrift::server {

struct Metrics;

struct EarlyVerdictServiceOptions {
  // At most one refresh of a run per `refresh`; 0 disables the early verdict.
  std::chrono::milliseconds refresh{30'000};
  core::EarlyVerdictOptions verdict;
  core::Method method = core::Method::kRefined;
};

// core::EarlyVerdict as schedule.early_verdict: {"inner"|"outer": {
// "std_so_far", "predicted", "pi_low", "pi_high", "p_fail", "limit",
// "samples", "expected_samples"}, "p_fail", "at_risk", "stop_recommended",
// "evaluated_fraction", "at" (Unix s of the last sample judged),
// "warn_probability", "stop_probability", "min_fraction"}; arcsec.
nlohmann::json EarlyVerdictToJson(const core::EarlyVerdict& v,
                                  const core::EarlyVerdictOptions& options);

class EarlyVerdicts {
 public:
  using Clock = std::chrono::steady_clock;
  EarlyVerdicts(EarlyVerdictServiceOptions options, Metrics* metrics);

  bool enabled() const { return options_.refresh.count() > 0; }

  // From the planner, for every run it reads: starts tracking a run in
  // evaluation, forgets one that left it (and clears its gauge).
  void Observe(const RunInfo& run, const std::vector<WindowResult>& results);

  // Runs whose refresh is due at `now`.
  std::vector<std::int64_t> Due(Clock::time_point now) const;

  // What a refresh reads (on a reader: Load) and computes (Compute, pure,
  // outside the read).
  struct Loaded {
    RunInfo run;
    EffectiveLimits limits;
    WindowSpec window;
    core::Series fit_samples;  // empty when the fit is cached
    core::Series eval_samples;
  };
  // Errors: "not_found" (not tracked or gone), the store's.
  core::Result<Loaded> Load(StoreReader& reader, std::int64_t run_id) const;
  void Compute(std::int64_t run_id, Loaded loaded);

  // schedule.early_verdict of a tracked run: the verdict, or {"status":
  // "pending"} before the first, or {"status": "unavailable", "error"}.
  // nullopt when the run is not in evaluation.
  std::optional<nlohmann::json> Json(std::int64_t run_id) const;

 private:
  struct Entry {
    WindowSpec window;
    std::string gyro, table;
    Clock::time_point next{};
    std::optional<core::ModelFit> model;
    std::optional<core::ExactState> exact;
    double exact_step_s = 120;
    std::optional<core::Error> fit_error;  // the fit failed: not retried
    nlohmann::json verdict;                // null before the first refresh
  };
  EarlyVerdictServiceOptions options_;
  Metrics* metrics_;
  mutable std::mutex mu_;
  std::map<std::int64_t, Entry> runs_;
};

}  // namespace servodrift::server
