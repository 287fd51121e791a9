// The stored fit JSON (reports/fit_format.h CampaignToJson plus the figure
// series) as the report builder reads it: parsed once into a typed struct, so
// a renamed or retyped key is an error naming the field instead of a report
// cell that blanks silently.
//
// Required (every fit CampaignToJson writes has them): "method", the
// verdict's "result", and the residuals' mean_arcsec and std_arcsec per axis
// (the summary table's and Table 1's columns). Everything else is optional
// (a fit stored by an older version may lack warnings, figures, windows or a
// block of quantities). A number may be null (the format writes non-finite
// numbers as null).
//
// A missing required field, or any field the report shows holding the wrong
// type, is an error (`error`, code bad_stored_fit, naming every such field
// by its JSON path); the field is then nullopt / null, which the report shows
// as "—", and the fields that did parse are kept.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "core/result.h"

namespace servodrift::server {

struct StoredFit {
  // A value and its standard error, as written by fit_format ("x", "x_se").
  struct Estimate {
    std::optional<double> value, se;
  };
  // windows.fit / windows.eval (fit_format WindowToJson).
  struct Window {
    std::optional<double> from, to, samples, coverage, nominal_interval_s, gap_count, longest_gap_s;
  };

  std::optional<std::string> method;  // "refined" | "paper" | ...
  // "pass" | "marginal" | "fail"; any other string is "unknown".
  std::optional<std::string> verdict;
  std::optional<Window> fit_window, eval_window;

  // The quantities a report compares across campaigns.
  Estimate residual_mean_inner_arcsec, residual_std_inner_arcsec;               // residuals.inner
  Estimate residual_mean_outer_arcsec, residual_std_outer_arcsec;               // residuals.outer
  Estimate a0_deg_per_h, a1_per_h, a2_per_h, b0_deg_per_h, b1_per_h, b2_per_h;  // drift
  Estimate alpha1_deg_per_h, beta1_deg_per_h, omega_d_over_sidereal;            // model
  // robustness.warmup_used_h: where a warmup_h "auto" plan started the fit
  // window, hours after the first sample.
  std::optional<double> warmup_used_h;

  // Blocks the report copies as stored (null when absent): the residuals'
  // Table-1 objects, model, drift, diagnostics, verdict limits / checks /
  // reasons, warnings, options, software, allan and the figure series.
  nlohmann::json residuals_inner, residuals_outer, model, drift, diagnostics;
  nlohmann::json verdict_limits, verdict_checks, verdict_reasons, warnings, options, software,
      allan, raw_series, nominal_series, residual_series;

  // Set when the text is not a JSON object, or a required field is missing,
  // or a field has the wrong type (see above).
  std::optional<core::Error> error;
};

// Parses a stored fit JSON text. Never throws.
StoredFit ParseStoredFit(std::string_view text);

}  // namespace servodrift::server
