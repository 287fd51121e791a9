// The HTTP API's route table and dispatch, transport-free: a Request in, a
// Response out through a Reply callback; no socket, no Beast (the HTTP
// server converts), so handlers are unit-tested by calling Dispatch.
//
// Errors are JSON `{"error": {"code": "...", "message": "..."}}` (built by
// wire/error_json.h ErrorBody); the one mapping from an error code
// (core/error_code.h) to an HTTP status is HttpStatusForError.
// GET /api/v1/openapi.json is generated from the same table (OpenApi()).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/error_code.h"
#include "core/result.h"

namespace servodrift::server {

struct Metrics;
class AuthFailureLimiter;

// The roles of a caller, lowest first: each may do what the ones below it
// may (README.md, "Users, roles and the audit trail").
//  kViewer    reads
//  kOperator  creates tables and runs, finishes runs, posts samples, fits
//  kQa        signs a campaign's verdict off, reads the audit log
//  kAdmin     keys, profiles, reports, deletions
enum class Role { kViewer, kOperator, kQa, kAdmin };
const char* RoleName(Role r);                          // "viewer" / "operator" / "qa" / "admin"
std::optional<Role> ParseRole(std::string_view name);  // inverse of RoleName

// Who made a request: the name the audit log records and the role it acts
// with. The bootstrap admin token is {"admin", kAdmin}, the read token
// {"reader", kViewer}; a named API key is its name and role.
struct Identity {
  std::string name;
  Role role = Role::kViewer;
};

// A parsed HTTP request. Header names are lower-case.
struct Request {
  std::string method;                          // "GET", "POST", ...
  std::string target;                          // as received: path and query
  std::string path;                            // percent-decoded path, no query
  std::map<std::string, std::string> query;    // percent-decoded; last value wins
  std::map<std::string, std::string> headers;  // lower-case names
  std::string body;
  // The client's IP address as text (no port), set by the HTTP server; ""
  // for in-process callers. Keys the failed-authentication limit.
  std::string remote;
  // Set by the router before the handler runs when the request's bearer
  // token names an identity (the bootstrap admin or read token, or an API
  // key: RouterOptions::resolve_identity); nullopt on open routes, for run
  // (ingest) tokens and for reads without a token.
  std::optional<Identity> identity;

  // The header's value, or "" when absent. `name` lower-case.
  std::string_view Header(const std::string& name) const;
  // The query parameter, or nullopt.
  std::optional<std::string> Query(const std::string& name) const;
  // The token of `Authorization: Bearer <token>`, or "" when absent.
  std::string_view BearerToken() const;
};

// Builds a Request from method, target and body (splits and decodes the
// target). Headers are added by the caller.
Request MakeRequest(std::string method, std::string target, std::string body = {});

// A response. For a streamed body set `stream`: the server calls it until it
// returns nullopt, writing each chunk with chunked transfer encoding (body is
// then ignored). `stream` is called on the connection's I/O thread, one call
// at a time. An empty chunk means "nothing yet": with `stream_poll` > 0 the
// server calls again after that interval (a long-lived stream such as
// Server-Sent Events; it ends when the server shuts down or the client goes
// away), with stream_poll == 0 at once.
struct Response {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;  // extra headers
  std::function<std::optional<std::string>()> stream;
  std::chrono::milliseconds stream_poll{0};

  static Response Json(int status, const nlohmann::json& body);
  static Response Text(int status, std::string body, std::string content_type = "text/plain");
  // {"error": {"code", "message"}} (wire/error_json.h ErrorBody) with the
  // code's status, HttpStatusForError(code).
  static Response Error(core::ErrorCode code, const std::string& message);
  // The same for an error; a failure of the store (the sqlite_* codes
  // HttpStatusForError maps to 503) is StorageUnavailable naming only its
  // kind.
  static Response FromError(const core::Error& e);
  // 503 storage_unavailable with Retry-After naming the failure's kind
  // ("full", ...): nothing was stored, the same request may succeed later
  // (storage/ingest_writer.h).
  static Response StorageUnavailable(const std::string& reason);
};

// The HTTP status of an error code (core/error_code.h), the one mapping:
// 4xx for the caller's mistakes, 422 for data that cannot be fitted, 503 for
// back-pressure and failures of the store, 500 for the rest (internal
// failures, and the CLI's and start-up's codes that never reach HTTP).
int HttpStatusForError(core::ErrorCode code);

// Called exactly once per request, from any thread.
using Reply = std::function<void(Response)>;
using PathParams = std::map<std::string, std::string>;
// A route's handler. `req` is valid only during the call (move from it what
// an asynchronous continuation needs). It must call `reply` exactly once,
// now or later. An exception thrown by the call becomes a 500.
using Handler = std::function<void(Request& req, const PathParams& params, Reply reply)>;

// Who may call a route. A route that needs a role answers 401 to a missing,
// unknown or revoked token and 403 (code "unauthorized", message "forbidden: ...") to an identity
// whose role is below it.
//  kOpen      anyone
//  kRead      role viewer; anyone when no read token is configured
//  kAdmin     role admin
//  kRunToken  role operator, or a token accepted by the run-token checker
//             for the route's {id} (the run's ingest token)
//  kOperator  role operator
//  kQa        role qa
enum class Auth { kOpen, kRead, kAdmin, kRunToken, kOperator, kQa };
// "open" / "read" / "admin" / "run_token" / "operator" / "qa"
const char* AuthName(Auth a);
// The least role a route of `a` needs (kRunToken: without a run token);
// nullopt for kOpen.
std::optional<Role> RequiredRole(Auth a);

struct Route {
  std::string method;  // upper-case
  // "/api/v1/runs/{id}": literal segments and {name} params, matched segment by
  // segment on the encoded path and then decoded (a param may hold "%2F").
  std::string pattern;
  Auth auth = Auth::kOpen;
  std::string summary;  // OpenAPI summary
  Handler handler;
  // OpenAPI: query parameter names, request body media types, and the
  // response media type of a 2xx answer.
  std::vector<std::string> query_params = {};
  std::vector<std::string> request_types = {};
  std::string response_type = "application/json";
  int success_status = 200;
};

// The OpenAPI documentation of one operation (Router::Describe), kept apart
// from Route so a route is added without it (it is then documented with
// untyped parameters and an empty schema, and the api room's test that every
// route is described fails naming it). Schemas are JSON Schema 2020-12
// (OpenAPI 3.1), usually a {"$ref": "#/components/schemas/X"} of the
// schemas given to Router::DescribeDocument.
struct ParamDoc {
  std::string name = {};
  std::string in = "query";  // "query" or "path"
  nlohmann::json schema = {{"type", "string"}};
  std::string description = {};
  bool required = false;  // path parameters are always required
};

// One media type of a request or response body.
struct ContentDoc {
  std::string media_type = {};
  nlohmann::json schema = {};
};

// One documented non-error answer (a route may answer 200 or 201, ...).
struct ResponseDoc {
  int status = 200;
  std::string description = {};
  std::vector<ContentDoc> content = {};
};

struct RouteDoc {
  std::string tag = {};          // the resource: "runs", "fits", ...
  std::string description = {};  // longer text than the route's summary, optional
  // Path parameters ({name} of the pattern: a missing one is generated as a
  // string) and query parameters, in this order.
  std::vector<ParamDoc> params = {};
  std::vector<ContentDoc> request = {};  // request body per media type (empty: none)
  bool request_required = true;
  std::vector<ResponseDoc> responses = {};  // at least the route's success status
  // Error codes the handler may answer with. The document lists each code's
  // status (HttpStatusForError) with the Error schema narrowed to the codes
  // of that status. The router's own answers are added to every route:
  // 500 internal; 431 header_too_large (the HTTP server's, before
  // routing); 401 unauthorized and 429 too_many_requests unless open;
  // 413 payload_too_large with a request body.
  std::vector<core::ErrorCode> errors = {};
};

// Tokens compared in constant time (CRYPTO_memcmp over SHA-256 digests, so
// the length of the secret does not leak either). Empty never matches.
bool TokenEquals(std::string_view presented, std::string_view secret);

// Why `token` is too weak to be a service secret, or nullopt when it is
// strong enough. The rule: at least 128 bits by a simple estimate, length ×
// bits per character, where the character set is the smallest class holding
// every character: hex digits (4 bits: ≥ 32 characters), base64 / base64url
// letters [A-Za-z0-9+/=_-] (6 bits: ≥ 22), any printable ASCII without space
// (6.5 bits: ≥ 20); and at least 8 distinct characters (no "aaaa…").
// Anything else (spaces, control or non-ASCII bytes) is refused.
std::optional<std::string> WeakTokenReason(std::string_view token);

struct RouterOptions {
  std::string admin_token;  // must be non-empty for admin routes to be usable
  std::string read_token;   // empty: kRead routes are open
  // kRunToken: true when `token` is the ingest token of run `id`.
  std::function<bool(const std::string& id, std::string_view token)> run_token_check;
  // The identity of a bearer token that is neither the admin nor the read
  // token (a named API key), or nullopt for an unknown or revoked one.
  // Called from any thread; optional (then only the two tokens name anyone).
  std::function<std::optional<Identity>(std::string_view token)> resolve_identity;
  Metrics* metrics = nullptr;  // HTTP requests by route and status, optional
  // Failed bearer tokens per client address (Request::remote), optional: a
  // request that presents a token to a non-open route from a blocked
  // address is answered 429 "too_many_requests" with Retry-After, before
  // the token is compared; a wrong token counts one failure.
  std::shared_ptr<AuthFailureLimiter> auth_limiter;
};

// Route table. Add() all routes before the first Dispatch(); after that the
// router is read-only and Dispatch may be called from any thread.
class Router {
 public:
  explicit Router(RouterOptions options);

  // Precondition: no route with the same method and pattern exists.
  void Add(Route route);

  // Matches the request, checks auth, calls the handler. Unmatched path: 404
  // "not_found"; path matched but not the method: 405 "method_not_allowed"
  // with an Allow header; bad or missing token: 401 "unauthorized" (with
  // WWW-Authenticate: Bearer); too many failed tokens from the address: 429
  // (see RouterOptions::auth_limiter); a valid token whose role is below the
  // route's: 403 "unauthorized" ("forbidden: ..."). A handler exception: 500 "internal" and an
  // error log line. Thread-safe.
  void Dispatch(Request req, Reply reply) const;

  // Dispatch for tests and in-process callers: blocks until the reply.
  Response Call(Request req) const;

  // Documents the route `method` `pattern` (Add it first; a route not
  // added is a precondition failure, thrown as std::invalid_argument).
  void Describe(const std::string& method, const std::string& pattern, RouteDoc doc);
  // Documents an extra path of the document that the router matches through
  // the route `method` `route_pattern` (e.g. "/api/v1/reports/{id}.html",
  // an {id} ending in ".html"). The operation carries
  // "x-served-by": route_pattern.
  void DescribeAlias(const std::string& method, const std::string& doc_path,
                     const std::string& route_pattern, RouteDoc doc);
  // The document's fixed parts: `base` holds "info" fields beyond title and
  // version (description, license, contact), "tags" and
  // "components": {"schemas": ...}; OpenApi() merges the paths into it.
  void DescribeDocument(nlohmann::json base);
  // The documentation of a route, or nullptr when it has none.
  const RouteDoc* Doc(const std::string& method, const std::string& pattern) const;

  // OpenAPI 3.1.0 document of the table: one operation per route (and per
  // alias), typed parameters, bodies and errors from the routes' RouteDoc,
  // `servers` [{"url": "/"}], the bearer scheme, and components/schemas with
  // "Error" ({"error": {"code", "message"}}, code an enum of every
  // core::ErrorCode wire string) beside DescribeDocument's schemas.
  nlohmann::json OpenApi(const std::string& title, const std::string& version) const;

  const std::vector<Route>& routes() const { return routes_; }

 private:
  // Index of the matching route, params filled; nullopt and `allow` listing
  // the methods of the matching patterns if none matches the method.
  std::optional<std::size_t> Match(const Request& req, PathParams& params,
                                   std::vector<std::string>& allow) const;
  // The identity of the request's bearer token (see Request::identity).
  std::optional<Identity> Resolve(std::string_view token) const;

  RouterOptions options_;
  std::vector<Route> routes_;
  std::vector<std::vector<std::string>> segments_;  // per route, split pattern
  std::vector<std::optional<RouteDoc>> docs_;       // per route
  struct Alias {
    std::string method, path;
    std::size_t route;
    RouteDoc doc;
  };
  std::vector<Alias> aliases_;
  nlohmann::json document_base_ = nlohmann::json::object();
};

// Splits a path "/a/b/" into {"a", "b"} (empty segments dropped).
std::vector<std::string> SplitPath(std::string_view path);
// Percent-decoding ('+' stays '+' in paths, becomes ' ' in queries when
// `plus_is_space`). Invalid escapes are kept verbatim.
std::string PercentDecode(std::string_view s, bool plus_is_space);

}  // namespace servodrift::server
