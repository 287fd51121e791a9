// Window selection under warmup_h "auto" (see campaigns/warmup_auto.h).
#include "campaigns/warmup_auto.h"

#include <algorithm>

#include "core/campaign.h"
#include "core/units.h"
#include "reports/decimate.h"
#include "reports/fit_format.h"
#include "reports/report_builder.h"

namespace servodrift::server {

std::int64_t SamplesIn(const core::Series& s, double from, double to) {
  // On the store's µs keys, as CountSamples counts (a sample at a bound
  // counts the same here and in the staleness guard of SaveWindowResult).
  const std::int64_t from_us = TimeKeyUs(from), to_us = TimeKeyUs(to);
  const auto lo = std::partition_point(s.t_s.begin(), s.t_s.end(),
                                       [&](double t) { return TimeKeyUs(t) < from_us; });
  const auto hi =
      std::partition_point(lo, s.t_s.end(), [&](double t) { return TimeKeyUs(t) <= to_us; });
  return static_cast<std::int64_t>(hi - lo);
}

core::Result<WarmupAutoFit> RunWarmupAutoFit(const core::Series& record, const TestPlan& plan,
                                             const core::Limits& limits, core::Method method,
                                             int residual_points) {
  if (!plan.warmup_auto)
    return core::Error{core::ErrorCode::kBadPlan, "the plan's warm-up is not \"auto\""};
  if (record.empty())
    return core::Error{core::ErrorCode::kEmptyWindow, "no samples in the fit window"};
  core::CampaignOptions copt;
  copt.fit.method = method;
  copt.limits = limits;
  // Windows are measured from the first sample (t0): the first fit window
  // starts there and moves on to the settling time (core/METHOD.md §6.3).
  copt.plan.warmup_h = 0;
  copt.plan.warmup_auto = true;
  copt.plan.warmup_max_h = plan.warmup_max_h;
  copt.plan.fit_h = plan.fit_h;
  copt.plan.eval_h = plan.eval_h;
  core::Result<core::CampaignResult> result = core::RunCampaign(record, copt);
  if (!result) return result.error();

  WarmupAutoFit out;
  const double t0 = record.t_s.front();
  out.warmup_used_h = result->robust.warmup_used_h;
  out.window.fit_from = t0 + out.warmup_used_h * core::kSecondsPerHour;
  out.window.fit_to = out.window.fit_from + plan.fit_h * core::kSecondsPerHour;
  out.window.eval_to = out.window.fit_to + plan.eval_h * core::kSecondsPerHour;
  out.samples = SamplesIn(record, out.window.fit_from, out.window.eval_to);
  out.coverage = CheckCoverage(record, out.window, plan.min_coverage);
  if (!out.coverage.sufficient) return out;

  FitOutcome f;
  f.options = copt;
  f.result = CampaignToJson(*result, copt);
  f.stored = f.result;
  const core::Evaluation& ev = result->evaluation;
  Decimated3 res = MinMaxDecimate(ev.t_s, ev.inner_arcsec, ev.outer_arcsec, residual_points);
  f.series = {
      {"residual_series", {{"t", res.t}, {"inner_arcsec", res.a}, {"outer_arcsec", res.b}}}};
  f.series.update(FigureSeries(record, *result));
  out.outcome = std::move(f);
  return out;
}

}  // namespace servodrift::server
