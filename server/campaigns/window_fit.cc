// The shared window fit (see campaigns/window_fit.h).
#include "campaigns/window_fit.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "core/units.h"
#include "reports/aging_limits.h"
#include "reports/decimate.h"
#include "reports/fit_format.h"
#include "reports/report_builder.h"

namespace servodrift::server {

using nlohmann::json;

core::Result<core::Limits> ParseLimits(const json& j) {
  core::Limits l;
  if (j.is_null()) return l;
  if (!j.is_object())
    return core::Error{core::ErrorCode::kInvalidArgument, "limits must be an object"};
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (it.key() == "aging") {
      // Aging alarm limits of the gyro history (reports/aging_limits.h):
      // checked here, used by the history, not by a campaign's verdict.
      auto aging = ParseAgingLimits(*it);
      if (!aging) return aging.error();
      continue;
    }
    if (!it->is_number()) {
      return core::Error{core::ErrorCode::kInvalidArgument,
                         "limits." + it.key() + " must be a number"};
    }
    const double v = it->get<double>();
    const std::string& k = it.key();
    if (k == "residual_std_inner_arcsec") {
      l.residual_std_inner_arcsec = v;
    } else if (k == "residual_std_outer_arcsec") {
      l.residual_std_outer_arcsec = v;
    } else if (k == "trend_inner_abs_deg_per_h") {
      l.trend_inner_abs_deg_per_h = v;
    } else if (k == "trend_outer_abs_deg_per_h") {
      l.trend_outer_abs_deg_per_h = v;
    } else if (k == "a0_abs_deg_per_h") {
      l.a0_abs_deg_per_h = v;
    } else if (k == "b0_abs_deg_per_h") {
      l.b0_abs_deg_per_h = v;
    } else {
      return core::Error{core::ErrorCode::kInvalidArgument,
                         "unknown limit '" + k +
                             "'; valid: residual_std_inner_arcsec, residual_std_outer_arcsec, "
                             "trend_inner_abs_deg_per_h, trend_outer_abs_deg_per_h, "
                             "a0_abs_deg_per_h, b0_abs_deg_per_h, aging"};
    }
  }
  return l;
}

core::Result<FitOutcome> RunWindowFit(const core::Series& series, const WindowSpec& window,
                                      const core::Limits& limits, core::Method method,
                                      int residual_points) {
  if (!(window.fit_to > window.fit_from) || !(window.eval_to > window.fit_to)) {
    return core::Error{core::ErrorCode::kBadWindow,
                       "windows must satisfy fit.from < fit.to < eval.to"};
  }
  if (series.empty() || !(series.t_s.front() < window.fit_to)) {
    return core::Error{core::ErrorCode::kEmptyWindow, "no samples in the fit window"};
  }
  FitOutcome out;
  core::CampaignOptions& copt = out.options;
  copt.fit.method = method;
  copt.limits = limits;
  // RunCampaign measures windows from the first sample it is given.
  copt.plan.warmup_h = 0;
  copt.plan.fit_h = (window.fit_to - series.t_s.front()) / core::kSecondsPerHour;
  copt.plan.eval_h = (window.eval_to - window.fit_to) / core::kSecondsPerHour;
  core::Result<core::CampaignResult> result = core::RunCampaign(series, copt);
  if (!result) return result.error();
  out.result = CampaignToJson(*result, copt);
  out.stored = out.result;
  // The residuals the verdict judged: the exact prediction's when it decided
  // (core/METHOD.md §5.4), else the paper-form curve's.
  const core::Evaluation& ev =
      result->verdict_from_exact ? result->exact_evaluation : result->evaluation;
  Decimated3 res = MinMaxDecimate(ev.t_s, ev.inner_arcsec, ev.outer_arcsec, residual_points);
  out.series = {
      {"residual_series", {{"t", res.t}, {"inner_arcsec", res.a}, {"outer_arcsec", res.b}}}};
  // The report figures (raw angles, nominal curve): stored with the fit so a
  // report never reloads samples to draw them.
  out.series.update(FigureSeries(series, *result));
  return out;
}

CoverageCheck CheckCoverage(const core::Series& series, const WindowSpec& window,
                            double min_coverage) {
  CoverageCheck c;
  c.min_coverage = min_coverage;
  const double nominal = core::NominalInterval(series);
  c.fit = core::DescribeWindow(series, window.fit_from, window.fit_to, nominal);
  c.eval = core::DescribeWindow(series, window.fit_to, window.eval_to, nominal);
  if (!(nominal > 0)) {
    // Fewer than two samples: nothing is covered; the whole window is a gap.
    for (core::WindowInfo* w : {&c.fit, &c.eval}) {
      w->coverage = 0;
      w->gaps = {core::Gap{w->from_s, w->to_s}};
      w->longest_gap_s = w->to_s - w->from_s;
    }
  }
  c.sufficient = c.fit.coverage >= min_coverage && c.eval.coverage >= min_coverage;
  return c;
}

json InsufficientDataJson(const CoverageCheck& check) {
  return {{"status", "insufficient_data"},
          {"min_coverage", check.min_coverage},
          {"fit_window", WindowToJson(check.fit)},
          {"eval_window", WindowToJson(check.eval)}};
}

}  // namespace servodrift::server
