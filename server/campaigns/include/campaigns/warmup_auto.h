// Window selection of a plan with warmup_h "auto" (core/METHOD.md §6.3): the
// "campaign" window's fit part starts once the warm-up transient has
// settled, as found from the record, at most warmup_max_h after the run's
// first sample; the evaluation window follows it as the plan defines it
// (fit_h, then eval_h). Used by the scheduler for the "campaign" window of
// such a plan; its placement in the schedule is in campaigns/campaign_schedule.h.
#pragma once

#include <cstdint>
#include <optional>

#include "campaigns/window_fit.h"
#include "core/acceptance.h"
#include "core/identification.h"
#include "core/result.h"
#include "core/series.h"
#include "storage/store.h"

namespace servodrift::server {

struct WarmupAutoFit {
  WindowSpec window;                  // the windows chosen (Unix s)
  double warmup_used_h = 0;           // fit-window start, hours after the first sample
  std::int64_t samples = 0;           // of the record in [window.fit_from, window.eval_to]
  CoverageCheck coverage;             // of `window`, against plan.min_coverage
  std::optional<FitOutcome> outcome;  // absent when `coverage` is insufficient
};

// `record`: the run's samples from its first sample t0 up to the end of the
// search range, t0 + (warmup_max_h + fit_h + eval_h) h. Runs
// core::RunCampaign with Plan::warmup_auto from warm-up 0, at most
// plan.warmup_max_h (refits from the settling time in half hours, ≤ 4
// rounds), then checks the chosen windows' coverage. The outcome is that of
// RunWindowFit in form — result JSON with "options" {"warmup_h": "auto",
// "warmup_max_h"}, "robustness.warmup_used_h" and "robustness.transient"
// (each axis's "settled_at"), the warnings "warmup_auto" (what was done) and
// "warmup_unsettled" (no settling within warmup_max_h) — and series.
// Errors: "bad_plan" (plan without warmup_auto), "empty_window", and those
// of core::RunCampaign. Pure: thread-safe.
// Samples of `s` with from ≤ t ≤ to on µs keys (TimeKeyUs): a closed range,
// as StoreReader::LoadSeries and CountSamples take it.
std::int64_t SamplesIn(const core::Series& s, double from, double to);

core::Result<WarmupAutoFit> RunWarmupAutoFit(const core::Series& record, const TestPlan& plan,
                                             const core::Limits& limits, core::Method method,
                                             int residual_points = 20'000);

}  // namespace servodrift::server
