// One fit + evaluation over a stored window, shared by the manual fit route
// (POST /api/v1/runs/{id}/fits) and the campaign scheduler through
// campaigns/stored_window_fit.h, so both give identical numbers for the same
// window and samples.
//
// A window is [fit_from, fit_to) ∪ [fit_to, eval_to) in data time (sample
// timestamps, Unix seconds). The caller loads the samples of the closed range
// [fit_from, eval_to] (StoreReader::LoadSeries) and passes them here.
#pragma once

#include <nlohmann/json.hpp>
#include <span>
#include <vector>

#include "core/campaign.h"
#include "core/identification.h"
#include "core/result.h"
#include "core/series.h"
#include "core/window.h"

namespace servodrift::server {

struct WindowSpec {
  double fit_from = 0;  // Unix s
  double fit_to = 0;    // = the evaluation window's start
  double eval_to = 0;
};

struct FitOutcome {
  core::CampaignOptions options;  // as passed to core::RunCampaign
  nlohmann::json result;          // CampaignToJson: what POST …/fits answers
  // What is stored as the fit's result_json (result; callers add their keys).
  nlohmann::json stored;
  // What is stored as its series_json: {"residual_series" (min/max
  // decimated), "raw_series", "nominal_series" (reports/report_builder.h
  // FigureSeries)} — the figures, kept apart from the small result.
  nlohmann::json series;
};

// Runs core::RunCampaign on `series` (the samples of [fit_from, eval_to]) with
// warm-up 0, the fit window starting at the first sample given and ending at
// fit_to, the evaluation window [fit_to, eval_to). The stored residual series
// is min/max decimated to `residual_points` points.
// Errors: "empty_window" (no sample before fit_to), "bad_window" (not
// fit_from < fit_to < eval_to), and those of core::RunCampaign
// ("window_too_short", ...). Pure: thread-safe.
core::Result<FitOutcome> RunWindowFit(const core::Series& series, const WindowSpec& window,
                                      const core::Limits& limits, core::Method method,
                                      int residual_points = 20'000);

// Limits JSON (a run's limits_json, an acceptance profile) → core::Limits;
// keys as core::Limits' members (residual_std_inner_arcsec, ...), and
// "aging", the gyro history's alarm limits (reports/aging_limits.h; checked
// by ParseAgingLimits, not part of core::Limits). null is the defaults.
// Error "invalid_argument" for a non-object, a non-number or an unknown key
// (the message lists the valid ones).
core::Result<core::Limits> ParseLimits(const nlohmann::json& j);

// Coverage of a window's two parts (core::DescribeWindow with the nominal
// interval of the whole loaded series).
struct CoverageCheck {
  core::WindowInfo fit;
  core::WindowInfo eval;
  double min_coverage = 0;
  bool sufficient = false;  // both parts ≥ min_coverage
};
CoverageCheck CheckCoverage(const core::Series& series, const WindowSpec& window,
                            double min_coverage);

// The stored result of a window below minimum coverage:
// {"status": "insufficient_data", "min_coverage", "fit_window": {...},
//  "eval_window": {...}} — each window with coverage, samples and its gaps.
nlohmann::json InsufficientDataJson(const CoverageCheck& check);

}  // namespace servodrift::server
