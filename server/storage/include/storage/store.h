// The service's storage: servo tables, gyros, runs, samples, fits, jobs and
// reports in one SQLite database (schema/ migrations, WAL).
//
// Two classes:
//  * Store — the single writer. Owns the writer connection; the caller
//    guarantees that only one thread uses it. Creates entities, ingests
//    samples, saves fits/jobs/reports. Store::reader() gives the read API on the
//    writer connection itself (handy for tests and for ":memory:").
//  * StoreReader — the read API on its own connection (StoreReader::Open), one
//    per reader thread. With WAL a reader sees the last committed state and
//    never blocks, nor is blocked by, the writer.
//
// Units: time as Unix seconds UTC (double), angles in degrees.
// Samples are keyed by time rounded to integer microseconds; a stored t is
// that key / 1e6.
//
// Errors (core::Error codes): "not_found", "already_exists",
// "invalid_argument", "run_not_active", "corrupt_block", and "sqlite_*" from
// SQLite (see sqlite.h).
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

#include "core/result.h"
#include "core/series.h"
#include "storage/sqlite.h"
#include "storage/writer_lock.h"
#include "wire/csv.h"
#include "wire/sample.h"

namespace servodrift::server {

// ---------------------------------------------------------------------------
// Tokens

// A fresh random token: 32 bytes from OpenSSL RAND_bytes, as 64 lower-case hex
// characters. Error "random_failed" if the CSPRNG fails.
core::Result<std::string> GenerateToken();

// SHA-256 of the token's bytes (32 raw bytes) — the form stored in the DB.
std::string HashToken(std::string_view token);

// Constant-time check (CRYPTO_memcmp) that SHA-256(presented) equals
// `stored_hash` (32 raw bytes). False for a hash of the wrong length.
bool TokenMatches(std::string_view presented, std::string_view stored_hash);

// ---------------------------------------------------------------------------
// Samples

// Key of a timestamp: t rounded to the nearest integer microsecond.
// Precondition: t finite and within ±9.2e12 s.
std::int64_t TimeKeyUs(double t_s);

// Validation of one incoming sample. Returns the rejection
// reason, or nullopt when acceptable:
//   "non-finite value"                      t, x or y NaN/inf
//   "|theta_x| > 90 deg" / "|theta_y| > 90 deg"
//   "t before 2000-01-01"                   t < 946684800
//   "t more than one day in the future"     t > now_s + 86400
std::optional<std::string> ValidateSample(double t_s, double theta_x_deg, double theta_y_deg,
                                          double now_s);

// The wall clock as Unix seconds.
double NowUnixSeconds();

// A rejected sample of an InsertSamples batch.
struct RejectedSample {
  std::size_t index = 0;  // position in the batch passed to InsertSamples
  double t_s = 0;
  std::string reason;  // ValidateSample's reason, or for conflicts
                       // "conflict: a different sample is stored at this t"
};

struct InsertResult {
  std::int64_t accepted = 0;              // newly stored
  std::int64_t duplicates = 0;            // identical to a stored (or earlier in-batch) sample
  std::vector<RejectedSample> conflicts;  // different value at a stored t; not stored
  std::vector<RejectedSample> invalid;    // failed ValidateSample; not stored
  // Newest t among the batch's samples that are now stored (accepted or
  // duplicate); nullopt when none. What a TCP ack reports after commit.
  std::optional<double> newest_t_s;
};

// Inclusive time range on microsecond keys; the defaults are unbounded.
struct TimeRange {
  double from_s = -std::numeric_limits<double>::infinity();
  double to_s = std::numeric_limits<double>::infinity();
};

// Output of StoreReader::Decimated.
struct DecimatedSeries {
  // At most max_points points in time order (t strictly increasing except that
  // a one-sample bucket yields one point).
  core::Series points;
  // Samples in the range (exact).
  std::int64_t source_count = 0;
  // False when the range held ≤ max_points samples and `points` are the raw
  // samples.
  bool decimated = false;
};

// A hole in a run (StoreReader::ListGaps): two consecutive stored samples
// further apart than the threshold. Both ends are held; the hole is the open
// interval (from_s, to_s). Unix seconds (stored keys / 1e6).
struct Gap {
  double from_s = 0;  // the last held t before the hole
  double to_s = 0;    // the first held t after it
};

// Output of StoreReader::ListGaps.
struct RunGaps {
  std::int64_t run_id = 0;
  std::int64_t samples = 0;       // committed samples
  std::optional<double> first_t;  // oldest stored t
  std::optional<double> last_t;   // newest stored t
  // RunInfo::sample_interval_s (seconds; 0 with fewer than 2 samples) and the
  // threshold used: 1.5 × interval_s (0 when interval_s is 0: no gaps).
  double interval_s = 0;
  double threshold_s = 0;
  std::vector<Gap> gaps;  // in time order, at most max_gaps
  // More gaps follow than max_gaps. The listing is then complete only up to
  // complete_through_t: the `from` of the first gap left out (a held t).
  bool truncated = false;
  // last_t when not truncated; nullopt when the run has no samples.
  std::optional<double> complete_through_t;
};

// ---------------------------------------------------------------------------
// Entities

struct TableInfo {
  std::int64_t id = 0;
  std::string name;
  double latitude_deg = 0;
  double created_at = 0;  // Unix seconds
  // The unit of its runs' samples unless a run names its own (RunSpec).
  AngleUnit angle_unit = AngleUnit::kDeg;
};

// What CreateTable returns: the only time the plain token is visible.
struct CreatedTable {
  std::int64_t id = 0;
  std::string name;
  std::string ingest_token;
};

struct GyroInfo {
  std::int64_t id = 0;
  std::string serial;
  std::string model;  // "" when unknown
};

// The test plan of a run: durations of the three stages, hours,
// measured in data time from the run's first sample.
struct TestPlan {
  double warmup_h = 24;
  double fit_h = 24;
  double eval_h = 24;
  // A scheduled window whose fit or evaluation part covers less than this
  // fraction of its length (core::DescribeWindow coverage) is stored as
  // insufficient_data instead of being fitted.
  double min_coverage = 0.9;
  // Rolling mode: besides the "campaign" window, fit day k and evaluate day
  // k + 1 for every complete day after warm-up (day length = fit_h).
  bool rolling = false;
  // warmup_h "auto" (core/METHOD.md §6.3): the fit window starts once the
  // warm-up transient has settled, as found from the record, at most
  // warmup_max_h (> 0) after the first sample; warmup_h is then 0, the
  // earliest start (campaigns/warmup_auto.h).
  bool warmup_auto = false;
  double warmup_max_h = 0;

  // The latest fit-window start, hours after the first sample: warmup_h, or
  // warmup_max_h under warmup_auto.
  double latest_warmup_h() const { return warmup_auto ? warmup_max_h : warmup_h; }
};

// plan_json of a run: {"warmup_h", "fit_h", "eval_h", "min_coverage",
// "rolling"}; under warmup_auto "warmup_h" is "auto" and "warmup_max_h" is
// added.
std::string PlanJson(const TestPlan& plan);
// Inverse of PlanJson; missing or mistyped keys keep their defaults, so plans
// stored before min_coverage/rolling existed read back with the defaults.
TestPlan ParsePlan(std::string_view plan_json);

enum class RunStatus { kActive, kFinished, kAborted };
// "active", "finished", "aborted".
std::string_view RunStatusName(RunStatus s);
// Inverse of RunStatusName; nullopt for anything else.
std::optional<RunStatus> ParseRunStatus(std::string_view name);

struct RunSpec {
  std::string gyro_serial;  // required; the gyro is created if unknown
  std::string gyro_model;   // optional; sets the model if the gyro has none
  std::string table_name;   // required; must exist ("not_found")
  TestPlan plan;
  std::string limits_json = "{}";  // stored verbatim (caller validates JSON)
  // Unit of the angles the run's samples arrive in; InsertSamples converts
  // them to degrees before they are validated and stored. nullopt: the
  // table's (TableInfo::angle_unit), as for runs opened by a TCP hello.
  std::optional<AngleUnit> angle_unit;
  // A JSON object of at most 16 KiB, nested at most 8 deep, whose keys are
  // 1..128 bytes of UTF-8 without control characters ("invalid_argument").
  std::string metadata_json = "{}";
};

struct CreatedRun {
  std::int64_t id = 0;
  std::string ingest_token;
};

// The window key of a run's campaign result (the "campaign" window of its
// plan, campaigns/campaign_schedule.h), as the SQL of this store spells it.
inline constexpr char kCampaignWindowKey[] = "campaign";

struct FitRecord {
  std::int64_t id = 0;
  std::int64_t run_id = 0;
  std::string method;                                           // "refined", "paper", ...
  std::string trigger;                                          // "manual", "auto", ...
  double fit_from = 0, fit_to = 0, eval_from = 0, eval_to = 0;  // Unix seconds
  std::string result_json;
  double created_at = 0;
  // Set when samples were accepted inside [fit_from, eval_to] after the fit
  // was saved (out-of-order arrivals): the fit no longer matches the data.
  bool stale = false;
  // Scheduled results: the plan window ("campaign", "day-3"),
  // nullopt for manual fits; "ok", "insufficient_data" or "failed"; false once
  // a re-run of the window replaced this result.
  std::optional<std::string> window_key;
  std::string status = "ok";
  bool current = true;
};

// The current result of one scheduled window (StoreReader::ListWindowResults).
struct WindowResult {
  std::int64_t fit_id = 0;
  std::string window_key;
  std::string status;  // "ok", "insufficient_data", "failed"
  bool stale = false;
  double fit_from = 0, fit_to = 0, eval_to = 0;  // Unix seconds (data time)
  double created_at = 0;
};

// Limits of a gyro model: the JSON of core::Limits, same keys as
// a run's limits_json.
struct AcceptanceProfile {
  std::string model;
  std::string limits_json;
  double updated_at = 0;
};

// The limits a run is judged against and where they come from.
struct EffectiveLimits {
  std::string limits_json;  // "{}" for the defaults
  std::string source;       // "run", "profile" or "default"
};

struct RunInfo {
  std::int64_t id = 0;
  std::int64_t gyro_id = 0;
  std::string gyro_serial;
  std::string gyro_model;
  std::int64_t table_id = 0;
  std::string table_name;
  double latitude_deg = 0;  // the table's
  TestPlan plan;
  std::string plan_json;  // {"warmup_h":..,"fit_h":..,"eval_h":..}
  std::string limits_json;
  std::string metadata_json;
  AngleUnit angle_unit = AngleUnit::kDeg;  // its own, or its table's (RunSpec::angle_unit)
  RunStatus status = RunStatus::kActive;
  double created_at = 0;
  std::optional<double> finished_at;
  std::int64_t samples = 0;       // committed samples
  std::optional<double> first_t;  // oldest stored t
  std::optional<double> last_t;   // newest stored t
  // Estimated fraction of [first_t, last_t] covered by samples, in [0, 1]:
  // samples × typical interval / span, the typical interval being the median
  // mean spacing of the newest blocks. 0 with fewer than 2 samples.
  double coverage = 0;
  // That typical interval, seconds (0 with fewer than 2 samples): each
  // sample stands for one interval, so the data reach last_t + interval.
  double sample_interval_s = 0;
  std::optional<FitRecord> latest_fit;  // newest saved fit, if any
  // Lifecycle (schema 0005): why and by whom it ended ("" before; the idle
  // timeout writes reason "idle_timeout", by "scheduler"), archive and soft
  // delete marks with who, the last metadata edit, and the wall time of the
  // last commit that stored samples (nullopt before the first).
  std::string finish_reason;
  std::string finished_by;
  std::optional<double> archived_at;
  std::string archived_by;
  std::optional<double> deleted_at;
  std::string deleted_by;
  std::optional<double> metadata_updated_at;
  std::string metadata_updated_by;
  std::optional<double> last_ingest_at;
};

// Who changes a run and when (Store::FinishRun, ArchiveRun, ...): one value
// per action, so an audit log can hook in where each is written.
struct RunChange {
  std::string by;              // the actor, e.g. "admin" or "scheduler"
  std::string reason;          // free text (finish/abort only); "" for none
  std::optional<double> at_s;  // Unix s; nullopt: the wall clock
};

// A note on a run (schema 0005): an instant (t_to_s nullopt) or a time range,
// in sample time (Unix s).
struct NoteRecord {
  std::int64_t id = 0;
  std::int64_t run_id = 0;
  double t_from_s = 0;
  std::optional<double> t_to_s;
  std::string text;
  std::string author;
  double created_at = 0;
};

struct NoteSpec {
  std::int64_t run_id = 0;
  double t_from_s = 0;
  std::optional<double> t_to_s;
  std::string text;
  std::string author;
  std::optional<double> created_at;  // nullopt: the wall clock
};

// Stage of a run from its plan and the stored span (last_t - first_t):
// "waiting" (no samples), "warmup", "fit", "eval", "complete" (span ≥ plan).
// Under warmup_h "auto" the warm-up is the latest fit-window start (warmup_max_h).
std::string_view RunStage(const RunInfo& run);

// Text filters compare without regard to ASCII case (SQLite NOCASE).
struct RunFilter {
  std::optional<std::string> gyro_serial;
  std::optional<std::string> table_name;
  std::optional<RunStatus> status;
  // The latest fit's verdict ("pass", "fail", ...); runs without a fit never
  // match.
  std::optional<std::string> verdict;
  // A substring of the gyro serial, the gyro model or the table name (the
  // text is matched literally: % and _ are not wildcards).
  std::optional<std::string> search;
  // Runs created in [created_since, created_until) (Unix seconds).
  std::optional<double> created_since, created_until;
  // Archived and deleted runs are left out unless asked for.
  bool include_archived = false;
  bool include_deleted = false;
  int limit = 100;                     // clamped to [1, 1000]
  std::optional<std::int64_t> cursor;  // from a previous page's next_cursor
};

// Runs newest first (by id).
struct RunPage {
  std::vector<RunInfo> runs;
  std::optional<std::int64_t> next_cursor;  // set when more runs may follow
};

struct FitSpec {
  std::int64_t run_id = 0;
  std::string method;
  std::string trigger = "manual";
  double fit_from = 0, fit_to = 0, eval_from = 0, eval_to = 0;
  std::string result_json;
  // The figure series ({"residual_series", "raw_series", "nominal_series"}),
  // stored apart (StoreReader::GetFitSeries).
  std::string series_json = "{}";
};

// A scheduled window's result (Store::SaveWindowResult).
struct WindowResultSpec {
  FitSpec fit;  // trigger "schedule"
  std::string window_key;
  std::string status = "ok";  // "ok", "insufficient_data", "failed"
  // Samples the job loaded from [fit.fit_from, fit.eval_to] (inclusive), or
  // -1 to skip the staleness guard.
  std::int64_t loaded_samples = -1;
};

struct SavedWindowResult {
  std::int64_t fit_id = 0;
  // The window held a different number of samples at save time than the job
  // loaded (late samples committed while it ran): stored already stale.
  bool stale = false;
  std::optional<std::int64_t> retired_fit_id;  // the result it replaced
};

enum class JobState { kQueued, kRunning, kDone, kFailed };
std::string_view JobStateName(JobState s);  // "queued", "running", "done", "failed"

struct JobRecord {
  std::int64_t id = 0;
  std::int64_t run_id = 0;
  std::string kind;  // e.g. "fit"
  double window_from = 0, window_to = 0;
  std::string payload_json;  // free-form parameters ("{}" by default)
  JobState state = JobState::kQueued;
  int attempts = 0;         // incremented by each ClaimJob
  std::string result_json;  // set by CompleteJob ("" before)
  double created_at = 0, updated_at = 0;
  std::optional<std::string> window_key;  // scheduled window jobs only
};

struct ReportRecord {
  std::int64_t id = 0;
  double since = 0, until = 0;  // Unix seconds covered by the report
  std::string json;             // empty in ListReports (bodies not loaded)
  std::string html;             // empty in ListReports
  double created_at = 0;
  std::string kind = "on_demand";      // "nightly", "on_demand" or "run"
  std::optional<std::int64_t> run_id;  // set for kind "run"
};

// The first answer to a POST carrying an Idempotency-Key (schema 0008).
struct IdempotentResponse {
  std::string route;        // "POST /api/v1/runs"
  std::string key;          // the header's value
  std::string body_sha256;  // 32 raw bytes: SHA-256 of the request body
  int status = 0;
  std::string content_type;
  std::string response;  // the body sent
  double created_at = 0;
};

struct ReportSpec {
  double since = 0, until = 0;
  // The row's created_at (Unix s); unset: the time of the save.
  std::optional<double> created_at;
  std::string json, html;
  std::string kind = "on_demand";  // "nightly", "on_demand" or "run"
  std::optional<std::int64_t> run_id;
};

// A report in a list (StoreReader::ListReportSummaries): the record without
// bodies and the text of its JSON's "summary" member, extracted by SQLite
// (nullopt when the body is not valid JSON or has no summary).
struct ReportSummaryRow {
  ReportRecord record;  // json and html empty
  std::optional<std::string> summary_json;
};

// One campaign of a gyro model's fleet (StoreReader::ListModelCampaignValues):
// the current "campaign" window result (the day-3 evaluation of the
// campaign stage) of one finished run, with the numbers a caller asked for.
struct ModelCampaignValues {
  std::string serial;
  std::int64_t run_id = 0;
  std::int64_t fit_id = 0;
  double fit_from = 0;  // Unix s: the campaign's time, its order
  double eval_to = 0;
  // The JSON array of the values at the requested paths (null where
  // missing), or "" when the stored result is not valid JSON.
  std::string values_json;
};

// A gyro model with how many gyros and campaigns it has (GET /api/v1/models).
struct ModelCount {
  std::string model;
  std::int64_t gyros = 0;
  std::int64_t campaigns = 0;  // as ListModelCampaignValues counts them
  bool has_profile = false;
};

// ---------------------------------------------------------------------------
// Write scope

// An all-or-nothing group of writes on the writer connection (Store::BeginWrite):
// joins the caller's open transaction (an IngestWriter group) through a
// savepoint, or opens its own BEGIN IMMEDIATE transaction. Undone on
// destruction unless Commit() succeeded: the savepoint is rolled back and
// released, its own transaction rolled back. The RAII owner of a write, as
// Transaction is of a transaction; callers never write SAVEPOINT by hand.
// Writer thread only, like the Store.
class WriteScope {
 public:
  // `on_undo` (optional) runs after the scope's writes were undone.
  static core::Result<WriteScope> Open(Database& db, std::function<void()> on_undo = {});
  WriteScope(WriteScope&& other) noexcept;
  WriteScope& operator=(WriteScope&&) = delete;
  WriteScope(const WriteScope&) = delete;
  WriteScope& operator=(const WriteScope&) = delete;
  ~WriteScope();
  // Keeps the writes: releases the savepoint (they then commit with the
  // caller's transaction) or commits the scope's own transaction. On error
  // the writes are undone. Once only.
  Status Commit();

 private:
  explicit WriteScope(Database* db) : db_(db) {}
  Database* db_;
  bool savepoint_ = false;
  std::optional<Transaction> tx_;
  std::function<void()> on_undo_;
};

// ---------------------------------------------------------------------------
// Reader

// Read API on one connection. Not thread-safe: one thread at a time.
class StoreReader {
 public:
  // Opens a read-only connection to an existing, migrated database file.
  // Errors: sqlite_cantopen; "schema_too_old" if migrations are missing.
  static core::Result<std::unique_ptr<StoreReader>> Open(const std::string& path,
                                                         int busy_timeout_ms = 5000);

  // A reader over a connection owned elsewhere (Store::reader()).
  explicit StoreReader(Database* db);
  StoreReader(const StoreReader&) = delete;
  StoreReader& operator=(const StoreReader&) = delete;
  ~StoreReader();

  // --- tables and gyros
  core::Result<std::vector<TableInfo>> ListTables();        // by name
  core::Result<TableInfo> GetTable(std::string_view name);  // "not_found"
  core::Result<GyroInfo> GetGyro(std::string_view serial);  // "not_found"
  // Every gyro serial, sorted (at most `max`).
  core::Result<std::vector<std::string>> ListGyroSerials(std::size_t max = 100000);

  // --- runs
  // "not_found" if no such run.
  core::Result<RunInfo> GetRun(std::int64_t run_id);
  core::Result<RunPage> ListRuns(const RunFilter& filter);
  // The newest active run on table `table_name` for gyro `gyro_serial`
  // ("not_found" if there is none) — for the TCP hello by table.
  core::Result<std::int64_t> ActiveRunForTable(std::string_view table_name,
                                               std::string_view gyro_serial);

  // --- auth (constant-time comparison of SHA-256 hashes). False for a wrong
  // token and for an unknown run/table (same work either way).
  core::Result<bool> CheckRunToken(std::int64_t run_id, std::string_view token);
  core::Result<bool> CheckTableToken(std::string_view table_name, std::string_view token);
  // The stored answer for (route, key) saved at or after `not_before`
  // (Unix s), or nullopt.
  core::Result<std::optional<IdempotentResponse>> GetIdempotentResponse(std::string_view route,
                                                                        std::string_view key,
                                                                        double not_before);
  // The name of the run's table and the run's status ("not_found").
  core::Result<std::pair<std::string, RunStatus>> GetRunTable(std::int64_t run_id);

  // --- samples
  // Newest stored t of the run (nullopt when none). Error "not_found" for an
  // unknown run. What the TCP hello answers as last_t.
  core::Result<std::optional<double>> LastSampleTime(std::int64_t run_id);

  // Streams the samples of `range` in time order, one call per stored block
  // (≤ the block size, never empty); memory is one block. Stop early by
  // returning false from `on_block`. Returns the number of samples passed.
  // The whole call reads one snapshot; while it lasts, WAL checkpoints cannot
  // pass it, so a slow consumer (a network client) should be given a bound.
  core::Result<std::int64_t> ReadSamples(
      std::int64_t run_id, const TimeRange& range,
      const std::function<bool(std::span<const Sample>)>& on_block);

  // The samples of `range` reduced to at most `max_points` (≥ 2; smaller is
  // treated as 2) points. Consecutive samples are grouped into buckets of
  // about source_count / (max_points / 2) samples; each bucket gives two
  // points, at its first and its last sample time, carrying per axis the
  // bucket's minimum and maximum in the order they occur. So every bucket's
  // extremes — spikes included — survive. Whole stored blocks inside the
  // range are summarised from their stored min/max without decoding.
  core::Result<DecimatedSeries> Decimated(std::int64_t run_id, const TimeRange& range,
                                          int max_points);

  // All samples of `range` as a core::Series (t strictly increasing).
  core::Result<core::Series> LoadSeries(std::int64_t run_id, const TimeRange& range);

  // Number of samples in `range` (inclusive), exact: stored block counts for
  // blocks wholly inside, only the (at most two) edge blocks decoded.
  // "not_found" for an unknown run.
  core::Result<std::int64_t> CountSamples(std::int64_t run_id, const TimeRange& range);

  // The run's holes, exact on the stored keys: every pair of consecutive
  // stored samples more than RunGaps::threshold_s apart (on integer µs keys),
  // in time order, at most `max_gaps` of them (then `truncated`). Read in one
  // snapshot. Walks the block summaries; gaps between blocks come from them,
  // and a block is decoded (keys only are looked at) unless its summary rules
  // an internal gap out: with n unique integer keys over a span of S µs the
  // widest possible spacing is S − (n − 2) µs, so only blocks where that is ≤
  // the threshold are skipped — at a steady rate nearly every block is
  // decoded (the whole run's data is read). "not_found" for an unknown run.
  core::Result<RunGaps> ListGaps(std::int64_t run_id, std::size_t max_gaps = 1000);

  // --- campaigns
  // "not_found" if the model has no profile.
  core::Result<AcceptanceProfile> GetProfile(std::string_view model);
  core::Result<std::vector<AcceptanceProfile>> ListProfiles();  // by model
  // The run's own limits_json unless it is null or {} (then its gyro model's
  // profile, else "{}": core::Limits defaults). Text that is not a JSON object
  // (a corrupt row) is returned as the run's own, never replaced by a
  // profile or the defaults: the caller's parse rejects it.
  core::Result<EffectiveLimits> EffectiveLimitsOf(const RunInfo& run);
  // Current results of the run's scheduled windows, by fit_from then key.
  core::Result<std::vector<WindowResult>> ListWindowResults(std::int64_t run_id);
  // Runs the scheduler must look at: active ones, and finished/aborted ones
  // without a current "campaign" result or with a stale current result.
  // Deleted runs are left out.
  core::Result<std::vector<std::int64_t>> ListRunsToSchedule();

  // --- notes (store_lifecycle.cc)
  // The run's notes by (t_from_s, id). "not_found" for an unknown run.
  core::Result<std::vector<NoteRecord>> ListNotes(std::int64_t run_id);
  // Notes of runs not deleted whose span [t_from_s, t_to_s or t_from_s]
  // meets [from_s, to_s), by (t_from_s, id); at most `limit` (clamped to
  // [1, 10000]).
  core::Result<std::vector<NoteRecord>> ListNotesBetween(double from_s, double to_s,
                                                         int limit = 1000);
  // "not_found".
  core::Result<NoteRecord> GetNote(std::int64_t note_id);
  // Jobs in `state`.
  core::Result<std::int64_t> CountJobs(JobState state);

  // --- fits, jobs, reports
  core::Result<std::vector<FitRecord>> ListFits(std::int64_t run_id);  // oldest first
  core::Result<FitRecord> GetFit(std::int64_t fit_id);                 // "not_found"
  // Every fit of the runs of gyro `serial` whose status is `status`, by run
  // id then fit id, each with result_json replaced by the JSON array of the
  // values at `json_paths` (SQLite paths, "$.drift.a0_deg_per_h"; null where
  // missing; the whole array null when the stored result is not valid
  // JSON), so a caller reading a few numbers of many fits does not load and
  // parse whole results (GET /api/v1/gyros/{serial}/history). At least two
  // paths ("invalid_argument" otherwise). An unknown serial gives no fits.
  core::Result<std::vector<FitRecord>> ListGyroFitValues(
      std::string_view serial, RunStatus status, const std::vector<std::string>& json_paths);
  // Every campaign of the gyros of `model`: the current, not stale, "ok"
  // result of the "campaign" window of each finished run, with fit_from in
  // [since, until), in campaign order (fit_from, then run id), each with the
  // values at `json_paths` extracted by SQLite (as ListGyroFitValues: 2 to
  // 64 paths, else "invalid_argument"). At most `limit` campaigns (the
  // oldest); an unknown model gives none. Uses the fits_current_window index.
  core::Result<std::vector<ModelCampaignValues>> ListModelCampaignValues(
      std::string_view model, double since, double until,
      const std::vector<std::string>& json_paths, int limit = 100000);
  // The gyro models (non-empty, by name) with their gyro and campaign counts.
  core::Result<std::vector<ModelCount>> ListModels();
  // The fit's figure series JSON (FitSpec::series_json); "not_found".
  core::Result<std::string> GetFitSeries(std::int64_t fit_id);
  // Current "campaign" window results created in [since, until), by id (the
  // report of a range, reports/report_from_store.h).
  core::Result<std::vector<FitRecord>> ListCampaignResultsCreated(double since, double until);
  // Current "campaign" results with status "ok" of gyro `gyro_id`'s runs
  // with id < before_run_id, by (eval_to, run id, id): a campaign's history.
  core::Result<std::vector<FitRecord>> ListEarlierCampaigns(std::int64_t gyro_id,
                                                            std::int64_t before_run_id);
  core::Result<JobRecord> GetJob(std::int64_t job_id);                   // "not_found"
  core::Result<std::vector<ReportRecord>> ListReports(int limit = 100);  // newest first
  core::Result<ReportRecord> GetReport(std::int64_t report_id);          // "not_found"
  // Reports newest first (by id) with their summaries; limit clamped to
  // [1, 1000].
  core::Result<std::vector<ReportSummaryRow>> ListReportSummaries(int limit);
  // `until` of the newest "nightly" report (by id); nullopt when there is none.
  core::Result<std::optional<double>> LastNightlyReportUntil();

  // Highest applied migration (see migrations.h).
  core::Result<int> SchemaVersion();

  Database& db() { return *db_; }

 private:
  friend class Store;
  struct Block;  // decoded block summary (store.cc)
  core::Result<RunInfo> ReadRunRow(Statement& st);
  // RunInfo::sample_interval_s of a run with ≥ 2 samples (0 if no block
  // holds two).
  core::Result<double> TypicalInterval(std::int64_t run_id);
  core::Result<bool> RunExists(std::int64_t run_id);

  std::unique_ptr<Database> owned_;  // set by Open()
  Database* db_;
};

// ---------------------------------------------------------------------------
// Writer

struct StoreOptions {
  Synchronous synchronous = Synchronous::kFull;
  int busy_timeout_ms = 5000;
  // See DatabaseOptions (page_size applies when the file is created).
  int page_size = 0;
  int wal_autocheckpoint_pages = 0;
  // Samples per stored block (24 bytes each). Bigger blocks mean fewer rows;
  // smaller ones cheaper tail rewrites. Clamped to [16, 65536].
  int max_block_samples = 1024;
  // Who this writer is, for the message a second writer gets (WriterLock).
  std::string holder = "servodrift";
  // See DatabaseOptions::vfs.
  std::string vfs;
};

class Store {
 public:
  // Opens (creating if needed) the database at `path` (or ":memory:"), with
  // WAL, the requested synchronous mode, foreign keys, and applies pending
  // migrations. A file database is locked for this writer first
  // (storage/writer_lock.h): while the Store lives, another Store::Open of
  // the same file fails with "database_in_use" naming the holder.
  static core::Result<std::unique_ptr<Store>> Open(const std::string& path,
                                                   const StoreOptions& options = {});
  // The same with the writer lock already taken (WriterLock::Acquire on
  // `path`): a caller that checks the file before opening it holds the lock
  // throughout.
  static core::Result<std::unique_ptr<Store>> Open(const std::string& path,
                                                   const StoreOptions& options, WriterLock held);

  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;
  ~Store();

  // Begins a write transaction (BEGIN IMMEDIATE) on the writer connection.
  // Every write below joins an open transaction; without one it runs in its
  // own. The ingest loop does: tx = Begin(); InsertSamples(...)...;
  // tx.Commit() at most every 50 ms, then acks. A rollback (explicit,
  // destructor, or failed commit) also drops the in-memory tail blocks, which
  // are reloaded from the database on next use.
  core::Result<Transaction> Begin();

  // Opens a WriteScope on the writer connection: the writes made until its
  // Commit() are kept together or not at all (inside a writer job: a
  // savepoint of the group transaction). Undoing it also forgets the
  // in-memory tail blocks (reloaded on next use). sqlite_* errors.
  core::Result<WriteScope> BeginWrite();

  // --- tables and gyros
  // Error "already_exists" for a taken name; "invalid_argument" for an empty
  // name or a latitude outside [-90, 90].
  // `angle_unit`: the default unit of the table's runs (TableInfo).
  core::Result<CreatedTable> CreateTable(std::string_view name, double latitude_deg,
                                         AngleUnit angle_unit = AngleUnit::kDeg);
  // Replaces the table's ingest token by a fresh one (GenerateToken) and
  // returns it; the old token no longer matches from the commit on. Error
  // "not_found" for an unknown table.
  core::Result<std::string> RotateTableToken(std::string_view name);
  // Keeps the first answer for (r.route, r.key) — an existing row for them
  // is replaced only when older than `expired_before` — and deletes every
  // row older than `expired_before` (Unix s).
  Status SaveIdempotentResponse(const IdempotentResponse& r, double expired_before);
  // Returns the gyro with `serial`, creating it if unknown. A non-empty
  // `model` is recorded when the gyro has none yet.
  core::Result<GyroInfo> GetOrCreateGyro(std::string_view serial, std::string_view model = {});

  // --- runs
  // Creates an active run. Errors: "not_found" (table), "invalid_argument"
  // (empty serial, negative plan durations).
  core::Result<CreatedRun> CreateRun(const RunSpec& spec);
  // Sets status (kFinished or kAborted) and finished_at, with who and why
  // (`change`). "not_found"; "run_not_active" if already finished/aborted;
  // "invalid_argument" for kActive.
  Status FinishRun(std::int64_t run_id, RunStatus status = RunStatus::kFinished,
                   const RunChange& change = {});

  // --- lifecycle (store_lifecycle.cc). One method per action, each the one
  // place that action is written.
  // Replaces the run's metadata_json (a JSON object's text, checked by the
  // caller) and records who/when. "not_found", "run_deleted".
  Status UpdateRunMetadata(std::int64_t run_id, std::string_view metadata_json,
                           const RunChange& change);
  // Marks a finished or aborted run archived (hidden from ListRuns unless
  // asked for). Archiving an archived run keeps the first mark. "not_found",
  // "run_active", "run_deleted".
  Status ArchiveRun(std::int64_t run_id, const RunChange& change);
  // Marks a finished or aborted run deleted: hidden from ListRuns unless
  // asked for, not scheduled, purged by PurgeDeletedRuns after the grace
  // period. Deleting a deleted run keeps the first mark (the grace period
  // does not restart). "not_found", "run_active".
  Status DeleteRun(std::int64_t run_id, const RunChange& change);
  // Clears the archive and delete marks (before the purge). "not_found".
  Status RestoreRun(std::int64_t run_id, const RunChange& change);
  // Removes, with their samples, fits, jobs, reports and notes, at most
  // `max_runs` runs deleted at or before `deleted_before_s`, oldest mark
  // first. Returns the ids removed.
  core::Result<std::vector<std::int64_t>> PurgeDeletedRuns(double deleted_before_s,
                                                           int max_runs = 16);
  // Finishes (reason "idle_timeout", by "scheduler", at now_s) every active,
  // not deleted run whose last commit of samples (else its creation) is at or
  // before now_s − idle_s. Returns their ids. idle_s > 0 ("invalid_argument").
  core::Result<std::vector<std::int64_t>> FinishIdleRuns(double now_s, double idle_s);
  // Adds a note; returns it. "not_found" (run), "run_deleted",
  // "invalid_argument" (empty text, non-finite times, t_to_s < t_from_s).
  core::Result<NoteRecord> AddNote(const NoteSpec& note);
  // Removes a note; returns what it was. "not_found".
  core::Result<NoteRecord> DeleteNote(std::int64_t note_id);
  // The newest active run of (table, gyro); creates one with the default plan
  // if there is none (TCP hello by table). `created` tells which happened.
  // The new run's own token is not returned (the client authenticated with
  // the table token).
  core::Result<std::int64_t> OpenOrResumeRun(std::string_view table_name,
                                             std::string_view gyro_serial, bool* created = nullptr);

  // --- samples
  // Stores a batch: each sample is validated (ValidateSample
  // against `now_s`, default wall clock) and keyed by TimeKeyUs(t). A key
  // already stored with the same (x, y) is a duplicate (counted, not stored
  // again); with different values a conflict (reported, stored value kept).
  // Within a batch the first occurrence wins. Any order is accepted; the
  // common in-order append touches only the run's tail block (kept in memory,
  // its row upserted once per call), older blocks are read, merged and
  // rewritten (split when over the block size). Also updates the run's
  // sample count / first / last t and marks overlapping fits stale.
  // The angles are in the run's angle unit (RunSpec::angle_unit): they are
  // converted to degrees first, and what is validated and stored is degrees.
  // Atomic: on error nothing of this batch is stored (savepoint).
  // Errors: "not_found" (run), "run_not_active", sqlite_*.
  core::Result<InsertResult> InsertSamples(std::int64_t run_id, std::span<const Sample> samples,
                                           std::optional<double> now_s = std::nullopt);

  // --- fits, jobs, reports
  // Saves a fit; returns its id. "not_found" (run).
  core::Result<std::int64_t> SaveFit(const FitSpec& fit);
  // Queues a job; returns its id. "not_found" (run).
  core::Result<std::int64_t> EnqueueJob(std::int64_t run_id, std::string_view kind,
                                        double window_from, double window_to,
                                        std::string_view payload_json = "{}");
  // Takes the oldest queued job (state → running, attempts + 1); nullopt when
  // the queue is empty.
  core::Result<std::optional<JobRecord>> ClaimJob();
  // Marks a running job done (ok) or failed, storing `result_json`.
  // "not_found" if no such running job.
  Status CompleteJob(std::int64_t job_id, bool ok, std::string_view result_json = "{}");
  // Puts jobs left "running" (by a crash) back to "queued". Returns how many.
  core::Result<std::int64_t> RequeueRunningJobs();
  // Saves a report (kind "on_demand"); returns its id.
  core::Result<std::int64_t> SaveReport(double since, double until, std::string_view json,
                                        std::string_view html);
  // Saves a report of any kind. "invalid_argument" for an unknown kind or a
  // "run" report without run_id; "not_found" for an unknown run.
  core::Result<std::int64_t> SaveReport(const ReportSpec& report);

  // --- campaigns
  // Creates or replaces the profile of gyro `model`. "invalid_argument" for an
  // empty model or limits_json that is not a JSON object (the caller checks
  // the keys, e.g. with ParseLimits of campaigns/window_fit.h).
  Status SetProfile(std::string_view model, std::string_view limits_json);

  // Stores the result of a scheduled window in one savepoint: the window's
  // previous current result (if any) gets current = 0, the new one is
  // inserted with current = 1 — so the window always has exactly one current
  // result (a unique index enforces it). Staleness guard: when
  // spec.loaded_samples ≥ 0 and the window [fit_from, eval_to] now holds a
  // different number of samples (CountSamples), the result is stored stale.
  // "not_found" (run), "invalid_argument" (empty key, unknown status).
  core::Result<SavedWindowResult> SaveWindowResult(const WindowResultSpec& spec);

  // Queues a job (kind "window_fit") for window `window_key` of a run unless
  // it is not needed: nullopt when the window already has a queued or running
  // job, or a current result that is not stale and has the same fit_from and
  // eval_to (within 1 µs). window_from/window_to of the job are fit_from and
  // eval_to. "not_found" (run).
  core::Result<std::optional<std::int64_t>> EnqueueWindowJob(std::int64_t run_id,
                                                             std::string_view window_key,
                                                             double fit_from, double eval_to,
                                                             std::string_view payload_json = "{}");
  // Like ClaimJob, restricted to window jobs (window_key set).
  core::Result<std::optional<JobRecord>> ClaimWindowJob();
  // Puts a running job back to "queued" (a transient failure; attempts keep
  // counting). "not_found" if no such running job.
  Status ReleaseJob(std::int64_t job_id);

  // Rewrites the one row of writer_probe: a write that shows whether storage
  // takes writes (IngestWriter's recovery probe). sqlite_* errors.
  Status Probe();

  // The read API on the writer connection (sees this connection's
  // uncommitted writes).
  StoreReader& reader() { return *reader_; }
  Database& db() { return db_; }
  const std::string& path() const { return db_.path(); }
  int max_block_samples() const { return max_block_; }

  // New samples stored per run by InsertSamples since the last call (writer
  // thread): the IngestWriter takes them after a COMMIT (into RunActivity,
  // storage/run_activity.h) and drops them after a rollback.
  struct StoredSamples {
    std::int64_t run_id = 0;
    std::int64_t samples = 0;
  };
  std::vector<StoredSamples> TakeStoredSamples() { return std::exchange(stored_samples_, {}); }

 private:
  struct Tail;  // in-memory copy of a run's newest block (store.cc)
  struct Impl;  // insert machinery (store.cc)
  friend struct Impl;

  Store(WriterLock lock, Database db, const StoreOptions& options);
  // Forgets the in-memory tails if a rollback happened (tails_stale_).
  void DropTailsIfStale();
  // Forgets the in-memory tail of one run (it ended or is gone).
  void ForgetTail(std::int64_t run_id);
  core::Result<std::int64_t> InsertFit(const FitSpec& fit, bool stale,
                                       const std::optional<std::string>& window_key,
                                       std::string_view status);

  WriterLock lock_;  // released after db_ is closed (declared first)
  Database db_;
  int max_block_;
  std::unique_ptr<StoreReader> reader_;
  std::unordered_map<std::int64_t, std::unique_ptr<Tail>> tails_;  // by run id
  bool tails_stale_ = false;                   // set by the rollback hook, which may run mid-call
  std::vector<StoredSamples> stored_samples_;  // TakeStoredSamples
};

}  // namespace servodrift::server
