// Acceptance reports: the report JSON built from stored fits and
// its self-contained, printable HTML page with inline SVG figures.
//
// Everything here is a pure function: no I/O, no clock, no database. The
// scheduler, the store and the HTTP routes feed it stored records; the same
// inputs give a byte-identical report (BuildReport(...).dump()).
//
// Data flow:
//  1. Whoever runs a fit, while the record and the CampaignResult are in
//     memory, merges FigureSeries(record, result) into the fit JSON
//     (CampaignToJson) next to "residual_series", and stores it as
//     FitRecord::result_json. A stored fit then holds everything a figure
//     needs.
//  2. BuildReport turns fits (with their run and the gyro's earlier fits)
//     into the report JSON, stored and served as GET /api/v1/reports/{id}.
//  3. RenderReportHtml turns that JSON into GET /api/v1/reports/{id}.html.
//
// Units as everywhere: time in Unix seconds UTC (the HTML prints them in the
// report's recorded zone, reports/time_zone.h), angles in degrees, residuals
// in arcseconds, rates in °/h.
#pragma once

#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/campaign.h"
#include "core/series.h"
#include "reports/aging_limits.h"
#include "reports/decimate.h"
#include "storage/signoffs.h"
#include "storage/store.h"

namespace servodrift::server {

// ---------------------------------------------------------------------------
// Figure data of a fit

// The figure series of one campaign, to merge into the stored fit JSON:
//   "raw_series":     {"t": [...], "theta_x": [...], "theta_y": [...]}
//       the record's samples in the fit and evaluation windows (days 2–3),
//       MinMaxDecimate'd to ≤ max_points; t Unix s, angles degrees;
//   "nominal_series": {"t": [...], "theta_x": [...], "theta_y": [...], "curve"}
//       the curve the verdict judged at max(2, max_points) evenly spaced
//       times from the first to the last raw sample (the window bounds when
//       the windows hold no sample): the exact trajectory
//       (core::IntegrateExact, "curve": "exact") when r.verdict_from_exact,
//       else core::EvaluateModel(r.model, t) ("curve": "paper_form").
// Precondition: `record` is the series `r` was computed from (the windows'
// indices point into it). Non-finite numbers become null.
nlohmann::json FigureSeries(const core::Series& record, const core::CampaignResult& r,
                            int max_points = 2000);

// ---------------------------------------------------------------------------
// The report JSON

// One campaign of a report: a fit and the context to judge it.
struct ReportCampaign {
  RunInfo run;                     // the run the fit belongs to
  FitRecord fit;                   // result_json: the fit JSON + figure series
  std::vector<FitRecord> history;  // the gyro's earlier campaign fits (other runs), oldest first
  std::string samples_sha256;      // hash of the samples the fit used (hex)
  // The run's current QA sign-off (storage/signoffs.h) when the report was
  // made, if any; it may name another fit of the run than `fit`.
  std::optional<SignoffRecord> signoff;
  // The aging alarm limits of the gyro model's acceptance profile
  // (reports/aging_limits.h), by history_stats quantity; empty: none.
  AgingLimitsByKey aging_limits;
};

struct ReportMeta {
  std::string software_version;  // of the program building the report
  double generated_at = 0;       // Unix s; an input, so reports are reproducible
  double since = 0, until = 0;   // Unix s: evaluations completed in [since, until)
  std::string kind;              // "nightly" | "on_demand" | "run"
  // since is the first covered result's time, no bound asked for: the JSON
  // says meta.since_from "first_campaign" and the HTML "from the first
  // campaign (DATE)".
  bool since_open = false;
  // Cap on the points of each figure series copied into the report
  // (re-decimated with MinMaxDecimate when a stored series is longer).
  int figure_points = 2000;
  // The IANA zone the HTML prints its times in (reports/time_zone.h), an
  // input recorded as meta.timezone: the page is rendered from the JSON, so
  // a rebuild uses the recorded zone, never the service's setting of the day.
  std::string timezone = "UTC";
};

// The report JSON (contract; every number finite or null):
//   "format": "servodrift-report/1"
//   "meta": {kind, software_version, generated_at, since, until, figure_points,
//     timezone, since_from: "first_campaign" (only when ReportMeta::since_open)}
//   "summary": {campaigns, gyros, pass, marginal, fail, unknown}
//   "campaigns": [ ... ] sorted by (gyro serial, eval window end, run id, fit id),
//     so the input order does not matter; each:
//     serial, gyro_model, table {id, name, latitude_deg},
//     run {id, status, plan, created_at, finished_at, samples, coverage},
//     fit {id, method, trigger, created_at, stale},
//     windows {fit, eval}: {from, to, samples, coverage, nominal_interval_s,
//       gap_count, longest_gap_s},
//     residuals {inner, outer}: Table 1 — mean_arcsec, std_arcsec, CI, n …,
//     model, drift, diagnostics: copied from the fit JSON (values with _se),
//     verdict {result, limits, checks}: copied (result "unknown" if absent),
//     method, options, software (the fit's), samples_sha256,
//     signoff: null, or the run's current QA sign-off {id, fit_id, decision,
//       reason, actor, role, verdict, at, this_fit: fit_id == fit.id},
//     allan {inner, outer, residual_inner, residual_outer} (copied),
//     history: [{fit_id, run_id, eval_to, method, verdict, <quantities>}],
//     change: null without history, else
//       {"vs_previous": {fit_id, run_id, eval_to, method,
//                        values: {q: {current, previous, delta, z}}},
//        "vs_mean":     {count, values: {q: {mean, std, n, delta}}}}
//       where delta = current − reference; z = delta / √(se² + se_prev²)
//       for quantities with standard errors (null otherwise); mean and std
//       (sample, n − 1; null for n < 2: the campaign-to-campaign
//       repeatability) over the earlier campaigns holding q;
//     history_stats: {q: {campaigns, repeatability {tau, tau_ci_low,
//       tau_ci_high, mean, mean_se, p, reading} | {error, message},
//       aging {slope_per_30d, slope_per_30d_se, slope_ci_low, slope_ci_high,
//       p, max_abs_jump, limits {slope_per_30d, jump} (the profile's aging
//       limits, null when none), slope_exceeds, jump_exceeds} |
//       {error, message}}} over the earlier campaigns and this one
//       (fit_from as time), for the quantities with SEs (core/history.h,
//       METHOD.md §8);
//     figures {raw_series, nominal_series, residual_series} (each null when
//       the fit has none), error (only when result_json does not parse, or
//       lacks or mistypes a field the report shows: the fields by path,
//       reports/stored_fit.h; those cells are null, "—" on the page; a
//       history entry has "error" the same way).
//   Quantities q: residual_{mean,std}_{inner,outer}_arcsec, a0_deg_per_h,
//   a1_per_h, a2_per_h, b0_deg_per_h, b1_per_h, b2_per_h, alpha1_deg_per_h,
//   beta1_deg_per_h, omega_d_over_sidereal.
// Never throws on malformed stored JSON: missing values become null, and a
// missing required or mistyped field is the campaign's "error".
nlohmann::json BuildReport(const ReportMeta& meta, std::span<const ReportCampaign> campaigns);

// ---------------------------------------------------------------------------
// The HTML page

// A self-contained HTML5 page of a BuildReport JSON: no external resource,
// no script; inline CSS with @page A4 and print rules (one page break per
// campaign, figures scaled to the page width). A summary table of all gyros,
// then per campaign its tables and four inline SVG figures: raw angles of
// days 2–3 with the nominal curve (paper Fig. 2), day-3 residuals with ±std
// (Fig. 3), the θx–θy phase portrait, Allan deviation with CI whiskers.
// When the report has "models" (report_from_store.h), a section per gyro
// model after the summary: its out-of-control table, chart limits and
// capability, and the I-MR chart SVGs (reports/model_spc.h).
// Every text from the input is escaped; the output is also well-formed XML.
// Times are printed in meta.timezone (LabTimeZone::Format: "… UTC" when it is
// absent or "UTC", else "… CET (+01:00)" and the zone named in the header);
// a zone this machine's database does not know prints UTC and says so. Only
// the JSON decides the bytes: no clock, locale or TZ variable is read.
std::string RenderReportHtml(const nlohmann::json& report);

// ---------------------------------------------------------------------------
// The small SVG plotting kit behind the figures (exposed for tests)

namespace svg {

// Text for HTML/XML content and attribute values: & < > " ' escaped, control
// characters other than tab/newline replaced by '?'.
std::string Escape(std::string_view s);

// Round tick values covering [lo, hi]: a step of 1, 2 or 5 × 10^k chosen so
// that about `target` ticks fit; returns the ticks within [lo, hi] (with a
// relative tolerance of 1e-9). lo == hi gives {lo}; non-finite input {}.
std::vector<double> NiceTicks(double lo, double hi, int target = 6);

// A tick label with the decimals the step needs ("0.25", "-3", "0.0" for 0
// on a 0.1 step); scientific with 3 digits ("2.00e-05") from |v| ≥ 1e6 or
// steps below 1e-4, where 0 is "0".
std::string TickLabel(double v, double step);

struct Line {
  std::vector<double> x, y;  // non-finite (or ≤ 0 on a log axis) points split the line
  std::string color = "#000";
  double width = 1;
  bool dashed = false;
  bool markers = false;  // a small circle at every point
};
struct Rule {  // a horizontal (y) or vertical (x) line across the plot area
  double at = 0;
  std::string color = "#888";
  bool dashed = true;
  std::string label;  // drawn at the rule's end, may be empty
};
struct Whisker {  // a vertical error bar from lo to hi at x
  double x = 0, lo = 0, hi = 0;
  std::string color = "#000";
};
struct LegendEntry {
  std::string color, label;
  bool dashed = false;
};

struct Panel {
  std::string x_label, y_label;  // with units, e.g. "θx (°)"
  bool log_x = false, log_y = false;
  bool equal_aspect = false;  // same data units per pixel on both axes
  std::vector<Line> lines;
  std::vector<Rule> h_rules, v_rules;
  std::vector<Whisker> whiskers;
  std::vector<LegendEntry> legend;
};

// One <svg> element (viewBox width × panels·panel_height, width 100 % so it
// scales to the container) with the panels stacked vertically: frame, grid,
// round-number ticks (decades on log axes), axis labels, rules, whiskers,
// polylines, legend. Coordinates are written with one decimal.
std::string Render(std::span<const Panel> panels, std::string_view title, int width = 720,
                   int panel_height = 250);

}  // namespace svg

}  // namespace servodrift::server
