// Route table, dispatch, auth, error mapping and OpenAPI generation (see
// net/router.h).
#include "net/router.h"

#include <openssl/crypto.h>
#include <openssl/sha.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <exception>
#include <future>
#include <set>
#include <stdexcept>
#include <string_view>

#include "metrics/metrics.h"
#include "net/auth_limiter.h"
#include "wire/error_json.h"

namespace servodrift::server {

using nlohmann::json;

std::string_view Request::Header(const std::string& name) const {
  auto it = headers.find(name);
  return it == headers.end() ? std::string_view() : std::string_view(it->second);
}

std::optional<std::string> Request::Query(const std::string& name) const {
  auto it = query.find(name);
  if (it == query.end()) return std::nullopt;
  return it->second;
}

std::string_view Request::BearerToken() const {
  std::string_view h = Header("authorization");
  constexpr std::string_view kBearer = "Bearer ";
  if (h.size() <= kBearer.size()) return {};
  for (std::size_t i = 0; i < kBearer.size(); ++i) {
    const char a = h[i], b = kBearer[i];
    if ((a | 0x20) != (b | 0x20)) return {};  // case-insensitive scheme
  }
  h.remove_prefix(kBearer.size());
  while (!h.empty() && h.front() == ' ') h.remove_prefix(1);
  while (!h.empty() && (h.back() == ' ' || h.back() == '\t')) h.remove_suffix(1);
  return h;
}

std::string PercentDecode(std::string_view s, bool plus_is_space) {
  const auto hex = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  };
  std::string out;
  out.reserve(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    const char c = s[i];
    if (c == '%' && i + 2 < s.size()) {
      const int hi = hex(s[i + 1]), lo = hex(s[i + 2]);
      if (hi >= 0 && lo >= 0) {
        out.push_back(static_cast<char>(hi * 16 + lo));
        i += 2;
        continue;
      }
    }
    out.push_back(plus_is_space && c == '+' ? ' ' : c);
  }
  return out;
}

std::vector<std::string> SplitPath(std::string_view path) {
  std::vector<std::string> out;
  while (!path.empty()) {
    const std::size_t slash = path.find('/');
    const std::string_view seg = path.substr(0, slash);
    if (!seg.empty()) out.emplace_back(seg);
    if (slash == std::string_view::npos) break;
    path.remove_prefix(slash + 1);
  }
  return out;
}

Request MakeRequest(std::string method, std::string target, std::string body) {
  Request r;
  r.method = std::move(method);
  r.target = std::move(target);
  r.body = std::move(body);
  std::string_view t = r.target;
  const std::size_t q = t.find('?');
  r.path = PercentDecode(t.substr(0, q), false);
  if (q != std::string_view::npos) {
    std::string_view qs = t.substr(q + 1);
    while (!qs.empty()) {
      const std::size_t amp = qs.find('&');
      const std::string_view kv = qs.substr(0, amp);
      if (!kv.empty()) {
        const std::size_t eq = kv.find('=');
        r.query[PercentDecode(kv.substr(0, eq), true)] =
            eq == std::string_view::npos ? std::string() : PercentDecode(kv.substr(eq + 1), true);
      }
      if (amp == std::string_view::npos) break;
      qs.remove_prefix(amp + 1);
    }
  }
  return r;
}

Response Response::Json(int status, const json& body) {
  Response r;
  r.status = status;
  r.body = body.dump(-1, ' ', false, json::error_handler_t::replace);
  return r;
}

Response Response::Text(int status, std::string body, std::string content_type) {
  Response r;
  r.status = status;
  r.body = std::move(body);
  r.content_type = std::move(content_type);
  return r;
}

Response Response::Error(core::ErrorCode code, const std::string& message) {
  return Json(HttpStatusForError(code), ErrorBody(core::Error{code, message}));
}

Response Response::FromError(const core::Error& e) {
  // A failure of the store (storage/sqlite.h IsStorageFailure, mapped to 503
  // below): nothing was stored, the request may succeed later.
  constexpr std::string_view kSqlite = "sqlite_";
  if (e.name().starts_with(kSqlite) && HttpStatusForError(e.code) == 503) {
    return StorageUnavailable(std::string(e.name().substr(kSqlite.size())));
  }
  return Json(HttpStatusForError(e.code), ErrorBody(e));
}

Response Response::StorageUnavailable(const std::string& reason) {
  Response r = Error(core::ErrorCode::kStorageUnavailable,
                     "storage is failing (" + reason + "); nothing was stored, retry later");
  r.headers.emplace_back("Retry-After", "5");
  return r;
}

int HttpStatusForError(core::ErrorCode code) {
  using enum core::ErrorCode;
  // No default: a new code without a status is a -Wswitch warning.
  switch (code) {
    // Request shape.
    case kBadRequest:
    case kBadJson:
    case kBadHeader:
    case kBadRow:
    case kBadMethod:
    case kBadParam:
    case kBadWindow:
    case kInvalidArgument:
      return 400;
    case kUnsupportedMediaType:
      return 415;
    // Auth.
    case kUnauthorized:
      return 401;
    case kForbidden:  // a valid identity whose role is too low
      return 403;
    // Resources.
    case kNotFound:
      return 404;
    case kMethodNotAllowed:
      return 405;
    case kAlreadyExists:
    case kRunNotActive:
    case kRunActive:
    case kRunSignedOff:
    case kRunDeleted:
      return 409;
    case kPayloadTooLarge:
      return 413;
    case kHeaderTooLarge:
      return 431;
    case kTooManyRequests:
      return 429;
    // Fits on data that cannot be fitted: understood but unprocessable.
    case kEmptyInput:
    case kEmptyWindow:
    case kWindowTooShort:
    case kWindowTooSparse:
    case kNoConvergence:
    case kNonFinite:
    case kUnsorted:
    case kBadPlan:
    case kCorruptLimits:  // a run's stored limits do not parse
    case kTooFewCampaigns:
    case kEmptyPeriod:          // a report of a period without any evaluation
    case kIdempotencyConflict:  // an Idempotency-Key reused with another body
      return 422;
    case kNotImplemented:
      return 501;
    // Back-pressure and availability.
    case kBusy:
    case kQueueFull:
    case kNotReady:
    case kTooManyConnections:
    case kTooManyStreams:
    case kStorageUnavailable:
      return 503;
    // Failures of the store (storage/sqlite.h IsStorageFailure).
    case kSqliteFull:
    case kSqliteIoerr:
    case kSqliteBusy:
    case kSqliteLocked:
    case kSqliteNomem:
    case kSqliteReadonly:
    case kSqliteCantopen:
    case kSqliteProtocol:
    case kSqliteCorrupt:
    case kSqliteNotadb:
      return 503;
    // Other SQLite codes are bugs of the caller; the rest are internal
    // failures, or codes of the CLI and of start-up that never reach HTTP.
    case kSqliteOk:
    case kSqliteError:
    case kSqliteInternal:
    case kSqlitePerm:
    case kSqliteAbort:
    case kSqliteInterrupt:
    case kSqliteNotfound:
    case kSqliteEmpty:
    case kSqliteSchema:
    case kSqliteToobig:
    case kSqliteConstraint:
    case kSqliteMismatch:
    case kSqliteMisuse:
    case kSqliteNolfs:
    case kSqliteAuth:
    case kSqliteFormat:
    case kSqliteRange:
    case kSqliteNotice:
    case kSqliteWarning:
    case kSqliteRow:
    case kSqliteDone:
    case kSqliteUnknown:
    case kLengthMismatch:
    case kBadOption:
    case kDegenerate:
    case kBadInterval:
    case kTooShort:
    case kConflictingDuplicate:
    case kTimestampUnit:
    case kBadHello:
    case kBadMessage:
    case kUsage:
    case kIo:
    case kCorruptBlock:
    case kRandomFailed:
    case kSchemaTooOld:
    case kSchemaTooNew:
    case kMigrationFailed:
    case kDatabaseInUse:
    case kBackupCheckFailed:
    case kCryptoFailed:
    case kIoError:
    case kStopped:
    case kBadStoredFit:
    case kAlreadyStarted:
    case kAttemptsExhausted:
    case kBadJob:
    case kWriterUnavailable:
    case kListenFailed:
    case kBadListen:
    case kWebRoot:
    case kTlsConfig:
    case kInternal:
    case kBadServer:
    case kUnreachable:
    case kHelloRefused:
    case kTls:
    case kConfigIo:
    case kConfigParse:
    case kConfigValue:
      return 500;
  }
  return 500;
}

const char* RoleName(Role r) {
  switch (r) {
    case Role::kViewer:
      return "viewer";
    case Role::kOperator:
      return "operator";
    case Role::kQa:
      return "qa";
    case Role::kAdmin:
      return "admin";
  }
  return "viewer";
}

std::optional<Role> ParseRole(std::string_view name) {
  for (const Role r : {Role::kViewer, Role::kOperator, Role::kQa, Role::kAdmin}) {
    if (name == RoleName(r)) return r;
  }
  return std::nullopt;
}

std::optional<Role> RequiredRole(Auth a) {
  switch (a) {
    case Auth::kOpen:
      return std::nullopt;
    case Auth::kRead:
      return Role::kViewer;
    case Auth::kRunToken:
    case Auth::kOperator:
      return Role::kOperator;
    case Auth::kQa:
      return Role::kQa;
    case Auth::kAdmin:
      return Role::kAdmin;
  }
  return Role::kAdmin;
}

const char* AuthName(Auth a) {
  switch (a) {
    case Auth::kOperator:
      return "operator";
    case Auth::kQa:
      return "qa";
    case Auth::kOpen:
      return "open";
    case Auth::kRead:
      return "read";
    case Auth::kAdmin:
      return "admin";
    case Auth::kRunToken:
      return "run_token";
  }
  return "open";
}

bool TokenEquals(std::string_view presented, std::string_view secret) {
  if (presented.empty() || secret.empty()) return false;
  unsigned char a[SHA256_DIGEST_LENGTH], b[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(presented.data()), presented.size(), a);
  SHA256(reinterpret_cast<const unsigned char*>(secret.data()), secret.size(), b);
  return CRYPTO_memcmp(a, b, sizeof a) == 0;
}

std::optional<std::string> WeakTokenReason(std::string_view token) {
  bool hex = true, b64 = true;
  bool seen[256] = {};
  int distinct = 0;
  for (const char ch : token) {
    const auto c = static_cast<unsigned char>(ch);
    if (c <= 0x20 || c >= 0x7f) {
      return std::string("it holds a space, a control or a non-ASCII character");
    }
    if (!seen[c]) {
      seen[c] = true;
      ++distinct;
    }
    const bool is_hex = std::isdigit(c) || (c >= 'a' && c <= 'f') || (c >= 'A' && c <= 'F');
    hex = hex && is_hex;
    b64 = b64 && (std::isalnum(c) || c == '+' || c == '/' || c == '=' || c == '_' || c == '-');
  }
  const std::size_t need = hex ? 32 : b64 ? 22 : 20;
  if (token.size() < need) {
    return "it has " + std::to_string(token.size()) + " characters; at least 128 bits need " +
           std::to_string(need) +
           (hex   ? " hex digits"
            : b64 ? " base64 characters"
                  : " printable characters");
  }
  if (distinct < 8) return std::string("it has fewer than 8 distinct characters");
  return std::nullopt;
}

Router::Router(RouterOptions options) : options_(std::move(options)) {}

void Router::Add(Route route) {
  segments_.push_back(SplitPath(route.pattern));
  docs_.emplace_back();
  routes_.push_back(std::move(route));
}

std::optional<std::size_t> Router::Match(const Request& req, PathParams& params,
                                         std::vector<std::string>& allow) const {
  // Segments are split before they are decoded, so a path parameter may hold
  // an encoded '/' ("%2F"): a gyro serial "ESG/0101" is
  // /api/v1/gyros/ESG%2F0101. Requests built without a target split the
  // decoded path.
  std::vector<std::string> segs;
  if (req.target.empty()) {
    segs = SplitPath(req.path);
  } else {
    const std::string_view raw = std::string_view(req.target).substr(0, req.target.find('?'));
    segs = SplitPath(raw);
    for (std::string& seg : segs) seg = PercentDecode(seg, false);
  }
  for (std::size_t i = 0; i < routes_.size(); ++i) {
    const std::vector<std::string>& pat = segments_[i];
    if (pat.size() != segs.size()) continue;
    PathParams p;
    bool ok = true;
    for (std::size_t k = 0; k < pat.size() && ok; ++k) {
      const std::string& s = pat[k];
      if (s.size() >= 2 && s.front() == '{' && s.back() == '}') {
        p[s.substr(1, s.size() - 2)] = segs[k];
      } else {
        ok = s == segs[k];
      }
    }
    if (!ok) continue;
    if (routes_[i].method == req.method || (req.method == "HEAD" && routes_[i].method == "GET")) {
      params = std::move(p);
      return i;
    }
    allow.push_back(routes_[i].method);
  }
  return std::nullopt;
}

std::optional<Identity> Router::Resolve(std::string_view token) const {
  if (token.empty()) return std::nullopt;
  // Both built-in tokens are compared (constant time) whatever the outcome.
  const bool admin = TokenEquals(token, options_.admin_token);
  const bool reader = TokenEquals(token, options_.read_token);
  if (admin) return Identity{"admin", Role::kAdmin};
  if (reader) return Identity{"reader", Role::kViewer};
  if (options_.resolve_identity) return options_.resolve_identity(token);
  return std::nullopt;
}

void Router::Dispatch(Request req, Reply reply) const {
  PathParams params;
  std::vector<std::string> allow;
  const std::optional<std::size_t> idx = Match(req, params, allow);
  const std::string label = idx ? routes_[*idx].method + " " + routes_[*idx].pattern
                                : (allow.empty() ? "unmatched" : "method_not_allowed");
  Metrics* metrics = options_.metrics;
  // Every reply passes here: count it once.
  auto shared = std::make_shared<Reply>(std::move(reply));
  Reply counted = [shared, metrics, label](Response resp) {
    if (metrics != nullptr) metrics->CountHttpRequest(label, resp.status);
    (*shared)(std::move(resp));
  };
  if (!idx) {
    if (allow.empty()) {
      counted(Response::Error(core::ErrorCode::kNotFound, "no route for " + req.path));
    } else {
      std::sort(allow.begin(), allow.end());
      std::string a;
      for (const std::string& m : allow) a += (a.empty() ? "" : ", ") + m;
      Response r =
          Response::Error(core::ErrorCode::kMethodNotAllowed,
                          req.method + " is not allowed on " + req.path + " (allowed: " + a + ")");
      r.headers.emplace_back("Allow", a);
      counted(std::move(r));
    }
    return;
  }
  const Route& route = routes_[*idx];
  AuthFailureLimiter* limiter = options_.auth_limiter.get();
  const bool presented = route.auth != Auth::kOpen && !req.BearerToken().empty();
  if (limiter != nullptr && presented) {
    if (auto wait = limiter->Blocked(req.remote)) {
      Response r =
          Response::Error(core::ErrorCode::kTooManyRequests,
                          "too many failed authentications from this address; retry later");
      r.headers.emplace_back("Retry-After", std::to_string(RetryAfterSeconds(*wait)));
      if (metrics != nullptr) metrics->auth_failures.Inc("rate_limited");
      counted(std::move(r));
      return;
    }
  }
  if (const std::optional<Role> need = RequiredRole(route.auth)) {
    const std::string_view token = req.BearerToken();
    req.identity = Resolve(token);
    const bool open_read = route.auth == Auth::kRead && options_.read_token.empty();
    bool run_token = false;
    if (!req.identity && route.auth == Auth::kRunToken && !token.empty() &&
        options_.run_token_check) {
      auto it = params.find("id");
      run_token = it != params.end() && options_.run_token_check(it->second, token);
    }
    if (!req.identity && !run_token && !open_read) {
      if (limiter != nullptr && presented) limiter->Failure(req.remote);
      if (metrics != nullptr && presented) metrics->auth_failures.Inc("bad_token");
      Response r = Response::Error(core::ErrorCode::kUnauthorized,
                                   token.empty() ? "this route needs Authorization: Bearer <token>"
                                                 : "the token is not valid for this route");
      r.headers.emplace_back("WWW-Authenticate", "Bearer");
      counted(std::move(r));
      return;
    }
    if (req.identity && req.identity->role < *need && !open_read) {
      // 403 forbidden: the message names the role the route needs.
      counted(Response::Error(core::ErrorCode::kForbidden,
                              std::string("forbidden: this route needs the role ") +
                                  RoleName(*need) + "; '" + req.identity->name + "' has the role " +
                                  RoleName(req.identity->role)));
      return;
    }
  }
  // The request boundary: nothing unexpected escapes a handler. A handler
  // that threw after replying has replied; otherwise answer 500.
  auto replied = std::make_shared<std::atomic<bool>>(false);
  Reply once = [replied, counted](Response resp) {
    if (!replied->exchange(true)) counted(std::move(resp));
  };
  try {
    route.handler(req, params, once);
  } catch (const std::exception& e) {
    spdlog::error("{} {}: unhandled exception: {}", req.method, req.path, e.what());
    once(Response::Error(core::ErrorCode::kInternal, "internal error"));
  } catch (...) {
    spdlog::error("{} {}: unhandled non-standard exception", req.method, req.path);
    once(Response::Error(core::ErrorCode::kInternal, "internal error"));
  }
}

Response Router::Call(Request req) const {
  auto promise = std::make_shared<std::promise<Response>>();
  std::future<Response> f = promise->get_future();
  Dispatch(std::move(req), [promise](Response r) { promise->set_value(std::move(r)); });
  return f.get();
}

void Router::Describe(const std::string& method, const std::string& pattern, RouteDoc doc) {
  for (std::size_t i = 0; i < routes_.size(); ++i) {
    if (routes_[i].method == method && routes_[i].pattern == pattern) {
      if (docs_.size() < routes_.size()) docs_.resize(routes_.size());
      docs_[i] = std::move(doc);
      return;
    }
  }
  throw std::invalid_argument("Router::Describe: no route " + method + " " + pattern);
}

void Router::DescribeAlias(const std::string& method, const std::string& doc_path,
                           const std::string& route_pattern, RouteDoc doc) {
  for (std::size_t i = 0; i < routes_.size(); ++i) {
    if (routes_[i].method == method && routes_[i].pattern == route_pattern) {
      aliases_.push_back(Alias{method, doc_path, i, std::move(doc)});
      return;
    }
  }
  throw std::invalid_argument("Router::DescribeAlias: no route " + method + " " + route_pattern);
}

void Router::DescribeDocument(json base) { document_base_ = std::move(base); }

const RouteDoc* Router::Doc(const std::string& method, const std::string& pattern) const {
  for (std::size_t i = 0; i < routes_.size() && i < docs_.size(); ++i) {
    if (routes_[i].method == method && routes_[i].pattern == pattern && docs_[i]) {
      return &*docs_[i];
    }
  }
  return nullptr;
}

namespace {

// "GET" + "/api/v1/runs/{id}/fits" -> "getRunsIdFits": lowerCamelCase, the
// "api/v1" prefix dropped, URL-safe.
std::string OperationId(const std::string& method, const std::vector<std::string>& segments) {
  std::string id;
  for (char c : method)
    id.push_back(static_cast<char>(std::tolower(static_cast<unsigned char>(c))));
  std::size_t first = 0;
  if (segments.size() >= 2 && segments[0] == "api" && segments[1] == "v1") first = 2;
  for (std::size_t k = first; k < segments.size(); ++k) {
    bool upper = true;
    for (char c : segments[k]) {
      if (std::isalnum(static_cast<unsigned char>(c)) == 0) {
        upper = true;
        continue;
      }
      id.push_back(upper ? static_cast<char>(std::toupper(static_cast<unsigned char>(c))) : c);
      upper = false;
    }
  }
  return id;
}

// The {name} of a path segment ("{id}" or "{id}.html"), or "".
std::string SegmentParam(const std::string& seg) {
  const std::size_t open = seg.find('{');
  const std::size_t close = seg.find('}');
  if (open == std::string::npos || close == std::string::npos || close < open) return {};
  return seg.substr(open + 1, close - open - 1);
}

json ContentJson(const std::vector<ContentDoc>& content) {
  json out = json::object();
  for (const ContentDoc& c : content) out[c.media_type] = {{"schema", c.schema}};
  return out;
}

const char* ReasonPhrase(int status) {
  switch (status) {
    case 400:
      return "Bad request";
    case 401:
      return "Missing or wrong bearer token";
    case 404:
      return "Not found";
    case 409:
      return "Conflict with the stored state";
    case 413:
      return "Request body too large";
    case 415:
      return "Unsupported media type";
    case 422:
      return "Data that cannot be fitted or reported";
    case 429:
      return "Too many failed tokens from this address";
    case 431:
      return "Request headers too large";
    case 500:
      return "Internal error";
    case 503:
      return "Busy or storage unavailable; retry later";
    default:
      return "Error";
  }
}

// One operation of the document.
json Operation(const Route& r, const std::vector<std::string>& segments, const RouteDoc* doc,
               const std::string& operation_id) {
  json op;
  op["summary"] = r.summary;
  if (doc != nullptr && !doc->description.empty()) op["description"] = doc->description;
  op["operationId"] = operation_id;
  if (doc != nullptr && !doc->tag.empty()) op["tags"] = json::array({doc->tag});
  op["x-auth"] = AuthName(r.auth);
  json params = json::array();
  const auto documented = [&](const std::string& name, const std::string& in) -> const ParamDoc* {
    if (doc == nullptr) return nullptr;
    for (const ParamDoc& p : doc->params) {
      if (p.name == name && p.in == in) return &p;
    }
    return nullptr;
  };
  const auto param_json = [](const std::string& name, const std::string& in,
                             const ParamDoc* p) -> json {
    json j = {{"name", name},
              {"in", in},
              {"required", in == "path" || (p != nullptr && p->required)},
              {"schema", p != nullptr ? p->schema : json{{"type", "string"}}}};
    if (p != nullptr && !p->description.empty()) j["description"] = p->description;
    return j;
  };
  for (const std::string& s : segments) {
    const std::string name = SegmentParam(s);
    if (!name.empty()) params.push_back(param_json(name, "path", documented(name, "path")));
  }
  std::set<std::string> queries;
  for (const std::string& q : r.query_params) {
    queries.insert(q);
    params.push_back(param_json(q, "query", documented(q, "query")));
  }
  if (doc != nullptr) {
    for (const ParamDoc& p : doc->params) {
      if (p.in == "query" && queries.insert(p.name).second) {
        params.push_back(param_json(p.name, "query", &p));
      }
    }
  }
  if (!params.empty()) op["parameters"] = params;
  const bool has_body = doc != nullptr ? !doc->request.empty() : !r.request_types.empty();
  if (doc != nullptr && has_body) {
    op["requestBody"] = {{"required", doc->request_required},
                         {"content", ContentJson(doc->request)}};
  } else if (has_body) {
    json content = json::object();
    for (const std::string& t : r.request_types) content[t] = {{"schema", json::object()}};
    op["requestBody"] = {{"required", true}, {"content", content}};
  }
  json responses = json::object();
  if (doc != nullptr && !doc->responses.empty()) {
    for (const ResponseDoc& d : doc->responses) {
      json one = {{"description", d.description.empty() ? "success" : d.description}};
      if (!d.content.empty()) one["content"] = ContentJson(d.content);
      responses[std::to_string(d.status)] = one;
    }
  } else {
    responses[std::to_string(r.success_status)] = {
        {"description", "success (undocumented)"},
        {"content", {{r.response_type, {{"schema", json::object()}}}}}};
  }
  // Errors: the handler's codes and the router's, grouped by status.
  // The HTTP server answers 431 before routing, to any request.
  std::vector<core::ErrorCode> codes = {core::ErrorCode::kInternal,
                                        core::ErrorCode::kHeaderTooLarge};
  if (r.auth != Auth::kOpen) {
    codes.push_back(core::ErrorCode::kUnauthorized);
    codes.push_back(core::ErrorCode::kForbidden);
    codes.push_back(core::ErrorCode::kTooManyRequests);
  }
  if (has_body) codes.push_back(core::ErrorCode::kPayloadTooLarge);
  if (doc != nullptr) codes.insert(codes.end(), doc->errors.begin(), doc->errors.end());
  std::map<int, std::set<std::string>> by_status;
  for (core::ErrorCode c : codes) {
    by_status[HttpStatusForError(c)].insert(std::string(core::ErrorCodeName(c)));
  }
  for (const auto& [status, names] : by_status) {
    std::string description = std::string(ReasonPhrase(status)) + ": ";
    bool first = true;
    for (const std::string& n : names) {
      description += (first ? "" : ", ") + n;
      first = false;
    }
    const json narrowed = {
        {"allOf",
         json::array(
             {{{"$ref", "#/components/schemas/Error"}},
              {{"type", "object"},
               {"properties",
                {{"error",
                  {{"type", "object"}, {"properties", {{"code", {{"enum", json(names)}}}}}}}}}}})}};
    json& res = responses[std::to_string(status)];
    if (res.is_object() && res["content"].contains("application/json")) {
      // A documented answer of the same status (400 with a sample post's
      // result): either body.
      json& schema = res["content"]["application/json"]["schema"];
      schema = {{"anyOf", json::array({schema, narrowed})}};
      res["description"] = res["description"].get<std::string>() + "; or " + description;
    } else {
      res = {{"description", description},
             {"content", {{"application/json", {{"schema", narrowed}}}}}};
    }
  }
  op["responses"] = responses;
  switch (r.auth) {
    case Auth::kOpen:
      op["security"] = json::array();
      break;
    case Auth::kRead:
      op["security"] = json::array({json::object(), {{"bearer", json::array()}}});
      break;
    case Auth::kAdmin:
    case Auth::kRunToken:
    case Auth::kOperator:
    case Auth::kQa:
      op["security"] = json::array({{{"bearer", json::array()}}});
      break;
  }
  return op;
}

std::string LowerMethod(std::string method) {
  std::transform(method.begin(), method.end(), method.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return method;
}

}  // namespace

json Router::OpenApi(const std::string& title, const std::string& version) const {
  json paths = json::object();
  for (std::size_t i = 0; i < routes_.size(); ++i) {
    const Route& r = routes_[i];
    const RouteDoc* doc = i < docs_.size() && docs_[i] ? &*docs_[i] : nullptr;
    paths[r.pattern][LowerMethod(r.method)] =
        Operation(r, segments_[i], doc, OperationId(r.method, segments_[i]));
  }
  for (const Alias& a : aliases_) {
    const std::vector<std::string> segments = SplitPath(a.path);
    json op = Operation(routes_[a.route], segments, &a.doc, OperationId(a.method, segments));
    op["x-served-by"] = routes_[a.route].pattern;
    paths[a.path][LowerMethod(a.method)] = op;
  }
  json codes = json::array();
  for (core::ErrorCode c : core::kAllErrorCodes)
    codes.push_back(std::string(core::ErrorCodeName(c)));
  const json error_schema = {
      {"type", "object"},
      {"description",
       "Every error answer: a machine-readable code (its HTTP status is fixed per code) and a "
       "message for people."},
      {"required", {"error"}},
      {"additionalProperties", false},
      {"properties",
       {{"error",
         {{"type", "object"},
          {"required", {"code", "message"}},
          {"additionalProperties", false},
          {"properties",
           {{"code", {{"type", "string"}, {"enum", codes}}},
            {"message", {{"type", "string"}}}}}}}}}};
  json doc = document_base_.is_object() ? document_base_ : json::object();
  doc["openapi"] = "3.1.0";
  doc["jsonSchemaDialect"] = "https://json-schema.org/draft/2020-12/schema";
  json& info = doc["info"];
  if (!info.is_object()) info = json::object();
  info["title"] = title;
  info["version"] = version;
  doc["servers"] = json::array({{{"url", "/"}, {"description", "this service"}}});
  doc["paths"] = paths;
  json& components = doc["components"];
  if (!components.is_object()) components = json::object();
  components["securitySchemes"] = {
      {"bearer",
       {{"type", "http"},
        {"scheme", "bearer"},
        {"description",
         "The admin token, the read token (when one is configured) or a run's ingest token"}}}};
  components["schemas"]["Error"] = error_schema;
  return doc;
}

}  // namespace servodrift::server
