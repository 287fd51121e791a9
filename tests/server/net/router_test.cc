// Router: dispatch, path params, 404/405, auth levels, error mapping, and the
// OpenAPI document generated from the same table.
#include "net/router.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <utility>

#include "core/error_code.h"
#include "metrics/metrics.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr char kAdmin[] = "admin-secret";
constexpr char kRead[] = "read-secret";
constexpr char kRunToken[] = "run-7-token";

Handler Echo(std::string name) {
  return [name](Request& req, const PathParams& p, Reply reply) {
    json params = json::object();
    for (const auto& [k, v] : p) params[k] = v;
    reply(Response::Json(200, {{"route", name}, {"params", params}, {"query", req.query}}));
  };
}

class RouterTest : public ::testing::Test {
 protected:
  RouterTest() : router_(Options(kRead)) { AddRoutes(router_); }

  RouterOptions Options(std::string read_token) {
    RouterOptions o;
    o.admin_token = kAdmin;
    o.read_token = std::move(read_token);
    o.run_token_check = [](const std::string& id, std::string_view token) {
      return id == "7" && token == kRunToken;
    };
    o.metrics = &metrics_;
    return o;
  }

  static void AddRoutes(Router& r) {
    r.Add({"GET", "/healthz", Auth::kOpen, "health", Echo("health")});
    r.Add({"GET", "/api/v1/runs", Auth::kRead, "list", Echo("list"), {"limit"}});
    r.Add({"POST",
           "/api/v1/runs",
           Auth::kAdmin,
           "create",
           Echo("create"),
           {},
           {"application/json"},
           "application/json",
           201});
    r.Add({"GET", "/api/v1/runs/{id}", Auth::kRead, "one", Echo("one")});
    r.Add({"POST", "/api/v1/runs/{id}/samples", Auth::kRunToken, "ingest", Echo("ingest")});
    r.Add({"GET", "/api/v1/fits/{fid}/residuals", Auth::kRead, "res", Echo("res")});
    r.Add({"GET", "/boom", Auth::kOpen, "throws",
           [](Request&, const PathParams&, Reply) { throw std::runtime_error("kaboom"); }});
  }

  static Request Req(const std::string& method, const std::string& target,
                     const std::string& token = "") {
    Request r = MakeRequest(method, target);
    if (!token.empty()) r.headers["authorization"] = "Bearer " + token;
    return r;
  }

  Metrics metrics_;
  Router router_;
};

TEST_F(RouterTest, DispatchesWithParamsAndQuery) {
  Response r = router_.Call(Req("GET", "/api/v1/runs/42?from=1.5&x=a%20b", kRead));
  ASSERT_EQ(r.status, 200);
  const json j = json::parse(r.body);
  EXPECT_EQ(j["route"], "one");
  EXPECT_EQ(j["params"]["id"], "42");
  EXPECT_EQ(j["query"]["from"], "1.5");
  EXPECT_EQ(j["query"]["x"], "a b");

  r = router_.Call(Req("GET", "/api/v1/fits/9/residuals", kRead));
  ASSERT_EQ(r.status, 200);
  EXPECT_EQ(json::parse(r.body)["params"]["fid"], "9");
  // Trailing slash is the same path.
  EXPECT_EQ(router_.Call(Req("GET", "/healthz/")).status, 200);
}

// A parameter may hold an encoded '/': segments are split before decoding, so
// /runs/ESG%2F01 is the one-segment id "ESG/01" (an unencoded slash is two
// segments and matches no route).
TEST_F(RouterTest, EncodedSlashStaysInsideItsParameter) {
  Response r = router_.Call(Req("GET", "/api/v1/runs/ESG%2F01", kRead));
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(json::parse(r.body)["params"]["id"], "ESG/01");
  r = router_.Call(Req("GET", "/api/v1/fits/a%2Fb%20c/residuals", kRead));
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(json::parse(r.body)["params"]["fid"], "a/b c");
  EXPECT_EQ(router_.Call(Req("GET", "/api/v1/runs/ESG/01", kRead)).status, 404);
  // Literal segments are compared decoded.
  EXPECT_EQ(router_.Call(Req("GET", "/%68ealthz")).status, 200);
}

TEST_F(RouterTest, UnknownPathIs404JsonError) {
  Response r = router_.Call(Req("GET", "/api/v1/nothing"));
  EXPECT_EQ(r.status, 404);
  const json j = json::parse(r.body);
  EXPECT_EQ(j["error"]["code"], "not_found");
  EXPECT_TRUE(j["error"]["message"].is_string());
  EXPECT_EQ(router_.Call(Req("GET", "/api/v1/runs/1/extra/deep")).status, 404);
}

TEST_F(RouterTest, WrongMethodIs405WithAllow) {
  Response r = router_.Call(Req("DELETE", "/api/v1/runs", kAdmin));
  EXPECT_EQ(r.status, 405);
  EXPECT_EQ(json::parse(r.body)["error"]["code"], "method_not_allowed");
  bool allow = false;
  for (const auto& [k, v] : r.headers) {
    if (k == "Allow") {
      allow = true;
      EXPECT_EQ(v, "GET, POST");
    }
  }
  EXPECT_TRUE(allow);
}

TEST_F(RouterTest, AuthLevels) {
  // Open.
  EXPECT_EQ(router_.Call(Req("GET", "/healthz")).status, 200);
  // Read: read or admin token.
  EXPECT_EQ(router_.Call(Req("GET", "/api/v1/runs")).status, 401);
  EXPECT_EQ(router_.Call(Req("GET", "/api/v1/runs", "wrong")).status, 401);
  EXPECT_EQ(router_.Call(Req("GET", "/api/v1/runs", kRead)).status, 200);
  EXPECT_EQ(router_.Call(Req("GET", "/api/v1/runs", kAdmin)).status, 200);
  // Admin only.
  EXPECT_EQ(router_.Call(Req("POST", "/api/v1/runs", kRead)).status,
            403);  // a valid token, too low a role
  EXPECT_EQ(router_.Call(Req("POST", "/api/v1/runs", kAdmin)).status, 200);
  // Run token: that run's token, or admin.
  EXPECT_EQ(router_.Call(Req("POST", "/api/v1/runs/7/samples", kRunToken)).status, 200);
  EXPECT_EQ(router_.Call(Req("POST", "/api/v1/runs/8/samples", kRunToken)).status, 401);
  EXPECT_EQ(router_.Call(Req("POST", "/api/v1/runs/8/samples", kAdmin)).status, 200);
  EXPECT_EQ(router_.Call(Req("POST", "/api/v1/runs/7/samples")).status, 401);
  // 401 carries the JSON error and WWW-Authenticate.
  Response r = router_.Call(Req("POST", "/api/v1/runs", "nope"));
  EXPECT_EQ(json::parse(r.body)["error"]["code"], "unauthorized");
  ASSERT_FALSE(r.headers.empty());
  EXPECT_EQ(r.headers[0].first, "WWW-Authenticate");
}

TEST_F(RouterTest, ReadsOpenWithoutReadToken) {
  Router open(Options(""));
  AddRoutes(open);
  EXPECT_EQ(open.Call(Req("GET", "/api/v1/runs")).status, 200);
  EXPECT_EQ(open.Call(Req("POST", "/api/v1/runs")).status, 401);  // writes never open
}

TEST_F(RouterTest, HandlerExceptionBecomes500) {
  Response r = router_.Call(Req("GET", "/boom"));
  EXPECT_EQ(r.status, 500);
  EXPECT_EQ(json::parse(r.body)["error"]["code"], "internal");
}

TEST_F(RouterTest, CountsRequestsByRouteAndStatus) {
  router_.Call(Req("GET", "/api/v1/runs/1", kRead));
  router_.Call(Req("GET", "/api/v1/runs/2", kRead));
  router_.Call(Req("GET", "/api/v1/runs/2"));
  router_.Call(Req("GET", "/nope"));
  EXPECT_EQ(metrics_.HttpRequests("GET /api/v1/runs/{id}", 200), 2u);
  EXPECT_EQ(metrics_.HttpRequests("GET /api/v1/runs/{id}", 401), 1u);
  EXPECT_EQ(metrics_.HttpRequests("unmatched", 404), 1u);
  const std::string text = metrics_.RenderPrometheus();
  EXPECT_NE(text.find("servodrift_http_requests_total{route=\"GET /api/v1/runs/{id}\","
                      "status=\"200\"} 2"),
            std::string::npos);
}

TEST_F(RouterTest, OpenApiListsExactlyTheRoutes) {
  const json doc = router_.OpenApi("servodrift", "test");
  EXPECT_EQ(doc["openapi"], "3.1.0");
  std::set<std::pair<std::string, std::string>> documented, routed;
  for (const auto& [path, ops] : doc["paths"].items()) {
    for (const auto& [method, op] : ops.items()) {
      std::string m = method;
      for (char& c : m) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
      documented.emplace(m, path);
      EXPECT_TRUE(op.contains("summary"));
      EXPECT_TRUE(op.contains("responses"));
    }
  }
  for (const Route& r : router_.routes()) routed.emplace(r.method, r.pattern);
  EXPECT_EQ(documented, routed);
  // Path parameters are declared.
  const json& one = doc["paths"]["/api/v1/runs/{id}"]["get"];
  ASSERT_TRUE(one.contains("parameters"));
  EXPECT_EQ(one["parameters"][0]["name"], "id");
  EXPECT_EQ(one["parameters"][0]["in"], "path");
  EXPECT_TRUE(doc["paths"]["/api/v1/runs"]["post"]["responses"].contains("201"));
}

TEST(TokenEquals, ConstantTimeComparisonSemantics) {
  EXPECT_TRUE(TokenEquals("abc", "abc"));
  EXPECT_FALSE(TokenEquals("abc", "abd"));
  EXPECT_FALSE(TokenEquals("abc", "abcd"));
  EXPECT_FALSE(TokenEquals("", ""));
  EXPECT_FALSE(TokenEquals("x", ""));
}

TEST(ErrorMapping, OneTableForAllCodes) {
  using enum core::ErrorCode;
  EXPECT_EQ(HttpStatusForError(kNotFound), 404);
  EXPECT_EQ(HttpStatusForError(kAlreadyExists), 409);
  EXPECT_EQ(HttpStatusForError(kInvalidArgument), 400);
  EXPECT_EQ(HttpStatusForError(kWindowTooShort), 422);
  EXPECT_EQ(HttpStatusForError(kQueueFull), 503);
  // Failures of the store are temporary (503, Retry-After, the kind only);
  // other SQLite codes are bugs (500).
  EXPECT_EQ(HttpStatusForError(kSqliteIoerr), 503);
  EXPECT_EQ(HttpStatusForError(kSqliteFull), 503);
  EXPECT_EQ(HttpStatusForError(kSqliteConstraint), 500);
  const Response full = Response::FromError({kSqliteFull, "database or disk is full"});
  EXPECT_EQ(full.status, 503);
  EXPECT_EQ(json::parse(full.body)["error"]["code"], "storage_unavailable");
  EXPECT_EQ(full.body.find("database or disk"), std::string::npos) << full.body;
  EXPECT_TRUE(std::any_of(full.headers.begin(), full.headers.end(),
                          [](const auto& h) { return h.first == "Retry-After"; }));
  const Response r = Response::FromError({kRunNotActive, "finished"});
  EXPECT_EQ(r.status, 409);
  EXPECT_EQ(json::parse(r.body)["error"]["code"], "run_not_active");
  EXPECT_EQ(json::parse(r.body)["error"]["message"], "finished");
  const Response e = Response::Error(kNotImplemented, "no TRACE");
  EXPECT_EQ(e.status, 501);
  EXPECT_EQ(json::parse(e.body),
            json::parse(R"({"error":{"code":"not_implemented","message":"no TRACE"}})"));
}

// Every code has a status, and the statuses clients saw before the codes
// became one enumeration are unchanged: the ones below by name, every other
// code 500.
TEST(ErrorMapping, EveryCodeHasItsStatus) {
  const std::map<std::string, int> kExpected = {
      {"bad_request", 400},
      {"bad_json", 400},
      {"bad_header", 400},
      {"bad_row", 400},
      {"bad_method", 400},
      {"bad_param", 400},
      {"bad_window", 400},
      {"invalid_argument", 400},
      {"unsupported_media_type", 415},
      {"unauthorized", 401},
      {"forbidden", 403},
      {"not_found", 404},
      {"method_not_allowed", 405},
      {"already_exists", 409},
      {"run_not_active", 409},
      {"run_signed_off", 409},
      {"run_active", 409},
      {"run_deleted", 409},
      {"empty_period", 422},
      {"idempotency_conflict", 422},
      {"payload_too_large", 413},
      {"header_too_large", 431},
      {"too_many_requests", 429},
      {"empty_input", 422},
      {"empty_window", 422},
      {"window_too_short", 422},
      {"window_too_sparse", 422},
      {"no_convergence", 422},
      {"non_finite", 422},
      {"unsorted", 422},
      {"bad_plan", 422},
      {"corrupt_limits", 422},
      {"too_few_campaigns", 422},
      {"not_implemented", 501},
      {"busy", 503},
      {"queue_full", 503},
      {"not_ready", 503},
      {"too_many_connections", 503},
      {"too_many_streams", 503},
      {"storage_unavailable", 503},
      {"sqlite_full", 503},
      {"sqlite_ioerr", 503},
      {"sqlite_busy", 503},
      {"sqlite_locked", 503},
      {"sqlite_nomem", 503},
      {"sqlite_readonly", 503},
      {"sqlite_cantopen", 503},
      {"sqlite_protocol", 503},
      {"sqlite_corrupt", 503},
      {"sqlite_notadb", 503},
  };
  std::size_t named = 0;
  for (const core::ErrorCode c : core::kAllErrorCodes) {
    const std::string name(core::ErrorCodeName(c));
    const int status = HttpStatusForError(c);
    EXPECT_GE(status, 400) << name;
    EXPECT_LE(status, 599) << name;
    auto it = kExpected.find(name);
    if (it != kExpected.end()) ++named;
    EXPECT_EQ(status, it == kExpected.end() ? 500 : it->second) << name;
    // The body names the code by its wire string, with the same status.
    const Response r = Response::Error(c, "m");
    EXPECT_EQ(r.status, status) << name;
    EXPECT_EQ(json::parse(r.body)["error"]["code"], name);
  }
  EXPECT_EQ(named, kExpected.size()) << "a code of the table is not an enumerator";
}

TEST(MakeRequest, SplitsAndDecodesTarget) {
  Request r = MakeRequest("GET", "/a%2Fb/c?x=1&y=&z&w=a+b&x=2");
  EXPECT_EQ(r.path, "/a/b/c");
  EXPECT_EQ(r.query["x"], "2");
  EXPECT_EQ(r.query["y"], "");
  EXPECT_TRUE(r.query.count("z"));
  EXPECT_EQ(r.query["w"], "a b");
  r.headers["authorization"] = "bearer   tok ";
  EXPECT_EQ(r.BearerToken(), "tok");
  r.headers["authorization"] = "Basic dXNlcg==";
  EXPECT_EQ(r.BearerToken(), "");
  EXPECT_EQ(PercentDecode("%zz%4", false), "%zz%4");
}

}  // namespace
}  // namespace servodrift::server
