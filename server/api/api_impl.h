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
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

#include "api/api.h"
#include "core/error_code.h"
#include "core/identification.h"
#include "metrics/metrics.h"
#include "net/router.h"
#include "storage/ingest_writer.h"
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

// Key numbers of a stored fit (for lists and the gyro history).
json FitSummary(const FitRecord& f);

// The "angle_unit" of a table or run body: the unit its samples are sent in.
core::Result<AngleUnit> ParseAngleUnitField(const json& u);

// A decimated range as GET …/samples and the live stream's samples event
// send it: {t, theta_x, theta_y, source_count, decimated}.
json DecimatedJson(const DecimatedSeries& d);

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
  };
  static constexpr auto kRunCacheTtl = std::chrono::seconds(1);
  static constexpr std::size_t kRunCacheMaxEntries = 4096;
  std::mutex run_cache_mu;
  std::unordered_map<std::int64_t, CachedRun> run_cache;  // by run id
  std::atomic<std::size_t> pending_fits{0};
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

  // api.cc: the route table, health, metrics, OpenAPI, the run cache.
  void AddRoutes();
  void Healthz(Request&, const PathParams&, Reply reply);
  void Readyz(Request&, const PathParams&, Reply reply);
  void MetricsText(Request&, const PathParams&, Reply reply);
  void OpenApiDoc(Request&, const PathParams&, Reply reply);
  core::Result<std::string> RunBody(std::int64_t id);
  core::Result<int> MaxPoints(const Request& req) const;

  // tables.cc
  void CreateTable(Request& req, const PathParams&, Reply reply);
  void RotateTableToken(Request&, const PathParams& p, Reply reply);
  void ListTables(Request&, const PathParams&, Reply reply);

  // runs.cc
  void CreateRun(Request& req, const PathParams&, Reply reply);
  void ListRuns(Request& req, const PathParams&, Reply reply);
  core::Result<json> RunWithSchedule(StoreReader& r, const RunInfo& run);
  void GetRun(Request&, const PathParams& p, Reply reply);
  void FinishRun(Request& req, const PathParams& p, Reply reply);
  void GetGaps(Request& req, const PathParams& p, Reply reply);

  // samples.cc
  void PostSamples(Request& req, const PathParams& p, Reply reply);
  void GetSamples(Request& req, const PathParams& p, Reply reply);
  Response CsvStream(std::int64_t run_id, TimeRange range);

  // live.cc
  void LiveRun(Request& req, const PathParams& p, Reply reply);
  Response LiveStream(std::int64_t run_id, double after, int max_points);

  // fits.cc
  void PostFit(Request& req, const PathParams& p, Reply reply);
  void RunFit(std::int64_t run_id, core::Method method, std::optional<double> fit_from,
              std::optional<double> fit_to, std::optional<double> eval_from,
              std::optional<double> eval_to, const Reply& reply);
  void ListFits(Request&, const PathParams& p, Reply reply);
  core::Result<FitRecord> LoadFit(const PathParams& p);
  void GetFit(Request&, const PathParams& p, Reply reply);
  static json ResidualSeries(const json& s, int n);
  core::Result<json> LoadFitSeries(const PathParams& p);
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
};

}  // namespace servodrift::server
