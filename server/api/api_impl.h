// The inside of Api (api/api.h), shared by the room's sources: the
// reader pool, the Impl struct with its shared infrastructure (writes
// answered after COMMIT, the worker pool, the run cache) and the helpers
// the handlers of several resources use. Private to server/api/: the
// handlers are defined in the file of their resource (server/ARCHITECTURE.md,
// "Where to add").
#pragma once

#include <spdlog/spdlog.h>

#include <atomic>
#include <boost/asio/post.hpp>
#include <boost/asio/thread_pool.hpp>
#include <chrono>
#include <cstdint>
#include <exception>
#include <initializer_list>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

#include "api/api.h"
#include "core/error_code.h"
#include "core/identification.h"
#include "metrics/metrics.h"
#include "net/router.h"
#include "storage/audit_log.h"
#include "storage/ingest_writer.h"
#include "storage/run_activity.h"
#include "storage/signoffs.h"
#include "storage/store.h"
#include "storage/store_access.h"

namespace servodrift::server {

// Helpers of the API's handlers (defined in api.cc).
namespace api_detail {

using nlohmann::json;

json ParseOrEmpty(const std::string& text);

// A 400 answer: `code` is one HttpStatusForError maps to 400.
Response BadRequest(core::ErrorCode code, const std::string& message);

Response QueueFull();

core::Result<json> ParseJsonObject(const std::string& body);

std::optional<std::int64_t> ParseInt(std::string_view s);

std::optional<double> ParseDouble(std::string_view s);

// Optional numeric query parameter; error names it.
core::Result<std::optional<double>> QueryDouble(const Request& req, const char* name);

core::Result<std::optional<std::int64_t>> QueryInt(const Request& req, const char* name);

// A point in time given as Unix seconds (a number, or a string of one) or
// as ISO-8601 text: "2026-01-02", "2026-01-02T03:04:05Z", with a fraction
// and/or an offset (wire/csv.h ParseIsoTime; without a zone: UTC). Error
// bad_param naming `name` and the accepted forms.
core::Result<double> ParseTimeValue(const json& v, std::string_view name);

// Optional time query parameter (ParseTimeValue of its text).
core::Result<std::optional<double>> QueryTime(const Request& req, const char* name);

// Key numbers of a stored fit (for lists and the gyro history).
json FitSummary(const FitRecord& f);

// Refuses a JSON body holding a key outside `valid`: invalid_argument
// "unknown field 'x'; valid: a, b, c" (`where` prefixes the field, e.g.
// "plan."), for the first such key. nullopt when every key is known.
std::optional<core::Error> RefuseUnknownFields(const json& body,
                                               const std::vector<std::string_view>& valid,
                                               std::string_view where = "");

// The "angle_unit" of a table or run body: the unit its samples are sent in.
core::Result<AngleUnit> ParseAngleUnitField(const json& u);

// A decimated range as GET …/samples and the live stream's samples event
// send it: {t, theta_x, theta_y, source_count, decimated}.
json DecimatedJson(const DecimatedSeries& d);

// --- lifecycle.cc: the helpers of the run lifecycle and notes routes.

inline constexpr std::size_t kMaxReasonBytes = 500;  // finish/abort reason
inline constexpr std::size_t kMaxNoteBytes = 2000;   // a note's text
inline constexpr std::size_t kMaxAuthorBytes = 100;  // a note's author

// Who the request acts as, recorded with every lifecycle change and note:
// the name of its identity (Who).
std::string Actor(const Request& req);

// The body as a JSON object whose members are all among `allowed`; an
// unknown member is "invalid_argument" naming it and listing the valid ones.
core::Result<json> ParseBodyFields(const std::string& body,
                                   const std::vector<std::string>& allowed);

// A string member of at most `max_bytes` UTF-8 bytes, without control
// characters (tab and newline allowed when `multiline`); "invalid_argument"
// naming the member otherwise, or when empty and !allow_empty.
core::Result<std::string> TextField(const json& body, const char* name, std::size_t max_bytes,
                                    bool allow_empty, bool multiline = false);

// A run's "metadata" value: a JSON object → its compact text
// ("invalid_argument" otherwise). Its size (16 KiB), depth and keys are the
// store's rule (Store::CreateRun, UpdateRunMetadata).
core::Result<std::string> MetadataField(const json& metadata);

// ?include= of GET /api/v1/runs: a comma-separated subset of "archived",
// "deleted" → (archived, deleted). "bad_param" for anything else.
core::Result<std::pair<bool, bool>> ParseInclude(const std::string& include);

// A run's "lifecycle" object: finish_reason, finished_by, archived_at,
// archived_by, deleted_at, deleted_by, purge_after (deleted_at + retention),
// metadata_updated_at, metadata_updated_by, last_ingest_at (null when unset).
json LifecycleJson(const RunInfo& run, double retention_s);

// A note as the API shows it: {id, run_id, t_from_s, t_to_s, text, author,
// created_at}.
json NoteJson(const NoteRecord& note);

// A run's "stream" object (runs.cc): {state, last_sample_t_s,
// last_sample_wall (ISO) / _s, last_sample_age_s, rate_hz,
// expected_interval_s, stall_after_s, stalled_since (ISO) / _s}.
json RunStreamJson(const RunStream& s);

// The identity a write is recorded under: the request's (the router sets it
// on every route that needs a role), else {"anonymous", viewer}.
Identity Who(const Request& req);

// What an audited write's op may fill in: the entry's target (preset) and
// the state before and after the change (JSON; null when there is none).
// Never a secret: keys and tokens are not written to the audit log.
struct AuditChange {
  std::string target;
  json before = nullptr;
  json after = nullptr;
};

// Appends the audit entry of `who` doing `action` on `target` (storage/
// audit_log.h AppendAudit, at = now). Writer thread, inside the job that
// makes the change: the entry commits or rolls back with it.
Status Audit(Store& s, const Identity& who, std::string_view action, std::string_view target,
             const json& before, const json& after);

// {"id", "run_id", "fit_id", "decision", "reason", "actor", "role", "verdict", "at"}.
json SignoffJson(const SignoffRecord& s);

// A stored fit's day-3 residuals (reports/report_builder.h FigureSeries
// "residual_series": t, inner_arcsec, outer_arcsec; a non-number is NaN).
struct ResidualArrays {
  std::vector<double> t, inner, outer;
};
// From the parsed "residual_series" member; nullopt when it is not an
// object, or an array is missing or of another length than t.
std::optional<ResidualArrays> ResidualArraysOf(const json& residual_series);
// From the stored series text, parsing only that member: the raw and
// nominal series beside it (~1 MB) are skipped as they are read.
std::optional<ResidualArrays> ParseResidualSeries(std::string_view series_json);

}  // namespace api_detail

using namespace api_detail;  // NOLINT: a private header of the api room only

// Reader connections: a pool of StoreReader on the database file, or the
// writer's own connection for ":memory:".
class Readers {
 public:
  explicit Readers(IngestWriter* writer)
      : writer_(writer), memory_(ReadsShareWriterConnection(*writer)) {}

  // Runs fn(StoreReader&) on a pooled reader (ReadStore) and returns its
  // value. Throws std::runtime_error if no reader connection can be opened
  // (an internal error → 500).
  template <typename F>
  auto With(F&& fn) -> decltype(fn(std::declval<StoreReader&>())) {
    std::unique_ptr<StoreReader> r = memory_ ? nullptr : Acquire();
    struct Release {
      Readers* self;
      std::unique_ptr<StoreReader>* r;
      ~Release() { self->Put(std::move(*r)); }
    } release{this, &r};
    return ReadStore(*writer_, r, std::forward<F>(fn));
  }

 private:
  std::unique_ptr<StoreReader> Acquire() {
    {
      std::lock_guard lock(mu_);
      if (!free_.empty()) {
        auto r = std::move(free_.back());
        free_.pop_back();
        return r;
      }
    }
    auto opened = StoreReader::Open(writer_->db_path());
    if (!opened) throw std::runtime_error("cannot open a reader: " + opened.error().message);
    return std::move(opened).value();
  }
  void Put(std::unique_ptr<StoreReader> r) {
    constexpr std::size_t kMaxIdle = 16;
    std::lock_guard lock(mu_);
    if (r && free_.size() < kMaxIdle) free_.push_back(std::move(r));
  }

  IngestWriter* writer_;
  bool memory_;
  std::mutex mu_;
  std::vector<std::unique_ptr<StoreReader>> free_;
};

struct Api::Impl {
  ApiOptions options;
  IngestWriter* writer;
  Metrics* metrics;
  Metrics own_metrics;  // used when none is given
  Readers readers;
  Router router;
  boost::asio::thread_pool pool;
  struct CachedRun {
    std::uint64_t generation = 0;
    std::chrono::steady_clock::time_point built;
    std::string body;
    std::optional<double> stalls_at;  // RunStream::stalls_at of the body
  };
  static constexpr auto kRunCacheTtl = std::chrono::seconds(1);
  static constexpr std::size_t kRunCacheMaxEntries = 4096;
  std::mutex run_cache_mu;
  std::unordered_map<std::int64_t, CachedRun> run_cache;  // by run id
  std::atomic<std::size_t> pending_fits{0};
  // Idempotency-Key slots ("route\nkey") whose first request is running.
  std::mutex idempotency_mu;
  std::unordered_set<std::string> idempotency_in_flight;
  std::atomic<bool> stopping{false};
  std::mutex stop_mu;
  bool stopped = false;

  Impl(ApiOptions o, IngestWriter* w, Metrics* m);

  bool CheckRunToken(const std::string& id, std::string_view token);

  // Submits a write whose result is a core::Result<T>; `then` gets it after
  // COMMIT (on the writer thread) and replies. Commit failure → error reply
  // (a storage failure: 503 storage_unavailable); full queue → 503. While
  // storage is failing (IngestWriter::degraded) writes are refused at once
  // with 503 storage_unavailable: the writer's probe finds out when it works.
  template <typename T, typename Op, typename Then>
  void SubmitWrite(const Reply& reply, std::size_t samples, Op op, Then then) {
    if (writer->degraded()) return reply(Response::StorageUnavailable(writer->health().kind));
    const bool queued = server::SubmitWrite<T>(
        *writer, std::move(op),
        [reply, then = std::move(then)](core::Result<T> result) mutable {
          try {
            // op's result after COMMIT, or the commit's error; every `then`
            // answers an error with Response::FromError.
            then(std::move(result), reply);
          } catch (const std::exception& e) {
            spdlog::error("api: completion failed: {}", e.what());
            reply(Response::Error(core::ErrorCode::kInternal, "internal error"));
          }
        },
        samples);
    if (!queued) reply(QueueFull());
  }

  // SubmitWrite of a change and its audit entry in one write scope of one
  // writer job: `op` is op(Store&) or op(Store&, AuditChange&) → Result<T>;
  // when it fails, or the entry cannot be written, nothing of either is
  // kept. `then` as for SubmitWrite. Every write of the API goes through
  // here (README.md, "Users, roles and the audit trail", lists the actions).
  template <typename T, typename Op, typename Then>
  void SubmitAudited(const Reply& reply, Identity who, std::string action, std::string target,
                     Op op, Then then) {
    SubmitWrite<T>(
        reply, 0,
        [who = std::move(who), action = std::move(action), target = std::move(target),
         op = std::move(op)](Store& s) mutable -> core::Result<T> {
          auto scope = s.BeginWrite();
          if (!scope) return scope.error();
          AuditChange change{target};
          core::Result<T> r = [&]() -> core::Result<T> {
            if constexpr (std::is_invocable_v<Op&, Store&, AuditChange&>) {
              return op(s, change);
            } else {
              return op(s);
            }
          }();
          if (!r) return r;  // the scope undoes whatever op wrote
          if (auto a = Audit(s, who, action, change.target, change.before, change.after); !a)
            return a.error();
          if (auto c = scope.value().Commit(); !c) return c.error();
          return r;
        },
        std::move(then));
  }
  template <typename T, typename Op, typename Then>
  void SubmitAudited(const Reply& reply, const Request& req, std::string action, std::string target,
                     Op op, Then then) {
    SubmitAudited<T>(reply, Who(req), std::move(action), std::move(target), std::move(op),
                     std::move(then));
  }

  // RouterOptions::resolve_identity: the API key of `token` unless unknown or
  // revoked; its last_used_at is written (a writer job, not waited for) at
  // most once per kKeyTouchInterval.
  std::optional<Identity> ResolveKey(std::string_view token);
  static constexpr auto kKeyTouchInterval = std::chrono::seconds(60);
  std::mutex key_touch_mu;
  std::unordered_map<std::int64_t, std::chrono::steady_clock::time_point> key_touched;

  static std::optional<std::int64_t> Id(const PathParams& p, const char* name);

  void Add(std::string method, std::string pattern, Auth auth, std::string summary, Handler h,
           std::vector<std::string> query = {}, std::vector<std::string> types = {},
           int success = 200, std::string response_type = "application/json");

  // Runs `work` on the worker pool, under the bound shared with the fits
  // (503 "busy" beyond max_pending_fits). `work` replies.
  template <typename F>
  void PostToPool(const Reply& reply, const char* what, F work) {
    if (pending_fits.fetch_add(1) >= options.max_pending_fits || stopping.load()) {
      pending_fits.fetch_sub(1);
      Response r = Response::Error(core::ErrorCode::kBusy,
                                   "too many fits and reports in progress; retry later");
      r.headers.emplace_back("Retry-After", "5");
      return reply(std::move(r));
    }
    boost::asio::post(pool, [this, reply, what, work = std::move(work)]() mutable {
      struct Done {
        std::atomic<std::size_t>& n;
        ~Done() { n.fetch_sub(1); }
      } done{pending_fits};
      try {
        work();
      } catch (const std::exception& e) {
        spdlog::error("api: {} failed: {}", what, e.what());
        reply(Response::Error(core::ErrorCode::kInternal, "internal error"));
      }
    });
  }

  // idempotency.cc: `h` behind the Idempotency-Key header. Without the
  // header: h. With it: the stored answer of the first request with that key
  // on the same route (method and path) within 24 h — its status and body,
  // with Idempotent-Replayed: true — when the body is the same (SHA-256),
  // 422 idempotency_conflict when it is not, 409 already_exists with
  // Retry-After while the first is still running; else h, and a 2xx answer
  // of h is kept (schema 0008) before it is sent. Errors are not kept.
  Handler Idempotent(Handler h);

  // api.cc: the route table, health, metrics, OpenAPI, the run cache.
  void AddRoutes();
  // openapi_docs.cc: the OpenAPI documentation of every route.
  void DescribeRoutes();
  void Healthz(Request&, const PathParams&, Reply reply);
  void Readyz(Request&, const PathParams&, Reply reply);
  void MetricsText(Request&, const PathParams&, Reply reply);  // run_metrics.cc
  void RenderRunMetrics(std::string& out);
  void DisplayConfig(Request&, const PathParams&, Reply reply);
  void OpenApiDoc(Request&, const PathParams&, Reply reply);
  // The run's JSON; `stalls_at` (optional) gets RunStream::stalls_at (the
  // live stream re-sends the run when it passes).
  core::Result<std::string> RunBody(std::int64_t id, std::optional<double>* stalls_at = nullptr);
  core::Result<int> MaxPoints(const Request& req) const;

  // tables.cc
  void CreateTable(Request& req, const PathParams&, Reply reply);
  void RotateTableToken(Request&, const PathParams& p, Reply reply);
  void ListTables(Request&, const PathParams&, Reply reply);

  // runs.cc
  void CreateRun(Request& req, const PathParams&, Reply reply);
  void ListRuns(Request& req, const PathParams&, Reply reply);
  core::Result<json> RunWithSchedule(StoreReader& r, const RunInfo& run,
                                     RunStream* stream_out = nullptr);
  // The run's stream now (storage/run_activity.h, the configured stall rule).
  RunStream StreamOf(const RunInfo& run) const;
  void GetRun(Request&, const PathParams& p, Reply reply);
  void FinishRun(Request& req, const PathParams& p, Reply reply);
  void GetGaps(Request& req, const PathParams& p, Reply reply);

  // lifecycle.cc
  double RetentionSeconds() const { return options.deleted_retention_days * 86400.0; }
  // Runs a lifecycle action `op(Store&, run_id, change)` as one writer job
  // and answers {"id", "status", "lifecycle"} read back on the writer.
  template <typename Op>
  void RunAction(const Request& req, const PathParams& p, Reply reply, std::string action, Op op);
  void PatchRun(Request& req, const PathParams& p, Reply reply);
  void ArchiveRun(Request& req, const PathParams& p, Reply reply);
  void DeleteRun(Request& req, const PathParams& p, Reply reply);
  void RestoreRun(Request& req, const PathParams& p, Reply reply);
  void PostNote(Request& req, const PathParams& p, Reply reply);
  void ListNotes(Request& req, const PathParams& p, Reply reply);
  void DeleteNote(Request& req, const PathParams& p, Reply reply);

  // samples.cc
  void PostSamples(Request& req, const PathParams& p, Reply reply);
  void GetSamples(Request& req, const PathParams& p, Reply reply);
  Response CsvStream(std::int64_t run_id, TimeRange range);

  // live.cc
  void LiveRun(Request& req, const PathParams& p, Reply reply);
  Response LiveStream(std::int64_t run_id, double after, int max_points);

  // fits.cc
  void PostFit(Request& req, const PathParams& p, Reply reply);
  void RunFit(const Identity& who, std::int64_t run_id, core::Method method,
              std::optional<double> fit_from, std::optional<double> fit_to,
              std::optional<double> eval_from, std::optional<double> eval_to, const Reply& reply);
  void ListFits(Request&, const PathParams& p, Reply reply);
  core::Result<FitRecord> LoadFit(const PathParams& p);
  void GetFit(Request&, const PathParams& p, Reply reply);
  static json ResidualSeries(const std::optional<ResidualArrays>& r, int n);
  // The stored figure-series text of fit {fid} (store.h GetFitSeries).
  core::Result<std::string> LoadFitSeries(const PathParams& p);
  void GetResiduals(Request& req, const PathParams& p, Reply reply);
  void GetFitSeries(Request& req, const PathParams& p, Reply reply);

  // profiles.cc
  static json ProfileJson(const AcceptanceProfile& p);
  void ListProfiles(Request&, const PathParams&, Reply reply);
  void PutProfile(Request& req, const PathParams& p, Reply reply);

  // gyros.cc
  void GetGyro(Request&, const PathParams& p, Reply reply);
  void GetGyroHistory(Request& req, const PathParams& p, Reply reply);
  // models.cc: the gyro models and their fleet control charts (reports/model_spc.h).
  void ListModels(Request&, const PathParams&, Reply reply);
  void GetModelSpc(Request& req, const PathParams& p, Reply reply);

  // reports.cc
  static Response ReportResponse(int status, const ReportRecord& rec, const std::string& report);
  void PostReport(Request& req, const PathParams&, Reply reply);
  void ListReports(Request& req, const PathParams&, Reply reply);
  void GetReport(Request&, const PathParams& p, Reply reply);
  void GetRunReport(const PathParams& p, Reply reply, bool html);

  // keys.cc: named API keys (storage/api_keys.h), admin only.
  void CreateKey(Request& req, const PathParams&, Reply reply);
  void ListKeys(Request&, const PathParams&, Reply reply);
  void RevokeKey(Request& req, const PathParams& p, Reply reply);

  // audit.cc: the audit log, and QA sign-offs.
  void ListAuditLog(Request& req, const PathParams&, Reply reply);
  void PostSignoff(Request& req, const PathParams& p, Reply reply);
  void ListRunSignoffs(Request&, const PathParams& p, Reply reply);

  // compare.cc: runs or gyros side by side (api/compare.h).
  void GetCompare(Request& req, const PathParams&, Reply reply);
};

}  // namespace servodrift::server
