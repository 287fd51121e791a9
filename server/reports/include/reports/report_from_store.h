// Acceptance reports from the store: which campaigns a report
// covers, their gyros' histories and the hash of the samples each used, fed
// to the pure builder of reports/report_builder.h (BuildReport, RenderReportHtml).
//
// What a report covers:
//  * kind "nightly" / "on_demand": every run's CURRENT "campaign" window
//    result (the scheduler's, campaigns/scheduler.h) whose created_at (when the
//    evaluation completed and was stored) is in [since, until). Results with
//    status "ok" are the report's campaigns; results "insufficient_data" and
//    "failed" have no numbers to judge, so they are not campaigns but are
//    listed under the report's "not_evaluated" key (see MakeReport), so a
//    window that could not be evaluated is not silently missing.
//  * kind "run": the run's current "campaign" result whatever its time.
// History of a campaign: the current "ok" campaign results of the same
// gyro's earlier runs (run id smaller), oldest first by (eval_to, run id).
//
// Reproducible: the report records the software version (SERVODRIFT_VERSION),
// each fit's method, options and software (from the stored fit JSON), and
// samples_sha256 = SamplesSha256 over the fit + evaluation window
// [fit_from, eval_to] (inclusive, as the window's job loaded it). Given the
// same stored rows, generated_at and timezone, MakeReport gives byte-identical
// JSON and HTML. All reads run in one read transaction (one snapshot).
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/result.h"
#include "storage/store.h"

namespace servodrift::server {

struct ReportRequest {
  double since = 0, until = 0;  // Unix s: results created in [since, until)
  // No lower bound was asked for: the report's since becomes the creation
  // time of the first result it covers (meta.since_from "first_campaign"),
  // not the Unix epoch.
  bool since_open = false;
  std::string kind = "on_demand";      // "nightly" | "on_demand" | "run"
  std::optional<std::int64_t> run_id;  // required for kind "run"
  double generated_at = 0;             // Unix s, recorded in the report's meta
  int figure_points = 2000;            // ReportMeta::figure_points
  // IANA zone of the HTML's times (ReportMeta::timezone, recorded as
  // meta.timezone; LabTimeZone::Find must accept it).
  std::string timezone = "UTC";
};

// Builds a report (JSON + HTML) from the stored results; returns what
// Store::SaveReport takes. The JSON is BuildReport's plus
//   "not_evaluated": [{run_id, serial, fit_id, status, created_at, error}]
//     (results "insufficient_data" / "failed" of the range, by serial then
//     run id; error is the stored error object or null), and
//   summary.not_evaluated: their count, and
//   "notes": [{id, run_id, serial, t_from, t_to (null: an instant), text,
//     author, created_at}] by t_from: every note of the run for kind "run",
//     else the notes meeting [since, until) of the runs not deleted
//     (StoreReader::ListNotesBetween); summary.notes: their count, and for kind
//   "nightly"/"on_demand" "models": [ModelSpcJson of each gyro model of the
//   report's campaigns, over the model's campaigns with fit_from < until]
//   (reports/model_spc.h) and summary.out_of_control_models: the models where
//   a rule fired.
// For kind "run", since = until = the result's created_at.
// Errors: "invalid_argument" (unknown kind, non-finite or since > until, kind
// "run" without run_id, a timezone LabTimeZone::Find refuses: its message), "not_found" (kind
// "run": no such run, or no current "campaign" result with status ok — the message names the
// status), sqlite_*. Not thread-safe on `reader` (one thread at a time, as StoreReader).
core::Result<ReportSpec> MakeReport(StoreReader& reader, const ReportRequest& request);

// Lower-case hex SHA-256 over the run's stored samples in `range` (inclusive,
// time order), each as a 24-byte record: the time key (TimeKeyUs, integer
// microseconds) as int64, then theta_x and theta_y as IEEE-754 binary64, all
// little-endian. The stored form, so it does not depend on text formatting.
// Empty range: the hash of no bytes. "not_found" for an unknown run.
core::Result<std::string> SamplesSha256(StoreReader& reader, std::int64_t run_id,
                                        const TimeRange& range);

// `until` of the newest "nightly" report (by id), nullopt when there is none:
// where the next nightly report starts (StoreReader::LastNightlyReportUntil).
core::Result<std::optional<double>> LastNightlyUntil(StoreReader& reader);

// A report in a list: the record without bodies and its JSON "summary"
// (extracted by SQLite in StoreReader::ListReportSummaries, so the body is not
// parsed here; null if absent).
struct ReportListItem {
  ReportRecord record;  // json and html empty
  nlohmann::json summary;
};
// Reports newest first (by id); `limit` clamped to [1, 1000].
core::Result<std::vector<ReportListItem>> ListReportSummaries(StoreReader& reader, int limit);

}  // namespace servodrift::server
