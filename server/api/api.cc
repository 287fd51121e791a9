// HTTP API: construction, the route table, health and metrics, the run
// cache, the helpers shared by the handlers and Api itself (see api/api.h;
// the handlers of each resource are in its own file, server/ARCHITECTURE.md).
#include "api/api.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <future>
#include <mutex>
#include <string>

#include "api_impl.h"
#include "net/static_files.h"
#include "storage/api_keys.h"
#include "storage/migrations.h"
#include "wire/csv.h"
#include "wire/json_util.h"

namespace servodrift::server {

namespace api_detail {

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

core::Result<double> ParseTimeValue(const json& v, std::string_view name) {
  if (v.is_number()) {
    const double d = v.get<double>();
    if (std::isfinite(d)) return d;
  } else if (v.is_string()) {
    const std::string& s = v.get_ref<const std::string&>();
    if (auto d = ParseDouble(s)) return *d;
    if (auto t = ParseIsoTime(s)) return *t;
    // A date alone: its midnight UTC.
    if (s.size() == 10 && s[4] == '-' && s[7] == '-') {
      if (auto t = ParseIsoTime(s + "T00:00:00Z")) return *t;
    }
  }
  std::string shown = v.dump(-1, ' ', true, json::error_handler_t::replace);
  if (shown.size() > 64) shown = shown.substr(0, 64) + "…";
  return core::Error{
      core::ErrorCode::kBadParam,
      std::string(name) + ": expected Unix seconds (1767225600) or an ISO-8601 " +
          "date-time (2026-01-01, 2026-01-01T00:00:00Z, 2026-01-01T01:00:00+01:00; " +
          "without a zone: UTC), got " + shown};
}

core::Result<std::optional<double>> QueryTime(const Request& req, const char* name) {
  auto v = req.Query(name);
  if (!v || v->empty()) return std::optional<double>();
  auto t = ParseTimeValue(json(*v), name);
  if (!t) return t.error();
  return std::optional<double>(*t);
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

std::optional<core::Error> RefuseUnknownFields(const json& body,
                                               const std::vector<std::string_view>& valid,
                                               std::string_view where) {
  if (!body.is_object()) return std::nullopt;
  for (auto it = body.begin(); it != body.end(); ++it) {
    if (std::find(valid.begin(), valid.end(), std::string_view(it.key())) != valid.end()) continue;
    std::string list;
    for (std::string_view v : valid) {
      if (!list.empty()) list += ", ";
      list += v;
    }
    // The key is the caller's text: shown as JSON would quote it, cut short.
    std::string key =
        json(it.key().substr(0, 64)).dump(-1, ' ', true, json::error_handler_t::replace);
    key = key.substr(1, key.size() - 2);
    return core::Error{
        core::ErrorCode::kInvalidArgument,
        std::string("unknown field '") + std::string(where) + key + "'; valid: " + list};
  }
  return std::nullopt;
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

// A decimated range as GET …/samples and the live stream's samples event
// send it: {t, theta_x, theta_y, source_count, decimated}.
json DecimatedJson(const DecimatedSeries& d) {
  return {{"t", d.points.t_s},
          {"theta_x", d.points.theta_x_deg},
          {"theta_y", d.points.theta_y_deg},
          {"source_count", d.source_count},
          {"decimated", d.decimated}};
}

Identity Who(const Request& req) {
  return req.identity.value_or(Identity{"anonymous", Role::kViewer});
}

Status Audit(Store& s, const Identity& who, std::string_view action, std::string_view target,
             const json& before, const json& after) {
  const auto text = [](const json& j) {
    return j.dump(-1, ' ', false, json::error_handler_t::replace);
  };
  auto a = AppendAudit(s, {.at = NowUnixSeconds(),
                           .actor = who.name,
                           .role = std::string(RoleName(who.role)),
                           .action = std::string(action),
                           .target = std::string(target),
                           .before_json = text(before),
                           .after_json = text(after)});
  if (!a) return a.error();
  return OkStatus();
}

json SignoffJson(const SignoffRecord& s) {
  return {
      {"id", s.id},         {"run_id", s.run_id}, {"fit_id", s.fit_id}, {"decision", s.decision},
      {"reason", s.reason}, {"actor", s.actor},   {"role", s.role},     {"verdict", s.verdict},
      {"at", Num(s.at)}};
}

}  // namespace api_detail

Api::Impl::Impl(ApiOptions o, IngestWriter* w, Metrics* m)
    : options(std::move(o)),
      writer(w),
      metrics(m != nullptr ? m : &own_metrics),
      readers(w),
      router(RouterOptions{
          .admin_token = options.admin_token,
          .read_token = options.read_token,
          .run_token_check = [this](const std::string& id,
                                    std::string_view token) { return CheckRunToken(id, token); },
          .resolve_identity = [this](std::string_view token) { return ResolveKey(token); },
          .metrics = metrics,
          .auth_limiter = options.auth_limiter}),
      pool(static_cast<std::size_t>(std::max(1, options.fit_threads))) {
  AddRoutes();
  DescribeRoutes();
}

bool Api::Impl::CheckRunToken(const std::string& id, std::string_view token) {
  auto run = ParseInt(id);
  if (!run) return false;
  // The run's own token, or the ingest token of its table while the run is
  // active (what a table's TCP hello accepts, so one token serves both).
  auto ok = readers.With([&](StoreReader& r) -> core::Result<bool> {
    auto own = r.CheckRunToken(*run, token);
    if (!own || *own) return own;
    auto info = r.GetRunTable(*run);
    if (!info && info.error().code == core::ErrorCode::kNotFound) return false;
    if (!info) return info.error();
    auto table = r.CheckTableToken(info->first, token);
    if (!table || !*table) return table;
    return info->second == RunStatus::kActive;
  });
  return ok.ok() && ok.value();
}

bool Api::IsAdminToken(std::string_view token) {
  if (token.empty()) return false;
  if (TokenEquals(token, impl_->options.admin_token)) return true;
  const std::optional<Identity> who = impl_->ResolveKey(token);
  return who && who->role == Role::kAdmin;
}

std::optional<Identity> Api::Impl::ResolveKey(std::string_view token) {
  auto key = readers.With([&](StoreReader& r) { return FindApiKey(r, token); });
  if (!key.ok() || !key.value() || (*key)->revoked_at) return std::nullopt;
  const ApiKeyInfo& k = **key;
  const std::optional<Role> role = ParseRole(k.role);
  if (!role) return std::nullopt;
  const auto now = std::chrono::steady_clock::now();
  bool touch = false;
  {
    std::lock_guard lock(key_touch_mu);
    auto [it, fresh] = key_touched.try_emplace(k.id, now);
    if (fresh || now - it->second >= kKeyTouchInterval) {
      it->second = now;
      touch = true;
    }
  }
  if (touch && !writer->degraded()) {
    // Not waited for; a full queue skips this touch (the next use retries
    // after the interval).
    (void)server::SubmitWrite<std::monostate>(
        *writer, [id = k.id](Store& s) { return TouchApiKey(s, id, NowUnixSeconds()); },
        [](const Status&) {});
  }
  return Identity{k.name, *role};
}

std::optional<std::int64_t> Api::Impl::Id(const PathParams& p, const char* name) {
  auto it = p.find(name);
  return it == p.end() ? std::nullopt : ParseInt(it->second);
}

void Api::Impl::Add(std::string method, std::string pattern, Auth auth, std::string summary,
                    Handler h, std::vector<std::string> query, std::vector<std::string> types,
                    int success, std::string response_type) {
  router.Add(Route{std::move(method), std::move(pattern), auth, std::move(summary), std::move(h),
                   std::move(query), std::move(types), std::move(response_type), success});
}

void Api::Impl::AddRoutes() {
#define SD_BIND(fn) [this](Request& q, const PathParams& p, Reply r) { fn(q, p, std::move(r)); }
  Add("GET", "/healthz", Auth::kOpen, "Liveness: the process is up", SD_BIND(Healthz));
  Add("GET", "/readyz", Auth::kOpen, "Readiness: database open and migrations applied",
      SD_BIND(Readyz));
  Add("GET", "/metrics", Auth::kRead, "Prometheus metrics", SD_BIND(MetricsText), {}, {}, 200,
      "text/plain");
  Add("GET", "/api/v1/openapi.json", Auth::kOpen, "This OpenAPI document", SD_BIND(OpenApiDoc));
  Add("GET", "/api/v1/config", Auth::kOpen,
      "Display settings of the service: {timezone} (IANA name the dashboard and new reports "
      "show times in)",
      SD_BIND(DisplayConfig));
  Add("POST", "/api/v1/tables", Auth::kOperator,
      "Create a servo table (returns its ingest token). Body: {name, latitude_deg (optional "
      "when the service sets default_latitude_deg), angle_unit?: deg | rad | arcsec (the "
      "default unit of its runs' samples)}; unknown fields are refused; Idempotency-Key "
      "honoured",
      Idempotent(SD_BIND(CreateTable)), {}, {"application/json"}, 201);
  Add("GET", "/api/v1/tables", Auth::kRead, "List servo tables", SD_BIND(ListTables));
  Add("POST", "/api/v1/tables/{name}/token", Auth::kOperator,
      "Rotate a table's ingest token (returns the new one; the old one stops working)",
      SD_BIND(RotateTableToken));
  Add("POST", "/api/v1/runs", Auth::kOperator,
      "Create a run (returns its ingest token). Body: {gyro, table, gyro_model?, plan?: "
      "{warmup_h: hours | \"auto\", warmup_max_h: hours (with \"auto\" only, required), "
      "fit_h, eval_h, min_coverage, rolling}, angle_unit?: deg | rad | arcsec (the unit the "
      "samples are sent in, default the table's; stored in degrees), limits?, metadata?}; "
      "unknown fields are refused; Idempotency-Key honoured",
      Idempotent(SD_BIND(CreateRun)), {}, {"application/json"}, 201);
  Add("GET", "/api/v1/runs", Auth::kRead,
      "List runs with stage and latest verdict; gyro, table, status, verdict and stage match "
      "without regard to case, q is a substring of serial, model or table, since/until "
      "(Unix seconds or ISO-8601) bound the creation time; archived and deleted runs only with "
      "include=archived,deleted",
      SD_BIND(ListRuns),
      {"gyro", "table", "status", "verdict", "stage", "q", "since", "until", "include", "limit",
       "cursor"});
  Add("GET", "/api/v1/runs/{id}", Auth::kRead, "One run: status, samples, coverage, latest fit",
      SD_BIND(GetRun));
  Add("GET", "/api/v1/runs/{id}/live", Auth::kRead,
      "Server-Sent Events: new samples (min/max decimated) and run updates as they commit",
      SD_BIND(LiveRun), {"after", "max_points"}, {}, 200, "text/event-stream");
  Add("POST", "/api/v1/runs/{id}/finish", Auth::kOperator,
      "Finish or abort an active run. Body (optional; empty: finished): {status?: finished | "
      "aborted, reason?: text of at most 500 bytes}; unknown fields are refused",
      SD_BIND(FinishRun), {}, {"application/json"});
  Add("PATCH", "/api/v1/runs/{id}", Auth::kAdmin,
      "Edit a run. Body: {metadata: object of at most 16384 bytes as JSON} (replaces the "
      "metadata); unknown fields are refused",
      SD_BIND(PatchRun), {}, {"application/json"});
  Add("POST", "/api/v1/runs/{id}/archive", Auth::kAdmin,
      "Archive a finished or aborted run (hidden from the run list unless include=archived)",
      SD_BIND(ArchiveRun));
  Add("DELETE", "/api/v1/runs/{id}", Auth::kAdmin,
      "Delete a finished or aborted run: hidden at once, its data purged after the retention "
      "grace period (deleted_retention_days) unless restored",
      SD_BIND(DeleteRun));
  Add("POST", "/api/v1/runs/{id}/restore", Auth::kAdmin,
      "Restore an archived or deleted run (before the purge)", SD_BIND(RestoreRun));
  Add("POST", "/api/v1/runs/{id}/notes", Auth::kAdmin,
      "Add a note to a run. Body: {t_from_s: Unix s, t_to_s?: Unix s (a range), text: at most "
      "2000 bytes, author?: at most 100 bytes}",
      SD_BIND(PostNote), {}, {"application/json"}, 201);
  Add("GET", "/api/v1/runs/{id}/notes", Auth::kRead, "A run's notes, by time", SD_BIND(ListNotes));
  Add("DELETE", "/api/v1/notes/{nid}", Auth::kAdmin, "Delete a note", SD_BIND(DeleteNote));
  Add("POST", "/api/v1/runs/{id}/samples", Auth::kRunToken,
      "Ingest samples (CSV or NDJSON; the run's token, or its table's ingest token while the "
      "run is active); duplicates counted, conflicts and bad lines rejected",
      SD_BIND(PostSamples), {}, {"text/csv", "application/x-ndjson"});
  Add("GET", "/api/v1/runs/{id}/samples", Auth::kRead,
      "Samples of a time range, min/max decimated, or the full range as streamed CSV",
      SD_BIND(GetSamples), {"from", "to", "max_points", "format"});
  Add("GET", "/api/v1/runs/{id}/gaps", Auth::kRead,
      "Holes of a run: consecutive stored samples more than 1.5 typical intervals apart",
      SD_BIND(GetGaps), {"max_gaps"});
  Add("POST", "/api/v1/runs/{id}/fits", Auth::kOperator,
      "Fit the drift model on a window (worker pool); returns the fit JSON; Idempotency-Key "
      "honoured",
      Idempotent(SD_BIND(PostFit)), {}, {"application/json"}, 201);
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
      "Set a gyro model's acceptance limits (used by runs that name none)", SD_BIND(PutProfile), {},
      {"application/json"});
  Add("GET", "/api/v1/gyros/{serial}", Auth::kRead,
      "A gyro's runs and their fits' key numbers over time", SD_BIND(GetGyro));
  Add("GET", "/api/v1/gyros/{serial}/history", Auth::kRead,
      "A gyro's history per coefficient: campaign points, run-to-run repeatability, aging trend",
      SD_BIND(GetGyroHistory), {"alpha", "slope_limit", "jump_limit"});
  Add("GET", "/api/v1/compare", Auth::kRead,
      "Runs or gyros side by side: angles, day-3 residuals and Allan curves on hours since "
      "each run's start, the decisive fits' coefficients, and their deltas against the first "
      "member with combined SE and z",
      SD_BIND(GetCompare), {"runs", "gyros", "max_points"});
  Add("GET", "/api/v1/models", Auth::kRead, "Gyro models with their gyro and campaign counts",
      SD_BIND(ListModels));
  Add("GET", "/api/v1/models/{model}/spc", Auth::kRead,
      "A gyro model's fleet control charts: I-MR charts, Nelson rule violations, capability",
      SD_BIND(GetModelSpc), {"metrics", "since", "until", "rules", "alpha"});
  // Acceptance reports.
  Add("POST", "/api/v1/reports", Auth::kOperator,
      "Make and store a report of the campaigns evaluated in [since, until) (Unix seconds or "
      "ISO-8601; default from the first campaign to now; worker pool), its HTML's times in "
      "timezone (IANA; default the service's, recorded in the report); a period without any "
      "is refused (422 empty_period); Idempotency-Key honoured",
      Idempotent(SD_BIND(PostReport)), {}, {"application/json"}, 201);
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
  // Named API keys, the audit log, QA sign-offs (README.md, "Users, roles and
  // the audit trail").
  Add("POST", "/api/v1/keys", Auth::kAdmin,
      "Create a named API key (returns the key, shown once). Body: {name, role: viewer | "
      "operator | qa | admin}",
      SD_BIND(CreateKey), {}, {"application/json"}, 201);
  Add("GET", "/api/v1/keys", Auth::kAdmin,
      "List API keys: name, role, created, revoked, last used (never the key or its hash)",
      SD_BIND(ListKeys));
  Add("DELETE", "/api/v1/keys/{name}", Auth::kAdmin,
      "Revoke an API key (it stays listed, revoked; its name is not reused)", SD_BIND(RevokeKey));
  Add("GET", "/api/v1/audit", Auth::kQa,
      "The audit log in seq order: who, when, what, before and after, with the hash chain",
      SD_BIND(ListAuditLog), {"after", "limit", "target", "actor"});
  Add("POST", "/api/v1/runs/{id}/signoff", Auth::kQa,
      "Sign a campaign's verdict off: {decision: accept | reject, reason, fit_id? (default: "
      "the run's current campaign result)}",
      SD_BIND(PostSignoff), {}, {"application/json"}, 201);
  Add("GET", "/api/v1/runs/{id}/signoffs", Auth::kRead,
      "A run's sign-offs, oldest first; the newest is the current one", SD_BIND(ListRunSignoffs));
#undef SD_BIND
}

void Api::Impl::Healthz(Request&, const PathParams&, Reply reply) {
  reply(Response::Json(200, {{"status", "ok"}}));
}

void Api::Impl::Readyz(Request&, const PathParams&, Reply reply) {
  if (const StorageHealth h = writer->health(); h.degraded) {
    // The kind only: SQLite's message (logged) may quote SQL.
    Response r = Response::Error(core::ErrorCode::kNotReady,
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

void Api::Impl::DisplayConfig(Request&, const PathParams&, Reply reply) {
  reply(Response::Json(200, {{"timezone", options.timezone}}));
}

void Api::Impl::OpenApiDoc(Request&, const PathParams&, Reply reply) {
  reply(Response::Json(200, router.OpenApi("servodrift", SERVODRIFT_VERSION)));
}

// The JSON of GET /api/v1/runs/{id}, reused while no write has committed
// since it was built (and for at most kRunCacheTtl: the schedule's ETA
// moves with the clock).
core::Result<std::string> Api::Impl::RunBody(std::int64_t id, std::optional<double>* stalls_at) {
  const std::uint64_t generation = writer->generation();  // before the read
  const auto now = std::chrono::steady_clock::now();
  {
    std::lock_guard lock(run_cache_mu);
    auto it = run_cache.find(id);
    if (it != run_cache.end() && it->second.generation == generation &&
        now - it->second.built < kRunCacheTtl) {
      if (stalls_at != nullptr) *stalls_at = it->second.stalls_at;
      return it->second.body;
    }
  }
  RunStream stream;
  auto out = readers.With([&](StoreReader& r) -> core::Result<json> {
    auto run = r.GetRun(id);
    if (!run) return run.error();
    return RunWithSchedule(r, *run, &stream);
  });
  if (!out) return out.error();
  std::string body = out->dump(-1, ' ', false, json::error_handler_t::replace);
  if (stalls_at != nullptr) *stalls_at = stream.stalls_at;
  {
    std::lock_guard lock(run_cache_mu);
    if (run_cache.size() >= kRunCacheMaxEntries) run_cache.clear();
    run_cache[id] = CachedRun{generation, now, body, stream.stalls_at};
  }
  return body;
}

// max_points of a figure request: the default, or ≥ 2 capped at max_max_points.
core::Result<int> Api::Impl::MaxPoints(const Request& req) const {
  auto max_points = QueryInt(req, "max_points");
  if (!max_points) return max_points.error();
  if (!*max_points) return options.default_max_points;
  if (**max_points < 2) return core::Error{core::ErrorCode::kBadParam, "max_points: expected ≥ 2"};
  return static_cast<int>(std::min<std::int64_t>(**max_points, options.max_max_points));
}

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
