// The HTTP server under abuse (net/http_server.h admission): the reserve
// beyond max_connections for health probes and admin calls, the cap on
// long-lived streams and the drop of a stream whose client stopped reading,
// the per-address limit, and the failed-token limit end to end.
#include <gtest/gtest.h>
#include <sys/socket.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "metrics/metrics.h"
#include "net/auth_limiter.h"
#include "net/http_server.h"
#include "net/router.h"
#include "support/http_client.h"
#include "support/wait_for.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;
using Client = test_support::HttpClient;
using test_support::HttpRequest;

constexpr char kAdmin[] = "7d1c9e3a5b0f2d4c6e8a1b3d5f7e9c0a2b4d6f8e0c1a3b5d7f9e2c4a6b8d0f1e";

using test_support::WaitFor;

class HttpAdmissionTest : public ::testing::Test {
 protected:
  void Start(ServerLimits limits, std::shared_ptr<AuthFailureLimiter> limiter = nullptr) {
    RouterOptions ro;
    ro.admin_token = kAdmin;
    ro.auth_limiter = std::move(limiter);
    router_ = std::make_unique<Router>(ro);
    const auto ok = [](Request&, const PathParams&, Reply r) { r(Response::Text(200, "ok")); };
    router_->Add(Route{"GET", "/healthz", Auth::kOpen, "", ok});
    router_->Add(Route{"GET", "/readyz", Auth::kOpen, "", ok});
    router_->Add(Route{"GET", "/other", Auth::kOpen, "", ok});
    router_->Add(Route{"POST", "/admin", Auth::kAdmin, "", ok});
    // A Server-Sent Events stream: `chunk_bytes` every poll.
    router_->Add(
        Route{"GET", "/events", Auth::kOpen, "", [this](Request&, const PathParams&, Reply r) {
                Response res;
                res.content_type = "text/event-stream";
                res.stream_poll = 10ms;
                const std::size_t n = chunk_bytes_;
                res.stream = [n]() -> std::optional<std::string> {
                  return ": " + std::string(n, 'x') + "\n\n";
                };
                r(std::move(res));
              }});
    HttpServerOptions o;
    o.limits = limits;
    o.io_threads = 2;
    o.trusted_proxies = trusted_proxies_;
    o.reserved_request = [](const Request& req) {
      return req.path == "/healthz" || req.path == "/readyz" ||
             TokenEquals(req.BearerToken(), kAdmin);
    };
    server_ = std::make_unique<HttpServer>(
        o, [this](Request req, Reply reply) { router_->Dispatch(std::move(req), reply); },
        &metrics_);
    auto bound = server_->Start();
    ASSERT_TRUE(bound.ok()) << bound.error().message;
    port_ = bound->port;
  }
  void TearDown() override {
    if (server_) server_->Shutdown(1000ms);
  }

  // Opens an event stream and reads its head (200) or its refusal.
  std::unique_ptr<Client> OpenStream(int* status, const char* from = nullptr) {
    auto c = std::make_unique<Client>(port_, from);
    EXPECT_TRUE(c->Send(HttpRequest("GET", "/events")));
    EXPECT_TRUE(c->ReadUntil("\r\n\r\n", 5000ms));
    const std::string& got = c->buffered();
    *status = got.size() > 12 ? std::stoi(got.substr(9, 3)) : 0;
    return c;
  }

  Metrics metrics_;
  std::unique_ptr<Router> router_;
  std::unique_ptr<HttpServer> server_;
  std::uint16_t port_ = 0;
  std::size_t chunk_bytes_ = 8;
  std::vector<std::string> trusted_proxies_;
};

std::string WithRealIp(std::string request, const std::string& ip) {
  return request.insert(request.find("\r\n") + 2, "X-Real-IP: " + ip + "\r\n");
}

// The general cap held by event streams and by slow clients that never send
// a request: /healthz, /readyz and an admin request are still answered, from
// the reserve; any other request gets the 503.
TEST_F(HttpAdmissionTest, ReserveServesHealthAndAdminWhileTheCapIsHeld) {
  ServerLimits l;
  l.max_connections = 8;
  l.reserved_connections = 4;
  l.max_connections_per_address = 0;
  Start(l);
  std::vector<std::unique_ptr<Client>> held;
  for (int i = 0; i < 4; ++i) {
    int status = 0;
    held.push_back(OpenStream(&status));
    ASSERT_EQ(status, 200);
  }
  for (int i = 0; i < 4; ++i) held.push_back(std::make_unique<Client>(port_));  // slow, silent
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 8; }));

  const auto t0 = std::chrono::steady_clock::now();
  auto health = test_support::Fetch(port_, "GET", "/healthz", "", "", "", 5000ms);
  const auto health_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  std::printf("/healthz with the cap held: %.2f ms\n", health_ms);
  auto ready = test_support::Fetch(port_, "GET", "/readyz", "", "", "", 5000ms);
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->status, 200);
  auto admin =
      test_support::Fetch(port_, "POST", "/admin", kAdmin, "{}", "application/json", 5000ms);
  ASSERT_TRUE(admin);
  EXPECT_EQ(admin->status, 200);
  EXPECT_NE(admin->head.find("Connection: close"), std::string::npos) << admin->head;
  auto other = test_support::Fetch(port_, "GET", "/other", "", "", "", 5000ms);
  ASSERT_TRUE(other);
  EXPECT_EQ(other->status, 503);
  EXPECT_NE(other->body.find("too_many_connections"), std::string::npos);
  // A wrong admin token is no pass into the reserve.
  auto wrong =
      test_support::Fetch(port_, "POST", "/admin", "nope", "{}", "application/json", 5000ms);
  ASSERT_TRUE(wrong);
  EXPECT_EQ(wrong->status, 503);
  // Both refusals are of the reserve, neither of a cap at accept time.
  EXPECT_EQ(metrics_.connections_refused.value("reserved_only"), 2u);
  EXPECT_EQ(metrics_.connections_refused.value("max_connections"), 0u);
  EXPECT_EQ(metrics_.connections_refused.value("max_connections_per_address"), 0u);
}

// A silent connection in the reserve is dropped after the short head
// deadline (2 s), freeing its slot, not after read_timeout (30 s).
TEST_F(HttpAdmissionTest, SilentReservedConnectionIsDroppedQuickly) {
  ServerLimits l;
  l.max_connections = 1;
  l.reserved_connections = 1;
  l.max_connections_per_address = 0;
  Start(l);
  Client holder(port_);
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 1; }));
  Client squatter(port_);
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 2; }));
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_TRUE(squatter.ClosedWithin(5000ms));
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 4000ms);
  EXPECT_TRUE(holder.Send(HttpRequest("GET", "/other")));
  auto r = holder.Read();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);  // still within its read_timeout
}

TEST_F(HttpAdmissionTest, StreamCapIsEnforcedAndFreedWhenAStreamEnds) {
  ServerLimits l;
  l.max_streams = 2;
  Start(l);
  int s1 = 0, s2 = 0, s3 = 0;
  auto a = OpenStream(&s1);
  auto b = OpenStream(&s2);
  auto c = OpenStream(&s3);
  EXPECT_EQ(s1, 200);
  EXPECT_EQ(s2, 200);
  EXPECT_EQ(s3, 503);
  EXPECT_NE(c->buffered().find("Retry-After"), std::string::npos);
  ASSERT_TRUE(c->ReadUntil("too_many_streams", 2000ms));
  // Ordinary requests are not affected.
  auto other = test_support::Fetch(port_, "GET", "/other", "", "", "", 5000ms);
  ASSERT_TRUE(other);
  EXPECT_EQ(other->status, 200);
  a.reset();  // the client goes away: its slot comes back
  ASSERT_TRUE(WaitFor([&] {
    int s = 0;
    auto d = OpenStream(&s);
    return s == 200;
  }));
}

// A stream client that stops reading: once the kernel buffers are full the
// chunk write misses stream_write_timeout and the connection is dropped.
TEST_F(HttpAdmissionTest, NonReadingStreamClientIsDropped) {
  ServerLimits l;
  l.max_streams = 1;
  l.stream_write_timeout = 300ms;
  chunk_bytes_ = 64 * 1024;
  Start(l);
  int status = 0;
  auto c = std::make_unique<Client>(port_);
  ASSERT_TRUE(c->Send(HttpRequest("GET", "/events")));  // and never reads
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 1; }));
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 0; }, 20000ms));
  std::printf("non-reading stream dropped after %.2f s\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  // Its slot is free again.
  chunk_bytes_ = 8;
  auto d = OpenStream(&status);
  EXPECT_EQ(status, 200);
}

TEST_F(HttpAdmissionTest, PerAddressLimit) {
  ServerLimits l;
  l.max_connections_per_address = 2;
  Start(l);
  Client a(port_, "127.0.0.1"), b(port_, "127.0.0.1");
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 2; }));
  Client c(port_, "127.0.0.1");
  auto refused = c.Read(5000ms);
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->status, 503);
  EXPECT_NE(refused->body.find("too_many_connections"), std::string::npos);
  EXPECT_EQ(metrics_.connections_refused.value("max_connections_per_address"), 1u);
  EXPECT_EQ(metrics_.connections_refused.value(), 1u) << "under that reason only";
  Client d(port_, "127.0.0.2");
  ASSERT_TRUE(d.Send(HttpRequest("GET", "/other")));
  auto ok = d.Read(5000ms);
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
}

// 2,000 wrong admin tokens on one keep-alive connection: 401 up to the
// limit, then 429 with Retry-After; the right token from another address
// works meanwhile.
TEST_F(HttpAdmissionTest, WrongTokensGet429WithRetryAfterAfterTheThreshold) {
  ServerLimits l;
  Start(l, std::make_shared<AuthFailureLimiter>(
               AuthLimiterOptions{.max_failures = 10, .window = 60s, .max_addresses = 1000}));
  Client c(port_, "127.0.0.1");
  int unauthorized = 0, limited = 0, retry_after = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 2000; ++i) {
    ASSERT_TRUE(c.Send(HttpRequest("POST", "/admin", "wrong-" + std::to_string(i), "{}")));
    auto r = c.Read(5000ms);
    ASSERT_TRUE(r) << i;
    if (r->status == 401) ++unauthorized;
    if (r->status == 429) ++limited;
    if (r->status == 429 && r->head.find("Retry-After: ") != std::string::npos) ++retry_after;
  }
  std::printf("2000 wrong tokens: %.3f s\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  EXPECT_EQ(unauthorized, 10);
  EXPECT_EQ(limited, 1990);
  EXPECT_EQ(retry_after, 1990);
  Client other(port_, "127.0.0.2");
  ASSERT_TRUE(other.Send(HttpRequest("POST", "/admin", kAdmin, "{}")));
  auto ok = other.Read(5000ms);
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
}

// Behind a trusted reverse proxy the failed-token limit keys on X-Real-IP;
// from any other peer the header is ignored.
TEST_F(HttpAdmissionTest, TrustedProxyNamesTheClientForTheTokenLimit) {
  trusted_proxies_ = {"127.0.0.1"};
  Start(ServerLimits{}, std::make_shared<AuthFailureLimiter>(AuthLimiterOptions{
                            .max_failures = 3, .window = 60s, .max_addresses = 100}));
  const auto post = [&](Client& c, const std::string& token, const std::string& ip) {
    EXPECT_TRUE(c.Send(WithRealIp(HttpRequest("POST", "/admin", token, "{}"), ip)));
    auto r = c.Read(5000ms);
    return r ? r->status : 0;
  };
  Client proxy(port_, "127.0.0.1");
  for (int i = 0; i < 3; ++i) EXPECT_EQ(post(proxy, "wrong", "192.0.2.1"), 401);
  EXPECT_EQ(post(proxy, "wrong", "192.0.2.1"), 429);
  EXPECT_EQ(post(proxy, kAdmin, "192.0.2.1"), 429);
  EXPECT_EQ(post(proxy, kAdmin, "192.0.2.2"), 200);  // another client behind the proxy
  Client direct(port_, "127.0.0.2");                 // not trusted: the header is ignored
  for (int i = 0; i < 3; ++i) EXPECT_EQ(post(direct, "wrong", "192.0.2.3"), 401);
  EXPECT_EQ(post(direct, kAdmin, "192.0.2.4"), 429);
}

}  // namespace
}  // namespace servodrift::server
