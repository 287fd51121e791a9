// The window fit of a stored run: the one use case behind both the manual fit
// route (POST /api/v1/runs/{id}/fits, api/api.h) and the scheduler's workers
// (campaigns/scheduler.h), so the two load, judge and fit a window the same
// way (server/ARCHITECTURE.md, "The life of one sample", step 6):
//   1. LoadStoredWindow, on a reader: the run, the limits it is judged
//      against (StoreReader::EffectiveLimitsOf) and the window's samples.
//   2. FitStoredWindow, pure: the coverage check when asked for, the stored
//      limits parsed (ParseStoredLimits: a limits_json that does not parse
//      fails the fit with "corrupt_limits" — never the defaults), then
//      RunWindowFit (campaigns/window_fit.h) — or, for a plan with warmup_h
//      "auto", RunWarmupAutoFit (campaigns/warmup_auto.h), which chooses the
//      window — and the declared angle unit checked (campaigns/angle_unit.h).
// Storing the outcome stays with the caller: a manual fit (Store::SaveFit) or
// a window's current result (Store::SaveWindowResult).
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "campaigns/window_fit.h"
#include "core/identification.h"
#include "core/result.h"
#include "core/series.h"
#include "storage/store.h"

namespace servodrift::server {

// What a window fit reads from the store.
struct StoredWindow {
  RunInfo run;
  EffectiveLimits limits;  // as stored: parsed by FitStoredWindow
  WindowSpec window;
  core::Series series;  // the samples of [fit_from, eval_to] (StoreReader::LoadSeries)
};

// The window to fit, given the run: the manual fit completes its request from
// the run's plan and first sample, the scheduler returns its job's window. An
// error is returned by LoadStoredWindow as it is (bad_window, empty_window).
using WindowOfRun = std::function<core::Result<WindowSpec>(const RunInfo&)>;

// Reads run `run_id`, its effective limits and the samples of
// window_of(run). Errors: "not_found" (no such run), window_of's, sqlite_*:
// the load failed, nothing was judged. Not thread-safe on `reader`.
core::Result<StoredWindow> LoadStoredWindow(StoreReader& reader, std::int64_t run_id,
                                            const WindowOfRun& window_of);

// A run's stored limits parsed (ParseLimits of limits.limits_json). Error
// "corrupt_limits" when they do not parse, naming the run, where the limits
// come from (its own limits_json or its gyro model's profile) and the stored
// text (at most 200 bytes of it).
core::Result<core::Limits> ParseStoredLimits(const RunInfo& run, const EffectiveLimits& limits);

struct StoredWindowFitOptions {
  core::Method method = core::Method::kRefined;
  int residual_points = 20'000;  // RunWindowFit's
  // When set, a window whose fit or evaluation part is covered below it
  // (CheckCoverage) is "insufficient_data" and not fitted: the scheduler
  // passes the run's plan min_coverage; the manual fit fits what it is given.
  std::optional<double> min_coverage;
  // The window's fit part starts once the warm-up transient settled
  // (RunWarmupAutoFit: the run's plan has warmup_auto, the loaded series is
  // its search range from the first sample). The scheduler sets it for the
  // "campaign" window of such a plan.
  bool warmup_auto = false;
};

// The outcome of FitStoredWindow.
struct StoredWindowFit {
  std::string status;                     // "ok", "insufficient_data" or "failed"
  std::optional<CoverageCheck> coverage;  // when min_coverage was given
  std::optional<core::Error> error;       // "failed": corrupt_limits, RunWindowFit's errors
  std::optional<FitOutcome> outcome;      // "ok"
  std::string limits_source;              // EffectiveLimits::source
  WindowSpec window;         // the windows fitted: the loaded ones, or those warmup_auto chose
  std::int64_t samples = 0;  // of the series within `window`
};

// Checks coverage (when asked), parses the limits (ParseStoredLimits), and
// fits (RunWindowFit). Failures are outcomes ("failed" with the error), not
// errors. Pure: thread-safe.
StoredWindowFit FitStoredWindow(const StoredWindow& window, const StoredWindowFitOptions& options);

}  // namespace servodrift::server
