// Router: roles. A route declares the least role it needs (Auth), the router
// resolves the bearer token to an identity (the two built-in tokens, else
// RouterOptions::resolve_identity), hands it to the handler and answers 401
// for no identity, 403 for a role below the route's.
#include <gtest/gtest.h>

#include <chrono>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "net/auth_limiter.h"
#include "net/router.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr char kAdmin[] = "admin-secret";
constexpr char kRead[] = "read-secret";

// Named keys: token → identity.
const std::map<std::string, Identity>& Keys() {
  static const std::map<std::string, Identity> keys = {
      {"viewer-key", {"vera", Role::kViewer}},
      {"operator-key", {"otto", Role::kOperator}},
      {"qa-key", {"quinn", Role::kQa}},
      {"admin-key", {"ada", Role::kAdmin}},
  };
  return keys;
}

Handler WhoAmI() {
  return [](Request& req, const PathParams&, Reply reply) {
    reply(Response::Json(
        200, {{"name", req.identity ? json(req.identity->name) : json(nullptr)},
              {"role", req.identity ? json(RoleName(req.identity->role)) : json(nullptr)}}));
  };
}

RouterOptions Options(std::string read_token) {
  RouterOptions o;
  o.admin_token = kAdmin;
  o.read_token = std::move(read_token);
  o.resolve_identity = [](std::string_view token) -> std::optional<Identity> {
    auto it = Keys().find(std::string(token));
    if (it == Keys().end()) return std::nullopt;
    return it->second;
  };
  o.run_token_check = [](const std::string& id, std::string_view token) {
    return id == "7" && token == "run-7-token";
  };
  return o;
}

void AddRoutes(Router& r) {
  r.Add({"GET", "/read", Auth::kRead, "read", WhoAmI()});
  r.Add({"POST", "/operate", Auth::kOperator, "operate", WhoAmI()});
  r.Add({"POST", "/signoff", Auth::kQa, "signoff", WhoAmI()});
  r.Add({"POST", "/admin", Auth::kAdmin, "admin", WhoAmI()});
  r.Add({"POST", "/runs/{id}/samples", Auth::kRunToken, "ingest", WhoAmI()});
}

Request Req(const std::string& method, const std::string& target, const std::string& token) {
  Request r = MakeRequest(method, target);
  if (!token.empty()) r.headers["authorization"] = "Bearer " + token;
  return r;
}

TEST(RouterRoles, EachRoleOnARouteOfEachLevel) {
  Router router(Options(kRead));
  AddRoutes(router);
  struct Level {
    const char* method;
    const char* path;
    Role need;
  };
  const Level levels[] = {{"GET", "/read", Role::kViewer},
                          {"POST", "/operate", Role::kOperator},
                          {"POST", "/signoff", Role::kQa},
                          {"POST", "/admin", Role::kAdmin}};
  std::map<std::string, Role> tokens;
  for (const auto& [token, id] : Keys()) tokens[token] = id.role;
  tokens[kAdmin] = Role::kAdmin;
  tokens[kRead] = Role::kViewer;
  for (const Level& l : levels) {
    for (const auto& [token, role] : tokens) {
      const Response r = router.Call(Req(l.method, l.path, token));
      const int want = role >= l.need ? 200 : 403;
      EXPECT_EQ(r.status, want) << l.path << " with the " << RoleName(role) << " token " << token
                                << ": " << r.body;
      if (want == 403) {
        EXPECT_EQ(json::parse(r.body)["error"]["code"], "forbidden");
        EXPECT_TRUE(
            json::parse(r.body)["error"]["message"].get<std::string>().starts_with("forbidden: "));
        EXPECT_NE(r.body.find(RoleName(l.need)), std::string::npos) << r.body;
      }
    }
    // No token and an unknown one: 401.
    EXPECT_EQ(router.Call(Req(l.method, l.path, "")).status, 401) << l.path;
    EXPECT_EQ(router.Call(Req(l.method, l.path, "nobody-key")).status, 401) << l.path;
  }
}

TEST(RouterRoles, TheHandlerSeesTheIdentity) {
  Router router(Options(kRead));
  AddRoutes(router);
  json j = json::parse(router.Call(Req("POST", "/signoff", "qa-key")).body);
  EXPECT_EQ(j["name"], "quinn");
  EXPECT_EQ(j["role"], "qa");
  j = json::parse(router.Call(Req("POST", "/admin", kAdmin)).body);
  EXPECT_EQ(j["name"], "admin");
  EXPECT_EQ(j["role"], "admin");
  j = json::parse(router.Call(Req("GET", "/read", kRead)).body);
  EXPECT_EQ(j["name"], "reader");
  EXPECT_EQ(j["role"], "viewer");
}

TEST(RouterRoles, ReadsAreOpenWithoutAReadToken) {
  Router router(Options(""));
  AddRoutes(router);
  Response r = router.Call(Req("GET", "/read", ""));
  EXPECT_EQ(r.status, 200);
  EXPECT_TRUE(json::parse(r.body)["name"].is_null());
  // A key still names its holder on an open read.
  EXPECT_EQ(json::parse(router.Call(Req("GET", "/read", "qa-key")).body)["name"], "quinn");
  // Writes still need a role.
  EXPECT_EQ(router.Call(Req("POST", "/operate", "")).status, 401);
  EXPECT_EQ(router.Call(Req("POST", "/operate", "viewer-key")).status, 403);
}

TEST(RouterRoles, RunTokenRoutesTakeTheRunTokenOrAnOperator) {
  Router router(Options(kRead));
  AddRoutes(router);
  EXPECT_EQ(router.Call(Req("POST", "/runs/7/samples", "run-7-token")).status, 200);
  EXPECT_EQ(router.Call(Req("POST", "/runs/8/samples", "run-7-token")).status, 401);
  EXPECT_EQ(router.Call(Req("POST", "/runs/8/samples", "operator-key")).status, 200);
  EXPECT_EQ(router.Call(Req("POST", "/runs/8/samples", "viewer-key")).status, 403);
}

TEST(RouterRoles, ForbiddenIsNotAFailedAuthentication) {
  RouterOptions o = Options(kRead);
  AuthLimiterOptions lo;
  lo.max_failures = 2;
  lo.window = std::chrono::hours(1);  // nothing refills during the test
  o.auth_limiter = std::make_shared<AuthFailureLimiter>(lo);
  Router router(std::move(o));
  AddRoutes(router);
  for (int i = 0; i < 5; ++i) {
    Request r = Req("POST", "/admin", "viewer-key");
    r.remote = "10.0.0.1";
    EXPECT_EQ(router.Call(std::move(r)).status, 403);
  }
  // Wrong tokens do count: after the burst the address is blocked.
  for (int i = 0; i < 2; ++i) {
    Request r = Req("POST", "/admin", "wrong");
    r.remote = "10.0.0.1";
    EXPECT_EQ(router.Call(std::move(r)).status, 401);
  }
  Request r = Req("POST", "/admin", "admin-key");
  r.remote = "10.0.0.1";
  EXPECT_EQ(router.Call(std::move(r)).status, 429);
}

TEST(RouterRoles, RoleNamesRoundTrip) {
  for (const Role r : {Role::kViewer, Role::kOperator, Role::kQa, Role::kAdmin}) {
    EXPECT_EQ(ParseRole(RoleName(r)), r);
  }
  EXPECT_FALSE(ParseRole("root").has_value());
  EXPECT_FALSE(RequiredRole(Auth::kOpen).has_value());
  EXPECT_EQ(RequiredRole(Auth::kRunToken), Role::kOperator);
}

}  // namespace
}  // namespace servodrift::server
