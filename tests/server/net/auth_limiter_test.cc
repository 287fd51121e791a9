// The failed-authentication limit (net/auth_limiter.h): the token bucket per
// address, its bounded memory, and the router's 429 with Retry-After; the
// token-strength rule (net/router.h WeakTokenReason).
#include "net/auth_limiter.h"

#include <gtest/gtest.h>

#include <chrono>
#include <memory>
#include <string>

#include "net/router.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;
using Clock = AuthFailureLimiter::Clock;

constexpr char kAdmin[] = "0f1e2d3c4b5a69788796a5b4c3d2e1f00f1e2d3c4b5a69788796a5b4c3d2e1f0";

TEST(AuthFailureLimiterTest, BlocksAfterTheBurstAndRefillsOverTheWindow) {
  AuthFailureLimiter l({.max_failures = 3, .window = 3000ms, .max_addresses = 100});
  const auto t0 = Clock::now();
  for (int i = 0; i < 3; ++i) {
    EXPECT_FALSE(l.Blocked("10.0.0.1", t0)) << i;
    l.Failure("10.0.0.1", t0);
  }
  auto wait = l.Blocked("10.0.0.1", t0);
  ASSERT_TRUE(wait);
  EXPECT_EQ(*wait, 1000ms);                 // one token per second
  EXPECT_FALSE(l.Blocked("10.0.0.2", t0));  // per address
  EXPECT_TRUE(l.Blocked("10.0.0.1", t0 + 999ms));
  EXPECT_FALSE(l.Blocked("10.0.0.1", t0 + 1000ms));
  l.Failure("10.0.0.1", t0 + 1000ms);
  EXPECT_TRUE(l.Blocked("10.0.0.1", t0 + 1000ms));
}

TEST(AuthFailureLimiterTest, MemoryIsBoundedByEvictingTheLeastRecent) {
  AuthFailureLimiter l({.max_failures = 1, .window = 60s, .max_addresses = 4});
  const auto t0 = Clock::now();
  for (int i = 0; i < 1000; ++i) l.Failure("10.1." + std::to_string(i), t0);
  EXPECT_EQ(l.tracked(), 4u);
  EXPECT_TRUE(l.Blocked("10.1.999", t0));
  EXPECT_FALSE(l.Blocked("10.1.0", t0));  // evicted: starts afresh
}

TEST(AuthFailureLimiterTest, ZeroDisables) {
  AuthFailureLimiter l({.max_failures = 0, .window = 60s, .max_addresses = 4});
  for (int i = 0; i < 100; ++i) l.Failure("10.0.0.1");
  EXPECT_FALSE(l.Blocked("10.0.0.1"));
  EXPECT_EQ(l.tracked(), 0u);
}

Request Req(const std::string& token, const std::string& from) {
  Request r = MakeRequest("GET", "/admin");
  r.headers["authorization"] = "Bearer " + token;
  r.remote = from;
  return r;
}

// 2,000 wrong tokens from one address: 401 up to the limit, then 429 with
// Retry-After; meanwhile the correct token from another address works.
TEST(AuthFailureLimiterTest, RouterAnswers429AfterTheThresholdPerAddress) {
  RouterOptions o;
  o.admin_token = kAdmin;
  o.auth_limiter = std::make_shared<AuthFailureLimiter>(
      AuthLimiterOptions{.max_failures = 10, .window = 60s, .max_addresses = 100});
  Router router(o);
  router.Add(Route{"GET", "/admin", Auth::kAdmin, "admin",
                   [](Request&, const PathParams&, Reply r) { r(Response::Text(200, "ok")); }});
  router.Add(Route{"GET", "/healthz", Auth::kOpen, "open",
                   [](Request&, const PathParams&, Reply r) { r(Response::Text(200, "ok")); }});
  int unauthorized = 0, limited = 0;
  for (int i = 0; i < 2000; ++i) {
    const Response r = router.Call(Req("wrong-" + std::to_string(i), "192.0.2.7"));
    if (r.status == 401) ++unauthorized;
    if (r.status == 429) {
      ++limited;
      bool retry_after = false;
      for (const auto& [k, v] : r.headers) retry_after |= k == "Retry-After" && std::stoi(v) >= 1;
      EXPECT_TRUE(retry_after) << "429 without Retry-After";
    }
  }
  EXPECT_EQ(unauthorized, 10);
  EXPECT_EQ(limited, 1990);
  // The blocked address is refused even with the right token; another is not.
  EXPECT_EQ(router.Call(Req(kAdmin, "192.0.2.7")).status, 429);
  EXPECT_EQ(router.Call(Req(kAdmin, "192.0.2.8")).status, 200);
  // Open routes are never limited.
  Request h = MakeRequest("GET", "/healthz");
  h.remote = "192.0.2.7";
  EXPECT_EQ(router.Call(h).status, 200);
}

TEST(WeakTokenReasonTest, TheRule) {
  EXPECT_FALSE(WeakTokenReason(kAdmin));                              // 64 hex
  EXPECT_FALSE(WeakTokenReason("0123456789abcdef0123456789abcdef"));  // 32 hex
  EXPECT_TRUE(WeakTokenReason("0123456789abcdef0123456789abcde"));    // 31 hex
  EXPECT_FALSE(WeakTokenReason("Zm9vYmFyYmF6cXV4MTIzNDU2"));          // 24 base64
  EXPECT_FALSE(WeakTokenReason("QUJDREVGR0hJSktMTU5PUF"));            // 22 base64
  EXPECT_TRUE(WeakTokenReason("QUJDREVGR0hJSktMTU5PU"));              // 21 base64
  EXPECT_FALSE(WeakTokenReason("a!b@c#d$e%f^g&h*i(j)"));              // 20 printable
  EXPECT_TRUE(WeakTokenReason("a"));
  EXPECT_TRUE(WeakTokenReason("test-admin-token"));
  EXPECT_TRUE(WeakTokenReason(std::string(64, 'a')));                 // 1 distinct
  EXPECT_TRUE(WeakTokenReason("0123456789abcdef 0123456789abcdef"));  // a space
  auto why = WeakTokenReason("abc");
  ASSERT_TRUE(why);
  EXPECT_NE(why->find("32 hex digits"), std::string::npos) << *why;
}

}  // namespace
}  // namespace servodrift::server
