// HTTP API handlers (see api/api.h; the routes in server/ARCHITECTURE.md).
#include "api/api.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/post.hpp>
#include <boost/asio/thread_pool.hpp>
#include <charconv>
#include <chrono>
#include <cmath>
#include <exception>
#include <future>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "api/gyro_history.h"
#include "campaigns/campaign_schedule.h"
#include "campaigns/scheduler.h"
#include "campaigns/stored_window_fit.h"
#include "campaigns/window_fit.h"
#include "core/campaign.h"
#include "metrics/metrics.h"
#include "net/static_files.h"
#include "reports/fit_format.h"
#include "reports/report_builder.h"
#include "reports/report_from_store.h"
#include "storage/ingest_writer.h"
#include "storage/migrations.h"
#include "storage/store.h"
#include "storage/store_access.h"
#include "wire/csv.h"
#include "wire/ingest_protocol.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr std::size_t kMaxListedRejects = 100;
constexpr std::size_t kCsvChunkBytes = 256 * 1024;
constexpr double kSecondsPerHour = 3600.0;
constexpr double kWindowTolS = 1e-6;  // eval.from must meet fit.to within 1 µs

json ParseOrEmpty(const std::string& text) { return ParseOr(text, json::object()); }

// A 400 answer: `code` is one HttpStatusForError maps to 400.
Response BadRequest(core::ErrorCode code, const std::string& message) {
  return Response::Error(code, message);
}

Response QueueFull() {
  Response r =
      Response::Error(core::ErrorCode::kQueueFull, "the ingest queue is full; retry shortly");
  r.headers.emplace_back("Retry-After", "1");
  return r;
}

core::Result<json> ParseJsonObject(const std::string& body) {
  json j = json::parse(body, nullptr, false);
  if (j.is_discarded())
    return core::Error{core::ErrorCode::kBadJson, "request body is not valid JSON"};
  if (!j.is_object())
    return core::Error{core::ErrorCode::kBadJson, "request body must be a JSON object"};
  return j;
}

std::optional<std::int64_t> ParseInt(std::string_view s) {
  std::int64_t v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size()) return std::nullopt;
  return v;
}

std::optional<double> ParseDouble(std::string_view s) {
  double v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

// Optional numeric query parameter; error names it.
core::Result<std::optional<double>> QueryDouble(const Request& req, const char* name) {
  auto v = req.Query(name);
  if (!v || v->empty()) return std::optional<double>();
  auto d = ParseDouble(*v);
  if (!d) return core::Error{core::ErrorCode::kBadParam, std::string(name) + ": expected a number"};
  return std::optional<double>(*d);
}

core::Result<std::optional<std::int64_t>> QueryInt(const Request& req, const char* name) {
  auto v = req.Query(name);
  if (!v || v->empty()) return std::optional<std::int64_t>();
  auto d = ParseInt(*v);
  if (!d)
    return core::Error{core::ErrorCode::kBadParam, std::string(name) + ": expected an integer"};
  return std::optional<std::int64_t>(*d);
}

// Key numbers of a stored fit (for lists and the gyro history).
json FitSummary(const FitRecord& f) {
  const json r = ParseOrEmpty(f.result_json);
  return {{"id", f.id},
          {"run_id", f.run_id},
          {"method", f.method},
          {"trigger", f.trigger},
          {"window_key", f.window_key ? json(*f.window_key) : json(nullptr)},
          {"status", f.status},
          {"current", f.current},
          {"fit", {{"from", Num(f.fit_from)}, {"to", Num(f.fit_to)}}},
          {"eval", {{"from", Num(f.eval_from)}, {"to", Num(f.eval_to)}}},
          {"created_at", Num(f.created_at)},
          {"stale", f.stale},
          {"verdict", At(r, {"verdict", "result"})},
          {"residual_std_inner_arcsec", At(r, {"residuals", "inner", "std_arcsec"})},
          {"residual_std_outer_arcsec", At(r, {"residuals", "outer", "std_arcsec"})},
          {"omega_d_over_sidereal", At(r, {"model", "omega_d_over_sidereal"})},
          {"alpha1_deg_per_h", At(r, {"model", "inner", "alpha1_deg_per_h"})},
          {"beta1_deg_per_h", At(r, {"model", "outer", "beta1_deg_per_h"})},
          {"a0_deg_per_h", At(r, {"drift", "a0_deg_per_h"})},
          {"b0_deg_per_h", At(r, {"drift", "b0_deg_per_h"})},
          {"warnings", r.contains("warnings") && r["warnings"].is_array() ? r["warnings"].size()
                                                                          : std::size_t{0}}};
}

// The "angle_unit" of a table or run body: the unit its samples are sent in.
core::Result<AngleUnit> ParseAngleUnitField(const json& u) {
  if (u.is_string()) {
    if (auto unit = ParseAngleUnit(u.get<std::string>())) return *unit;
  }
  return core::Error{core::ErrorCode::kInvalidArgument,
                     R"(angle_unit: expected "deg", "rad" or "arcsec" (the unit the samples )"
                     "are sent in)"};
}

// A run as the API shows it. `schedule` is RunScheduleJson (null when not
// computed); its stage replaces the plan-only RunStage.
json RunToJson(const RunInfo& r, json schedule = nullptr) {
  const json stage = schedule.is_object() ? schedule["stage"] : json(std::string(RunStage(r)));
  return {{"id", r.id},
          {"gyro", {{"serial", r.gyro_serial}, {"model", r.gyro_model}}},
          {"table", {{"id", r.table_id}, {"name", r.table_name}, {"latitude_deg", r.latitude_deg}}},
          {"plan", ParseOrEmpty(r.plan_json)},
          {"limits", ParseOrEmpty(r.limits_json)},
          {"metadata", ParseOrEmpty(r.metadata_json)},
          {"angle_unit", AngleUnitName(r.angle_unit)},
          {"status", std::string(RunStatusName(r.status))},
          {"stage", stage},
          {"schedule", std::move(schedule)},
          {"created_at", Num(r.created_at)},
          {"finished_at", Num(r.finished_at)},
          {"samples", r.samples},
          {"first_t", Num(r.first_t)},
          {"last_t", Num(r.last_t)},
          {"coverage", Num(r.coverage)},
          {"latest_fit", r.latest_fit ? FitSummary(*r.latest_fit) : json(nullptr)},
          {"verdict", r.latest_fit ? FitSummary(*r.latest_fit)["verdict"] : json(nullptr)}};
}

// A decimated range as GET …/samples and the live stream's samples event
// send it: {t, theta_x, theta_y, source_count, decimated}.
json DecimatedJson(const DecimatedSeries& d) {
  return {{"t", d.points.t_s},
          {"theta_x", d.points.theta_x_deg},
          {"theta_y", d.points.theta_y_deg},
          {"source_count", d.source_count},
          {"decimated", d.decimated}};
}

// "t,theta_x,theta_y" row as FormatSamplesCsv writes it (t 6 decimals, angles
// 9, std::to_chars fixed).
void AppendCsvRow(std::string& out, const Sample& s) {
  char buf[96];
  char* p = buf;
  char* end = buf + sizeof buf;
  p = std::to_chars(p, end, s.t_s, std::chars_format::fixed, 6).ptr;
  *p++ = ',';
  p = std::to_chars(p, end, s.theta_x_deg, std::chars_format::fixed, 9).ptr;
  *p++ = ',';
  p = std::to_chars(p, end, s.theta_y_deg, std::chars_format::fixed, 9).ptr;
  *p++ = '\n';
  out.append(buf, p);
}

std::string MediaType(std::string_view content_type) {
  std::string m(content_type.substr(0, content_type.find(';')));
  while (!m.empty() && m.back() == ' ') m.pop_back();
  for (char& c : m) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return m;
}

}  // namespace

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

  Impl(ApiOptions o, IngestWriter* w, Metrics* m)
      : options(std::move(o)),
        writer(w),
        metrics(m != nullptr ? m : &own_metrics),
        readers(w),
        router(RouterOptions{options.admin_token, options.read_token,
                             [this](const std::string& id, std::string_view token) {
                               return CheckRunToken(id, token);
                             },
                             metrics, options.auth_limiter}),
        pool(static_cast<std::size_t>(std::max(1, options.fit_threads))) {
    AddRoutes();
  }

  bool CheckRunToken(const std::string& id, std::string_view token) {
    auto run = ParseInt(id);
    if (!run) return false;
    auto ok = readers.With([&](StoreReader& r) { return r.CheckRunToken(*run, token); });
    return ok.ok() && ok.value();
  }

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

  static std::optional<std::int64_t> Id(const PathParams& p, const char* name) {
    auto it = p.find(name);
    return it == p.end() ? std::nullopt : ParseInt(it->second);
  }

  void Add(std::string method, std::string pattern, Auth auth, std::string summary, Handler h,
           std::vector<std::string> query = {}, std::vector<std::string> types = {},
           int success = 200, std::string response_type = "application/json") {
    router.Add(Route{std::move(method), std::move(pattern), auth, std::move(summary), std::move(h),
                     std::move(query), std::move(types), std::move(response_type), success});
  }

  // ------------------------------------------------------------ routes ---

  void AddRoutes() {
#define SD_BIND(fn) [this](Request& q, const PathParams& p, Reply r) { fn(q, p, std::move(r)); }
    Add("GET", "/healthz", Auth::kOpen, "Liveness: the process is up", SD_BIND(Healthz));
    Add("GET", "/readyz", Auth::kOpen, "Readiness: database open and migrations applied",
        SD_BIND(Readyz));
    Add("GET", "/metrics", Auth::kRead, "Prometheus metrics", SD_BIND(MetricsText), {}, {}, 200,
        "text/plain");
    Add("GET", "/api/v1/openapi.json", Auth::kOpen, "This OpenAPI document", SD_BIND(OpenApiDoc));
    Add("POST", "/api/v1/tables", Auth::kAdmin,
        "Create a servo table (returns its ingest token). Body: {name, latitude_deg, "
        "angle_unit?: deg | rad | arcsec (the default unit of its runs' samples)}",
        SD_BIND(CreateTable), {}, {"application/json"}, 201);
    Add("GET", "/api/v1/tables", Auth::kRead, "List servo tables", SD_BIND(ListTables));
    Add("POST", "/api/v1/tables/{name}/token", Auth::kAdmin,
        "Rotate a table's ingest token (returns the new one; the old one stops working)",
        SD_BIND(RotateTableToken));
    Add("POST", "/api/v1/runs", Auth::kAdmin,
        "Create a run (returns its ingest token). Body: {gyro, table, gyro_model?, plan?: "
        "{warmup_h: hours | \"auto\", warmup_max_h: hours (with \"auto\" only, required), "
        "fit_h, eval_h, min_coverage, rolling}, angle_unit?: deg | rad | arcsec (the unit the "
        "samples are sent in, default the table's; stored in degrees), limits?, metadata?}",
        SD_BIND(CreateRun), {}, {"application/json"}, 201);
    Add("GET", "/api/v1/runs", Auth::kRead, "List runs with stage and latest verdict",
        SD_BIND(ListRuns), {"gyro", "table", "status", "limit", "cursor"});
    Add("GET", "/api/v1/runs/{id}", Auth::kRead, "One run: status, samples, coverage, latest fit",
        SD_BIND(GetRun));
    Add("GET", "/api/v1/runs/{id}/live", Auth::kRead,
        "Server-Sent Events: new samples (min/max decimated) and run updates as they commit",
        SD_BIND(LiveRun), {"after", "max_points"}, {}, 200, "text/event-stream");
    Add("POST", "/api/v1/runs/{id}/finish", Auth::kAdmin, "Finish (or abort) a run",
        SD_BIND(FinishRun), {}, {"application/json"});
    Add("POST", "/api/v1/runs/{id}/samples", Auth::kRunToken,
        "Ingest samples (CSV or NDJSON); duplicates counted, conflicts and bad lines rejected",
        SD_BIND(PostSamples), {}, {"text/csv", "application/x-ndjson"});
    Add("GET", "/api/v1/runs/{id}/samples", Auth::kRead,
        "Samples of a time range, min/max decimated, or the full range as streamed CSV",
        SD_BIND(GetSamples), {"from", "to", "max_points", "format"});
    Add("GET", "/api/v1/runs/{id}/gaps", Auth::kRead,
        "Holes of a run: consecutive stored samples more than 1.5 typical intervals apart",
        SD_BIND(GetGaps), {"max_gaps"});
    Add("POST", "/api/v1/runs/{id}/fits", Auth::kAdmin,
        "Fit the drift model on a window (worker pool); returns the fit JSON", SD_BIND(PostFit), {},
        {"application/json"}, 201);
    Add("GET", "/api/v1/runs/{id}/fits", Auth::kRead, "Fits of a run", SD_BIND(ListFits));
    Add("GET", "/api/v1/fits/{fid}", Auth::kRead, "One fit", SD_BIND(GetFit));
    Add("GET", "/api/v1/fits/{fid}/residuals", Auth::kRead,
        "Evaluation-window residuals of a fit, min/max decimated", SD_BIND(GetResiduals),
        {"max_points"});
    Add("GET", "/api/v1/fits/{fid}/series", Auth::kRead,
        "Figure data of a fit: days 2-3 recorded, the fitted nominal curve, day-3 residuals",
        SD_BIND(GetFitSeries), {"max_points"});
    Add("GET", "/api/v1/profiles", Auth::kRead, "Acceptance profiles (limits per gyro model)",
        SD_BIND(ListProfiles));
    Add("PUT", "/api/v1/profiles/{model}", Auth::kAdmin,
        "Set a gyro model's acceptance limits (used by runs that name none)", SD_BIND(PutProfile),
        {}, {"application/json"});
    Add("GET", "/api/v1/gyros/{serial}", Auth::kRead,
        "A gyro's runs and their fits' key numbers over time", SD_BIND(GetGyro));
    Add("GET", "/api/v1/gyros/{serial}/history", Auth::kRead,
        "A gyro's history per coefficient: campaign points, run-to-run repeatability, aging trend",
        SD_BIND(GetGyroHistory), {"alpha", "slope_limit", "jump_limit"});
    // Acceptance reports.
    Add("POST", "/api/v1/reports", Auth::kAdmin,
        "Make and store a report of the campaigns evaluated in [since, until) (worker pool)",
        SD_BIND(PostReport), {}, {"application/json"}, 201);
    Add("GET", "/api/v1/reports", Auth::kRead, "Stored reports, newest first, with summary counts",
        SD_BIND(ListReports), {"limit"});
    // The router matches whole segments, so "/api/v1/reports/{id}.html" is
    // this route with an id ending in ".html" (see GetReport).
    Add("GET", "/api/v1/reports/{id}", Auth::kRead,
        "One stored report as JSON; with the id written {id}.html its self-contained HTML page",
        SD_BIND(GetReport));
    Add("GET", "/api/v1/runs/{id}/report", Auth::kRead,
        "Report of one run's current campaign result (generated on request, not stored)",
        [this](Request&, const PathParams& p, Reply r) { GetRunReport(p, std::move(r), false); });
    Add(
        "GET", "/api/v1/runs/{id}/report.html", Auth::kRead,
        "The run's report as a self-contained HTML page (generated on request, not stored)",
        [this](Request&, const PathParams& p, Reply r) { GetRunReport(p, std::move(r), true); }, {},
        {}, 200, "text/html");
#undef SD_BIND
  }

  void Healthz(Request&, const PathParams&, Reply reply) {
    reply(Response::Json(200, {{"status", "ok"}}));
  }

  void Readyz(Request&, const PathParams&, Reply reply) {
    if (const StorageHealth h = writer->health(); h.degraded) {
      // The kind only: SQLite's message (logged) may quote SQL.
      Response r =
          Response::Error(core::ErrorCode::kNotReady,
                          "storage failing (" + h.kind + ") since " + UtcIso8601(h.since_s) +
                              "; writes are refused or retried, nothing is acked");
      r.headers.emplace_back("Retry-After", "5");
      return reply(std::move(r));
    }
    auto v = readers.With([](StoreReader& r) { return r.SchemaVersion(); });
    if (!v) return reply(Response::Error(core::ErrorCode::kNotReady, v.error().message));
    if (*v != LatestSchemaVersion()) {
      return reply(Response::Error(core::ErrorCode::kNotReady,
                                   "schema version " + std::to_string(*v) + ", expected " +
                                       std::to_string(LatestSchemaVersion())));
    }
    reply(Response::Json(200, {{"status", "ready"}, {"schema_version", *v}}));
  }

  void MetricsText(Request&, const PathParams&, Reply reply) {
    reply(Response::Text(200, metrics->RenderPrometheus(), "text/plain; version=0.0.4"));
  }

  void OpenApiDoc(Request&, const PathParams&, Reply reply) {
    reply(Response::Json(200, router.OpenApi("servodrift", SERVODRIFT_VERSION)));
  }

  void CreateTable(Request& req, const PathParams&, Reply reply) {
    auto body = ParseJsonObject(req.body);
    if (!body) return reply(Response::FromError(body.error()));
    const json& b = *body;
    if (!b.contains("name") || !b["name"].is_string()) {
      return reply(BadRequest(core::ErrorCode::kInvalidArgument, "name: expected a string"));
    }
    if (!b.contains("latitude_deg") || !b["latitude_deg"].is_number()) {
      return reply(
          BadRequest(core::ErrorCode::kInvalidArgument, "latitude_deg: expected a number"));
    }
    std::string name = b["name"].get<std::string>();
    const double lat = b["latitude_deg"].get<double>();
    AngleUnit unit = AngleUnit::kDeg;
    if (b.contains("angle_unit")) {
      auto parsed = ParseAngleUnitField(b["angle_unit"]);
      if (!parsed) return reply(BadRequest(parsed.error().code, parsed.error().message));
      unit = *parsed;
    }
    SubmitWrite<CreatedTable>(
        reply, 0, [name, lat, unit](Store& s) { return s.CreateTable(name, lat, unit); },
        [](core::Result<CreatedTable> t, const Reply& r) {
          if (!t) return r(Response::FromError(t.error()));
          r(Response::Json(201,
                           {{"id", t->id}, {"name", t->name}, {"ingest_token", t->ingest_token}}));
        });
  }

  // POST /api/v1/tables/{name}/token: a new ingest token for the table. The
  // old one is refused by every hello checked after the commit (hellos are
  // serialised with writes on the writer); streams that already said hello
  // go on until they close, since a token is checked only at the hello.
  void RotateTableToken(Request&, const PathParams& p, Reply reply) {
    auto it = p.find("name");
    if (it == p.end()) return reply(Response::Error(core::ErrorCode::kNotFound, "no such table"));
    std::string name = it->second;
    SubmitWrite<std::string>(
        reply, 0, [name](Store& s) { return s.RotateTableToken(name); },
        [name](core::Result<std::string> t, const Reply& r) {
          if (!t) return r(Response::FromError(t.error()));
          r(Response::Json(200, {{"table", name}, {"token", *t}}));
        });
  }

  void ListTables(Request&, const PathParams&, Reply reply) {
    auto tables = readers.With([](StoreReader& r) { return r.ListTables(); });
    if (!tables) return reply(Response::FromError(tables.error()));
    json out = json::array();
    for (const TableInfo& t : *tables) {
      out.push_back({{"id", t.id},
                     {"name", t.name},
                     {"latitude_deg", t.latitude_deg},
                     {"angle_unit", AngleUnitName(t.angle_unit)},
                     {"created_at", Num(t.created_at)}});
    }
    reply(Response::Json(200, {{"tables", out}}));
  }

  void CreateRun(Request& req, const PathParams&, Reply reply) {
    auto body = ParseJsonObject(req.body);
    if (!body) return reply(Response::FromError(body.error()));
    const json& b = *body;
    RunSpec spec;
    if (!b.contains("gyro") || !b["gyro"].is_string() || b["gyro"].get<std::string>().empty()) {
      return reply(
          BadRequest(core::ErrorCode::kInvalidArgument, "gyro: expected a serial number (string)"));
    }
    if (!b.contains("table") || !b["table"].is_string()) {
      return reply(
          BadRequest(core::ErrorCode::kInvalidArgument, "table: expected a table name (string)"));
    }
    spec.gyro_serial = b["gyro"].get<std::string>();
    spec.table_name = b["table"].get<std::string>();
    if (b.contains("gyro_model")) {
      if (!b["gyro_model"].is_string()) {
        return reply(
            BadRequest(core::ErrorCode::kInvalidArgument, "gyro_model: expected a string"));
      }
      spec.gyro_model = b["gyro_model"].get<std::string>();
    }
    if (b.contains("plan")) {
      // Validation and the warmup_h "auto" option: campaigns/campaign_schedule.h.
      auto plan = ParseRunPlan(b["plan"]);
      if (!plan) return reply(BadRequest(plan.error().code, plan.error().message));
      spec.plan = *plan;
    }
    if (b.contains("angle_unit")) {
      auto unit = ParseAngleUnitField(b["angle_unit"]);
      if (!unit) return reply(BadRequest(unit.error().code, unit.error().message));
      spec.angle_unit = *unit;
    }
    if (b.contains("limits")) {
      auto l = ParseLimits(b["limits"]);
      if (!l) return reply(Response::FromError(l.error()));
      spec.limits_json = b["limits"].dump();
    }
    if (b.contains("metadata")) {
      if (!b["metadata"].is_object()) {
        return reply(BadRequest(core::ErrorCode::kInvalidArgument, "metadata: expected an object"));
      }
      spec.metadata_json = b["metadata"].dump();
    }
    SubmitWrite<CreatedRun>(
        reply, 0, [spec = std::move(spec)](Store& s) { return s.CreateRun(spec); },
        [](core::Result<CreatedRun> run, const Reply& r) {
          if (!run) return r(Response::FromError(run.error()));
          r(Response::Json(201, {{"id", run->id}, {"ingest_token", run->ingest_token}}));
        });
  }

  void ListRuns(Request& req, const PathParams&, Reply reply) {
    RunFilter f;
    if (auto g = req.Query("gyro")) f.gyro_serial = *g;
    if (auto t = req.Query("table")) f.table_name = *t;
    if (auto s = req.Query("status"); s && !s->empty()) {
      f.status = ParseRunStatus(*s);
      if (!f.status) {
        return reply(
            BadRequest(core::ErrorCode::kBadParam, "status: expected active, finished or aborted"));
      }
    }
    auto limit = QueryInt(req, "limit");
    auto cursor = QueryInt(req, "cursor");
    if (!limit) return reply(Response::FromError(limit.error()));
    if (!cursor) return reply(Response::FromError(cursor.error()));
    if (*limit) f.limit = static_cast<int>(std::clamp<std::int64_t>(**limit, 1, 1000));
    f.cursor = *cursor;
    auto out = readers.With([&](StoreReader& r) -> core::Result<json> {
      auto page = r.ListRuns(f);
      if (!page) return page.error();
      json runs = json::array();
      for (const RunInfo& run : page->runs) {
        auto j = RunWithSchedule(r, run);
        if (!j) return j.error();
        runs.push_back(std::move(j).value());
      }
      return json{{"runs", std::move(runs)},
                  {"next_cursor", page->next_cursor ? json(*page->next_cursor) : json(nullptr)}};
    });
    if (!out) return reply(Response::FromError(out.error()));
    reply(Response::Json(200, *out));
  }

  // A run with its campaign schedule (stage, progress, windows), its window
  // results read on `r`.
  core::Result<json> RunWithSchedule(StoreReader& r, const RunInfo& run) {
    auto results = r.ListWindowResults(run.id);
    if (!results) return results.error();
    std::optional<double> rate;
    if (options.scheduler != nullptr) rate = options.scheduler->DataRate(run.id);
    return RunToJson(run, RunScheduleJson(run, *results, rate));
  }

  // GET /api/v1/runs/{id}, the most polled route (dashboards, scripts): an
  // answer built from the database is reused while no write has been
  // committed since (IngestWriter::generation) and it is younger than
  // kRunCacheTtl (the schedule's ETA moves with wall time).
  void GetRun(Request&, const PathParams& p, Reply reply) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    auto body = RunBody(*id);
    if (!body) return reply(Response::FromError(body.error()));
    reply(Response::Text(200, std::move(body).value(), "application/json"));
  }

  // The JSON of GET /api/v1/runs/{id}, reused while no write has committed
  // since it was built (and for at most kRunCacheTtl: the schedule's ETA
  // moves with the clock).
  core::Result<std::string> RunBody(std::int64_t id) {
    const std::uint64_t generation = writer->generation();  // before the read
    const auto now = std::chrono::steady_clock::now();
    {
      std::lock_guard lock(run_cache_mu);
      auto it = run_cache.find(id);
      if (it != run_cache.end() && it->second.generation == generation &&
          now - it->second.built < kRunCacheTtl) {
        return it->second.body;
      }
    }
    auto out = readers.With([&](StoreReader& r) -> core::Result<json> {
      auto run = r.GetRun(id);
      if (!run) return run.error();
      return RunWithSchedule(r, *run);
    });
    if (!out) return out.error();
    std::string body = out->dump(-1, ' ', false, json::error_handler_t::replace);
    {
      std::lock_guard lock(run_cache_mu);
      if (run_cache.size() >= kRunCacheMaxEntries) run_cache.clear();
      run_cache[id] = CachedRun{generation, now, body};
    }
    return body;
  }

  // GET /api/v1/runs/{id}/live: Server-Sent Events, the
  // dashboard's live plot. Events:
  //   retry: 2000                        first, the client's reconnect delay
  //   event: run, data: GET /runs/{id}   at start and after a commit (≤ 1/s)
  //   event: samples, id: T, data: {t, theta_x, theta_y, source_count,
  //       decimated}                      the samples with t > the last sent,
  //                                       min/max decimated to max_points
  //   ": keep-alive"                      a comment after 15 s of silence
  // The stream starts after t = `after` (or the Last-Event-ID header, which
  // an EventSource sends when it reconnects); without either, after the
  // run's newest sample now. The session polls the producer every 250 ms;
  // it reads the store only when IngestWriter::generation() has moved (some
  // commit happened), so an idle stream costs one atomic load per poll.
  void LiveRun(Request& req, const PathParams& p, Reply reply) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    auto after = QueryDouble(req, "after");
    if (!after) return reply(Response::FromError(after.error()));
    auto n = MaxPoints(req);
    if (!n) return reply(Response::FromError(n.error()));
    std::optional<double> start = *after;
    if (const std::string_view last_id = req.Header("last-event-id"); !last_id.empty()) {
      start = ParseDouble(last_id);
      if (!start)
        return reply(BadRequest(core::ErrorCode::kBadParam, "Last-Event-ID: expected a time"));
    }
    // Unix seconds a sample can have (the store keys t in microseconds, so a
    // wild value must not reach the key conversion).
    constexpr double kMaxAbsT = 1e11;
    if (start && std::fabs(*start) > kMaxAbsT) {
      return reply(
          BadRequest(core::ErrorCode::kBadParam, "after / Last-Event-ID: not a plausible time"));
    }
    const std::int64_t run_id = *id;
    auto run = readers.With([&](StoreReader& r) { return r.GetRun(run_id); });
    if (!run) return reply(Response::FromError(run.error()));
    if (!start) start = run->last_t.value_or(-INFINITY);
    reply(LiveStream(run_id, *start, *n));
  }

  Response LiveStream(std::int64_t run_id, double after, int max_points) {
    using Clock = std::chrono::steady_clock;
    static constexpr auto kRunEvery = std::chrono::seconds(1);
    static constexpr auto kKeepAlive = std::chrono::seconds(15);
    struct State {
      double after;  // newest t sent
      bool started = false;
      std::uint64_t samples_gen = 0, run_gen = 0;  // generation last looked at
      Clock::time_point run_sent, last_write;
    };
    auto st = std::make_shared<State>();
    st->after = after;
    Response r;
    r.content_type = "text/event-stream";
    r.headers.emplace_back("Cache-Control", "no-cache");
    r.headers.emplace_back("X-Accel-Buffering", "no");  // nginx: pass events through at once
    r.stream_poll = std::chrono::milliseconds(250);
    r.stream = [this, st, run_id, max_points]() -> std::optional<std::string> {
      const auto now = Clock::now();
      const std::uint64_t gen = writer->generation();  // before the reads
      std::string out;
      if (!st->started) {
        st->started = true;
        st->samples_gen = st->run_gen = gen - 1;  // look once at the start
        out += "retry: 2000\n\n";
      }
      if (gen != st->samples_gen) {
        st->samples_gen = gen;
        TimeRange range;
        if (std::isfinite(st->after))
          range.from_s = static_cast<double>(TimeKeyUs(st->after) + 1) / 1e6;
        auto d =
            readers.With([&](StoreReader& rd) { return rd.Decimated(run_id, range, max_points); });
        if (!d) throw std::runtime_error("live samples: " + d.error().message);
        if (!d->points.t_s.empty()) {
          st->after = d->points.t_s.back();
          char id[64];
          std::snprintf(id, sizeof id, "%.6f", st->after);
          out += "event: samples\nid: ";
          out += id;
          out += "\ndata: " + DecimatedJson(*d).dump() + "\n\n";
        }
      }
      if (st->run_gen != gen &&
          (st->run_sent == Clock::time_point() || now - st->run_sent >= kRunEvery)) {
        auto body = RunBody(run_id);
        if (!body) throw std::runtime_error("live run: " + body.error().message);
        st->run_gen = gen;
        st->run_sent = now;
        out += "event: run\ndata: " + *body + "\n\n";
      }
      if (out.empty() && now - st->last_write >= kKeepAlive) out = ": keep-alive\n\n";
      if (!out.empty()) st->last_write = now;
      return out;
    };
    return r;
  }

  void FinishRun(Request& req, const PathParams& p, Reply reply) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    RunStatus status = RunStatus::kFinished;
    if (req.body.find_first_not_of(" \t\r\n") != std::string::npos) {
      auto body = ParseJsonObject(req.body);
      if (!body) return reply(Response::FromError(body.error()));
      if (body->contains("status")) {
        const json& s = (*body)["status"];
        auto parsed = s.is_string() ? ParseRunStatus(s.get<std::string>()) : std::nullopt;
        if (!parsed || *parsed == RunStatus::kActive) {
          return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                                  "status: expected finished or aborted"));
        }
        status = *parsed;
      }
    }
    const std::int64_t run_id = *id;
    SubmitWrite<std::monostate>(
        reply, 0, [run_id, status](Store& s) { return s.FinishRun(run_id, status); },
        [run_id, status, sched = options.scheduler](Status st, const Reply& r) {
          if (!st) return r(Response::FromError(st.error()));
          if (sched != nullptr) sched->Poke(run_id);  // the campaign window is now complete
          r(Response::Json(200, {{"id", run_id}, {"status", std::string(RunStatusName(status))}}));
        });
  }

  void PostSamples(Request& req, const PathParams& p, Reply reply) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    const std::string media = MediaType(req.Header("content-type"));
    ParsedBody parsed;
    if (media.empty() || media == "text/csv" || media == "text/plain") {
      parsed = ParseCsvBody(req.body);
    } else if (media == "application/x-ndjson" || media == "application/ndjson" ||
               media == "application/jsonl") {
      parsed = ParseNdjsonBody(req.body);
    } else {
      return reply(Response::Error(core::ErrorCode::kUnsupportedMediaType,
                                   "expected text/csv or application/x-ndjson, got " + media));
    }
    req.body.clear();
    req.body.shrink_to_fit();
    auto shared = std::make_shared<ParsedBody>(std::move(parsed));
    const std::int64_t run_id = *id;
    Metrics* m = metrics;
    SubmitWrite<InsertResult>(
        reply, shared->samples.size(),
        [run_id, shared](Store& s) {
          return s.InsertSamples(run_id, std::span<const Sample>(shared->samples));
        },
        [shared, m, run_id, sched = options.scheduler](core::Result<InsertResult> res,
                                                       const Reply& r) {
          if (!res) return r(Response::FromError(res.error()));
          if (sched != nullptr && res->accepted > 0) sched->Poke(run_id);
          std::vector<ParsedBody::Reject> rejects = std::move(shared->rejects);
          for (const auto* list : {&res->invalid, &res->conflicts}) {
            for (const RejectedSample& x : *list) {
              rejects.push_back({shared->lines.at(x.index), x.reason});
            }
          }
          std::sort(rejects.begin(), rejects.end(),
                    [](const auto& a, const auto& b) { return a.line < b.line; });
          json listed = json::array();
          for (std::size_t i = 0; i < rejects.size() && i < kMaxListedRejects; ++i) {
            listed.push_back({{"line", rejects[i].line}, {"error", rejects[i].error}});
          }
          m->samples_accepted.Inc(static_cast<std::uint64_t>(res->accepted));
          m->samples_duplicate.Inc(static_cast<std::uint64_t>(res->duplicates));
          m->samples_rejected.Inc(rejects.size());
          r(Response::Json(rejects.empty() ? 200 : 400, {{"accepted", res->accepted},
                                                         {"duplicates", res->duplicates},
                                                         {"rejected", listed},
                                                         {"rejected_total", rejects.size()}}));
        });
  }

  // GET /api/v1/runs/{id}/gaps[?max_gaps=N] (default 1000, at most 100000):
  // {"run", "first_t", "last_t", "samples", "interval_s", "threshold_s",
  //  "gaps": [{"from", "to", "missing_s", "missing_samples_est"}],
  //  "truncated", "complete_through"}. from/to are held samples (Unix
  // seconds), the hole is the open interval between them; missing_s = to −
  // from; missing_samples_est = round(missing_s / interval_s) − 1 (≥ 0).
  // The held ranges are the complement: [first_t, gaps[0].from], [gaps[0].to,
  // gaps[1].from], …, [gaps[-1].to, last_t] — not sent. truncated: more gaps
  // follow; the list is exact up to complete_through (= last_t otherwise).
  void GetGaps(Request& req, const PathParams& p, Reply reply) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    auto max_gaps = QueryInt(req, "max_gaps");
    if (!max_gaps) return reply(Response::FromError(max_gaps.error()));
    std::int64_t cap = 1000;
    if (*max_gaps) {
      if (**max_gaps < 0 || **max_gaps > 100000) {
        return reply(BadRequest(core::ErrorCode::kBadParam, "max_gaps: expected 0..100000"));
      }
      cap = **max_gaps;
    }
    const std::int64_t run_id = *id;
    auto g = readers.With(
        [&](StoreReader& r) { return r.ListGaps(run_id, static_cast<std::size_t>(cap)); });
    if (!g) return reply(Response::FromError(g.error()));
    json gaps = json::array();
    for (const Gap& x : g->gaps) {
      const double missing = x.to_s - x.from_s;
      const double est =
          g->interval_s > 0 ? std::max(0.0, std::round(missing / g->interval_s) - 1) : 0.0;
      gaps.push_back({{"from", Num(x.from_s)},
                      {"to", Num(x.to_s)},
                      {"missing_s", Num(missing)},
                      {"missing_samples_est", static_cast<std::int64_t>(est)}});
    }
    reply(Response::Json(200, {{"run", run_id},
                               {"first_t", Num(g->first_t)},
                               {"last_t", Num(g->last_t)},
                               {"samples", g->samples},
                               {"interval_s", Num(g->interval_s)},
                               {"threshold_s", Num(g->threshold_s)},
                               {"gaps", std::move(gaps)},
                               {"truncated", g->truncated},
                               {"complete_through", Num(g->complete_through_t)}}));
  }

  void GetSamples(Request& req, const PathParams& p, Reply reply) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    auto from = QueryDouble(req, "from");
    auto to = QueryDouble(req, "to");
    auto max_points = QueryInt(req, "max_points");
    if (!from) return reply(Response::FromError(from.error()));
    if (!to) return reply(Response::FromError(to.error()));
    if (!max_points) return reply(Response::FromError(max_points.error()));
    TimeRange range;
    if (*from) range.from_s = **from;
    if (*to) range.to_s = **to;
    const std::int64_t run_id = *id;
    auto run = readers.With([&](StoreReader& r) { return r.GetRun(run_id); });
    if (!run) return reply(Response::FromError(run.error()));
    const std::string format = req.Query("format").value_or("json");
    if (format == "csv") return reply(CsvStream(run_id, range));
    if (format != "json")
      return reply(BadRequest(core::ErrorCode::kBadParam, "format: expected json or csv"));
    int n = options.default_max_points;
    if (*max_points) {
      if (**max_points < 2)
        return reply(BadRequest(core::ErrorCode::kBadParam, "max_points: expected ≥ 2"));
      n = static_cast<int>(std::min<std::int64_t>(**max_points, options.max_max_points));
    }
    auto d = readers.With([&](StoreReader& r) { return r.Decimated(run_id, range, n); });
    if (!d) return reply(Response::FromError(d.error()));
    reply(Response::Json(200, DecimatedJson(*d)));
  }

  // The full-resolution range as chunked CSV, one store read per chunk, so
  // memory stays at one chunk whatever the range.
  Response CsvStream(std::int64_t run_id, TimeRange range) {
    struct State {
      TimeRange range;
      bool header = false;
      bool done = false;
    };
    auto st = std::make_shared<State>(State{range});
    Response r;
    r.content_type = "text/csv";
    r.stream = [this, st, run_id]() -> std::optional<std::string> {
      if (st->done) return std::nullopt;
      std::string chunk;
      if (!st->header) {
        chunk = "t,theta_x,theta_y\n";
        st->header = true;
      }
      bool cut = false;
      std::optional<double> last;
      auto n = readers.With([&](StoreReader& rd) {
        return rd.ReadSamples(run_id, st->range, [&](std::span<const Sample> block) {
          for (const Sample& s : block) AppendCsvRow(chunk, s);
          last = block.back().t_s;
          if (chunk.size() >= kCsvChunkBytes) {
            cut = true;
            return false;
          }
          return true;
        });
      });
      if (!n) throw std::runtime_error("CSV export read failed: " + n.error().message);
      if (!cut || !last) {
        st->done = true;
      } else {
        st->range.from_s = static_cast<double>(TimeKeyUs(*last) + 1) / 1e6;
      }
      if (chunk.empty()) return std::nullopt;
      return chunk;
    };
    return r;
  }

  void PostFit(Request& req, const PathParams& p, Reply reply) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    json b = json::object();
    if (req.body.find_first_not_of(" \t\r\n") != std::string::npos) {
      auto body = ParseJsonObject(req.body);
      if (!body) return reply(Response::FromError(body.error()));
      b = std::move(body).value();
    }
    core::Method method = core::Method::kRefined;
    if (b.contains("method")) {
      if (!b["method"].is_string())
        return reply(BadRequest(core::ErrorCode::kBadMethod, "method: a string"));
      auto m = core::ParseMethod(b["method"].get<std::string>());
      if (!m) return reply(Response::FromError(m.error()));
      method = *m;
    }
    struct Window {
      std::optional<double> from, to;
    };
    const auto window = [&](const char* key, Window& w) -> std::optional<std::string> {
      if (!b.contains(key)) return std::nullopt;
      const json& o = b[key];
      if (!o.is_object()) return std::string(key) + ": expected {\"from\": t, \"to\": t}";
      for (auto [k, dst] :
           {std::pair<const char*, std::optional<double>*>{"from", &w.from}, {"to", &w.to}}) {
        if (!o.contains(k)) continue;
        if (!o[k].is_number()) return std::string(key) + "." + k + ": expected Unix seconds";
        *dst = o[k].get<double>();
      }
      return std::nullopt;
    };
    Window fit, eval;
    if (auto e = window("fit", fit)) return reply(BadRequest(core::ErrorCode::kBadWindow, *e));
    if (auto e = window("eval", eval)) return reply(BadRequest(core::ErrorCode::kBadWindow, *e));
    if (pending_fits.fetch_add(1) >= options.max_pending_fits || stopping.load()) {
      pending_fits.fetch_sub(1);
      Response r =
          Response::Error(core::ErrorCode::kBusy, "too many fits in progress; retry later");
      r.headers.emplace_back("Retry-After", "5");
      return reply(std::move(r));
    }
    const std::int64_t run_id = *id;
    boost::asio::post(pool, [this, run_id, method, fit, eval, reply]() {
      struct Done {
        std::atomic<std::size_t>& n;
        ~Done() { n.fetch_sub(1); }
      } done{pending_fits};
      try {
        RunFit(run_id, method, fit.from, fit.to, eval.from, eval.to, reply);
      } catch (const std::exception& e) {
        spdlog::error("api: fit of run {} failed: {}", run_id, e.what());
        reply(Response::Error(core::ErrorCode::kInternal, "internal error"));
      }
    });
  }

  // On a pool thread.
  void RunFit(std::int64_t run_id, core::Method method, std::optional<double> fit_from,
              std::optional<double> fit_to, std::optional<double> eval_from,
              std::optional<double> eval_to, const Reply& reply) {
    // The window fit of a stored run, as the scheduler does it
    // (campaigns/stored_window_fit.h); the request's bounds, completed from
    // the run's plan, give the window. The limits: the run's own, else its
    // gyro model's profile, else the defaults; stored limits that do not
    // parse fail the fit (corrupt_limits), as a scheduled fit of the window.
    const auto window_of = [&](const RunInfo& run) -> core::Result<WindowSpec> {
      if (!run.first_t)
        return core::Error{core::ErrorCode::kEmptyWindow, "the run has no samples yet"};
      const TestPlan& plan = run.plan;
      const double from = fit_from.value_or(*run.first_t + plan.warmup_h * kSecondsPerHour);
      const double to = fit_to.value_or(from + plan.fit_h * kSecondsPerHour);
      if (eval_from && std::abs(*eval_from - to) > kWindowTolS) {
        return core::Error{core::ErrorCode::kBadWindow,
                           "eval.from must equal fit.to (the evaluation window follows the "
                           "fit window)"};
      }
      const double until = eval_to.value_or(to + plan.eval_h * kSecondsPerHour);
      if (!(to > from) || !(until > to)) {
        return core::Error{core::ErrorCode::kBadWindow,
                           "windows must satisfy fit.from < fit.to < eval.to"};
      }
      return WindowSpec{from, to, until};
    };
    auto loaded =
        readers.With([&](StoreReader& r) { return LoadStoredWindow(r, run_id, window_of); });
    if (!loaded) return reply(Response::FromError(loaded.error()));
    const WindowSpec& w = loaded->window;
    if (loaded->series.empty() || !(loaded->series.t_s.front() < w.fit_to)) {
      return reply(Response::Error(core::ErrorCode::kEmptyWindow, "no samples in the fit window"));
    }
    StoredWindowFitOptions fit_options;
    fit_options.method = method;
    fit_options.residual_points = options.stored_residual_points;
    StoredWindowFit fit = FitStoredWindow(*loaded, fit_options);
    if (fit.status != "ok") {
      metrics->fits_failed.Inc();
      return reply(Response::FromError(*fit.error));
    }
    FitOutcome& outcome = *fit.outcome;
    const double from = w.fit_from, to = w.fit_to, until = w.eval_to;
    json j = std::move(outcome.result);
    const json& stored = outcome.stored;
    FitSpec spec;
    spec.run_id = run_id;
    spec.method = core::MethodName(method);
    spec.trigger = "manual";
    spec.fit_from = from;
    spec.fit_to = to;
    spec.eval_from = to;
    spec.eval_to = until;
    spec.result_json = stored.dump(-1, ' ', false, json::error_handler_t::replace);
    spec.series_json = outcome.series.dump(-1, ' ', false, json::error_handler_t::replace);
    Metrics* m = metrics;
    SubmitWrite<std::int64_t>(
        reply, 0, [spec = std::move(spec)](Store& s) { return s.SaveFit(spec); },
        [j = std::move(j), run_id, m](core::Result<std::int64_t> fid, const Reply& r) mutable {
          if (!fid) return r(Response::FromError(fid.error()));
          m->fits_run.Inc();
          j["id"] = *fid;
          j["run_id"] = run_id;
          r(Response::Json(201, j));
        });
  }

  void ListFits(Request&, const PathParams& p, Reply reply) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    auto fits = readers.With([&](StoreReader& r) -> core::Result<std::vector<FitRecord>> {
      auto run = r.GetRun(*id);
      if (!run) return run.error();
      return r.ListFits(*id);
    });
    if (!fits) return reply(Response::FromError(fits.error()));
    json out = json::array();
    for (const FitRecord& f : *fits) out.push_back(FitSummary(f));
    reply(Response::Json(200, {{"fits", out}}));
  }

  core::Result<FitRecord> LoadFit(const PathParams& p) {
    auto id = Id(p, "fid");
    if (!id) return core::Error{core::ErrorCode::kNotFound, "no such fit"};
    return readers.With([&](StoreReader& r) { return r.GetFit(*id); });
  }

  void GetFit(Request&, const PathParams& p, Reply reply) {
    auto f = LoadFit(p);
    if (!f) return reply(Response::FromError(f.error()));
    json j = ParseOrEmpty(f->result_json);  // the figure series are stored apart
    j["id"] = f->id;
    j["run_id"] = f->run_id;
    j["trigger"] = f->trigger;
    j["created_at"] = Num(f->created_at);
    j["stale"] = f->stale;
    // A manual fit's stored result carries no status of its own; a fit
    // stored at all has one (the fits list shows the same).
    if (!j.contains("status")) j["status"] = f->status;
    reply(Response::Json(200, j));
  }

  // max_points of a figure request: the default, or ≥ 2 capped at max_max_points.
  core::Result<int> MaxPoints(const Request& req) const {
    auto max_points = QueryInt(req, "max_points");
    if (!max_points) return max_points.error();
    if (!*max_points) return options.default_max_points;
    if (**max_points < 2)
      return core::Error{core::ErrorCode::kBadParam, "max_points: expected ≥ 2"};
    return static_cast<int>(std::min<std::int64_t>(**max_points, options.max_max_points));
  }

  // A stored residual series {t, inner_arcsec, outer_arcsec} re-decimated to
  // ≤ n points (min/max per bucket); empty arrays when absent or malformed.
  static json ResidualSeries(const json& s, int n) {
    std::vector<double> t, a, b;
    if (s.is_object()) {
      for (auto [key, dst] : {std::pair<const char*, std::vector<double>*>{"t", &t},
                              {"inner_arcsec", &a},
                              {"outer_arcsec", &b}}) {
        const json& arr = s[key];
        if (!arr.is_array()) continue;
        for (const json& v : arr) dst->push_back(v.is_number() ? v.get<double>() : NAN);
      }
    }
    if (a.size() != t.size() || b.size() != t.size()) t.clear(), a.clear(), b.clear();
    Decimated3 d = MinMaxDecimate(t, a, b, n);
    json ta = json::array(), aa = json::array(), ba = json::array();
    for (std::size_t i = 0; i < d.t.size(); ++i) {
      ta.push_back(Num(d.t[i]));
      aa.push_back(Num(d.a[i]));
      ba.push_back(Num(d.b[i]));
    }
    return {{"t", ta}, {"inner_arcsec", aa}, {"outer_arcsec", ba}, {"source_count", t.size()}};
  }

  core::Result<json> LoadFitSeries(const PathParams& p) {
    auto id = Id(p, "fid");
    if (!id) return core::Error{core::ErrorCode::kNotFound, "no such fit"};
    auto series = readers.With([&](StoreReader& r) { return r.GetFitSeries(*id); });
    if (!series) return series.error();
    return ParseOrEmpty(*series);
  }

  void GetResiduals(Request& req, const PathParams& p, Reply reply) {
    auto n = MaxPoints(req);
    if (!n) return reply(Response::FromError(n.error()));
    auto series = LoadFitSeries(p);
    if (!series) return reply(Response::FromError(series.error()));
    json out = ResidualSeries(At(*series, {"residual_series"}), *n);
    out["fit_id"] = *Id(p, "fid");
    reply(Response::Json(200, out));
  }

  // The figure data of a fit (reports/report_builder.h FigureSeries): days 2–3 as
  // recorded, the fitted nominal curve over them, and the day-3 residuals
  // (re-decimated to max_points). A member is null when the fit has none.
  void GetFitSeries(Request& req, const PathParams& p, Reply reply) {
    auto n = MaxPoints(req);
    if (!n) return reply(Response::FromError(n.error()));
    auto series = LoadFitSeries(p);
    if (!series) return reply(Response::FromError(series.error()));
    const json residual = At(*series, {"residual_series"});
    reply(Response::Json(
        200, {{"fit_id", *Id(p, "fid")},
              {"raw_series", At(*series, {"raw_series"})},
              {"nominal_series", At(*series, {"nominal_series"})},
              {"residual_series", residual.is_object() ? ResidualSeries(residual, *n) : json()}}));
  }

  static json ProfileJson(const AcceptanceProfile& p) {
    return {{"model", p.model},
            {"limits", ParseOrEmpty(p.limits_json)},
            {"updated_at", Num(p.updated_at)}};
  }

  void ListProfiles(Request&, const PathParams&, Reply reply) {
    auto list = readers.With([&](StoreReader& r) { return r.ListProfiles(); });
    if (!list) return reply(Response::FromError(list.error()));
    json out = json::array();
    for (const AcceptanceProfile& p : *list) out.push_back(ProfileJson(p));
    reply(Response::Json(200, {{"profiles", out}}));
  }

  // Body: {"limits": {...}} with core::Limits' keys (ParseLimits).
  void PutProfile(Request& req, const PathParams& p, Reply reply) {
    const std::string model = p.at("model");
    if (model.empty())
      return reply(BadRequest(core::ErrorCode::kInvalidArgument, "model: expected a name"));
    auto body = ParseJsonObject(req.body);
    if (!body) return reply(Response::FromError(body.error()));
    if (!body->contains("limits") || !(*body)["limits"].is_object()) {
      return reply(BadRequest(core::ErrorCode::kInvalidArgument, "limits: expected an object"));
    }
    auto l = ParseLimits((*body)["limits"]);
    if (!l) return reply(Response::FromError(l.error()));
    const std::string limits = (*body)["limits"].dump();
    SubmitWrite<std::monostate>(
        reply, 0, [model, limits](Store& s) { return s.SetProfile(model, limits); },
        [model, limits](Status st, const Reply& r) {
          if (!st) return r(Response::FromError(st.error()));
          r(Response::Json(200, {{"model", model}, {"limits", json::parse(limits)}}));
        });
  }

  void GetGyro(Request&, const PathParams& p, Reply reply) {
    const std::string serial = p.at("serial");
    auto out = readers.With([&](StoreReader& r) -> core::Result<json> {
      auto gyro = r.GetGyro(serial);
      if (!gyro) return gyro.error();
      json runs = json::array();
      RunFilter f;
      f.gyro_serial = serial;
      f.limit = 1000;
      constexpr int kMaxPages = 10;
      for (int page = 0; page < kMaxPages; ++page) {
        auto pg = r.ListRuns(f);
        if (!pg) return pg.error();
        for (const RunInfo& run : pg->runs) {
          auto fits = r.ListFits(run.id);
          if (!fits) return fits.error();
          json fj = json::array();
          for (const FitRecord& fr : *fits) fj.push_back(FitSummary(fr));
          auto with_schedule = RunWithSchedule(r, run);
          if (!with_schedule) return with_schedule.error();
          json rj = std::move(with_schedule).value();
          rj["fits"] = std::move(fj);
          runs.push_back(std::move(rj));
        }
        if (!pg->next_cursor) break;
        f.cursor = pg->next_cursor;
      }
      return json{{"serial", gyro->serial}, {"model", gyro->model}, {"runs", runs}};
    });
    if (!out) return reply(Response::FromError(out.error()));
    reply(Response::Json(200, *out));
  }

  // The history statistics (api/gyro_history.h, core/METHOD.md §8).
  void GetGyroHistory(Request& req, const PathParams& p, Reply reply) {
    auto query = ParseGyroHistoryQuery(req.query);
    if (!query) return reply(Response::FromError(query.error()));
    auto out = readers.With(
        [&](StoreReader& r) { return GyroHistoryJson(r, p.at("serial"), query.value()); });
    if (!out) return reply(Response::FromError(out.error()));
    reply(Response::Json(200, *out));
  }

  // ----------------------------------------------------------- reports ---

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

  // {"id", "kind", "since", "until", "created_at", "run_id", "report": <json>}
  // spliced as text: the stored report JSON is not parsed again.
  static Response ReportResponse(int status, const ReportRecord& rec, const std::string& report) {
    const json head = {{"id", rec.id},
                       {"kind", rec.kind},
                       {"since", Num(rec.since)},
                       {"until", Num(rec.until)},
                       {"created_at", Num(rec.created_at)},
                       {"run_id", rec.run_id ? json(*rec.run_id) : json(nullptr)}};
    std::string body = head.dump();
    body.pop_back();  // the closing brace
    body += ",\"report\":";
    body += report;
    body += '}';
    return Response::Text(status, std::move(body), "application/json");
  }

  // POST /api/v1/reports {"since": t, "until": t} (both optional: 0 and now).
  void PostReport(Request& req, const PathParams&, Reply reply) {
    json b = json::object();
    if (req.body.find_first_not_of(" \t\r\n") != std::string::npos) {
      auto body = ParseJsonObject(req.body);
      if (!body) return reply(Response::FromError(body.error()));
      b = std::move(body).value();
    }
    const double now = NowUnixSeconds();
    double since = 0, until = now;
    for (auto [key, dst] : {std::pair<const char*, double*>{"since", &since}, {"until", &until}}) {
      if (!b.contains(key) || b[key].is_null()) continue;
      if (!b[key].is_number() || !std::isfinite(b[key].get<double>())) {
        return reply(
            BadRequest(core::ErrorCode::kBadParam, std::string(key) + ": expected Unix seconds"));
      }
      *dst = b[key].get<double>();
    }
    if (since > until)
      return reply(BadRequest(core::ErrorCode::kBadParam, "since must not be after until"));
    PostToPool(reply, "report", [this, since, until, now, reply] {
      ReportRequest rq;
      rq.since = since;
      rq.until = until;
      rq.kind = "on_demand";
      rq.generated_at = now;
      auto made = readers.With([&](StoreReader& r) { return MakeReport(r, rq); });
      if (!made) return reply(Response::FromError(made.error()));
      auto spec = std::make_shared<const ReportSpec>(std::move(made).value());
      SubmitWrite<std::int64_t>(
          reply, 0, [spec](Store& s) { return s.SaveReport(*spec); },
          [spec](core::Result<std::int64_t> id, const Reply& r) {
            if (!id) return r(Response::FromError(id.error()));
            ReportRecord rec;
            rec.id = *id;
            rec.kind = spec->kind;
            rec.since = spec->since;
            rec.until = spec->until;
            rec.created_at = std::nan("");  // set by the store; GET shows it
            r(ReportResponse(201, rec, spec->json));
          });
    });
  }

  void ListReports(Request& req, const PathParams&, Reply reply) {
    auto limit = QueryInt(req, "limit");
    if (!limit) return reply(Response::FromError(limit.error()));
    constexpr std::int64_t kDefaultLimit = 50, kMaxLimit = 1000;
    const std::int64_t n = limit->value_or(kDefaultLimit);
    if (n < 1 || n > kMaxLimit)
      return reply(BadRequest(core::ErrorCode::kBadParam, "limit: expected 1..1000"));
    auto items =
        readers.With([&](StoreReader& r) { return ListReportSummaries(r, static_cast<int>(n)); });
    if (!items) return reply(Response::FromError(items.error()));
    json out = json::array();
    for (const ReportListItem& it : *items) {
      const ReportRecord& rec = it.record;
      out.push_back({{"id", rec.id},
                     {"kind", rec.kind},
                     {"since", Num(rec.since)},
                     {"until", Num(rec.until)},
                     {"created_at", Num(rec.created_at)},
                     {"run_id", rec.run_id ? json(*rec.run_id) : json(nullptr)},
                     {"summary", it.summary}});
    }
    reply(Response::Json(200, {{"reports", out}}));
  }

  // GET /api/v1/reports/{id} (JSON) and /api/v1/reports/{id}.html.
  void GetReport(Request&, const PathParams& p, Reply reply) {
    std::string_view text = p.at("id");
    constexpr std::string_view kHtml = ".html";
    const bool html = text.ends_with(kHtml);
    if (html) text.remove_suffix(kHtml.size());
    auto id = ParseInt(text);
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such report"));
    auto rec = readers.With([&](StoreReader& r) { return r.GetReport(*id); });
    if (!rec) return reply(Response::FromError(rec.error()));
    if (html) return reply(Response::Text(200, std::move(rec->html), "text/html; charset=utf-8"));
    reply(ReportResponse(200, *rec, rec->json));
  }

  // GET /api/v1/runs/{id}/report[.html]: the report JSON itself (kind "run").
  void GetRunReport(const PathParams& p, Reply reply, bool html) {
    auto id = Id(p, "id");
    if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
    const std::int64_t run_id = *id;
    PostToPool(reply, "run report", [this, run_id, html, reply] {
      ReportRequest rq;
      rq.kind = "run";
      rq.run_id = run_id;
      rq.generated_at = NowUnixSeconds();
      auto made = readers.With([&](StoreReader& r) { return MakeReport(r, rq); });
      if (!made) return reply(Response::FromError(made.error()));
      if (html)
        return reply(Response::Text(200, std::move(made->html), "text/html; charset=utf-8"));
      reply(Response::Text(200, std::move(made->json), "application/json"));
    });
  }
};

Api::Api(ApiOptions options, IngestWriter* writer, Metrics* metrics)
    : impl_(std::make_unique<Impl>(std::move(options), writer, metrics)) {}

Api::~Api() { Stop(); }

namespace {

// Paths the route table owns; everything else may be a dashboard file.
bool IsApiPath(std::string_view path) {
  if (path.substr(0, 5) == "/api/") return true;
  return path == "/healthz" || path == "/readyz" || path == "/metrics";
}

}  // namespace

void Api::Handle(Request req, Reply reply) {
  if (req.method == "GET" && !IsApiPath(req.path)) {
    if (const StaticFiles* web = impl_->options.web; web != nullptr) {
      if (auto file = web->Serve(req)) return reply(std::move(*file));
    } else if (req.path == "/") {
      return reply(Response::Text(
          404,
          "servodrift: the dashboard is not installed here. Build it (cd web && npm ci && "
          "npm run build) and start `servodrift serve --web-root web/dist`; the JSON API is "
          "at /api/v1/ (see /api/v1/openapi.json).\n"));
    }
  }
  impl_->router.Dispatch(std::move(req), reply);
}

Response Api::Call(Request req) {
  auto promise = std::make_shared<std::promise<Response>>();
  std::future<Response> f = promise->get_future();
  Handle(std::move(req), [promise](Response r) { promise->set_value(std::move(r)); });
  return f.get();
}

void Api::Stop() {
  std::lock_guard lock(impl_->stop_mu);
  if (impl_->stopped) return;
  impl_->stopped = true;
  impl_->stopping.store(true);
  impl_->pool.join();
}

const Router& Api::router() const { return impl_->router; }

}  // namespace servodrift::server
