// The Beast HTTP server on loopback, port 0: keep-alive, limits (413/431),
// slow clients cut off without stalling others, the connection cap, handler
// exceptions, chunked streaming and graceful shutdown.
#include "net/http_server.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <optional>
#include <string>
#include <thread>

#include "metrics/metrics.h"
#include "support/http_client.h"
#include "support/wait_for.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;

using Client = test_support::HttpClient;

std::string Get(const std::string& path, bool close = false) {
  return "GET " + path + " HTTP/1.1\r\nHost: x\r\n" + (close ? "Connection: close\r\n" : "") +
         "\r\n";
}

class HttpServerTest : public ::testing::Test {
 protected:
  void Start(ServerLimits limits = {}, int threads = 2) {
    HttpServerOptions o;
    o.limits = limits;
    o.io_threads = threads;
    server_ = std::make_unique<HttpServer>(
        o, [this](Request req, Reply reply) { Handle(std::move(req), std::move(reply)); },
        &metrics_);
    auto bound = server_->Start();
    ASSERT_TRUE(bound.ok()) << bound.error().message;
    ASSERT_NE(bound->port, 0);
    port_ = bound->port;
  }
  void TearDown() override {
    if (server_) server_->Shutdown(1000ms);
    for (auto& t : workers_) t.join();
  }

  void Handle(Request req, Reply reply) {
    if (req.path == "/throw") throw std::runtime_error("handler bug");
    if (req.path == "/slow") {
      slow_started_ = true;
      // Replies later from another thread, as a fit or a commit would; late
      // on purpose, so that the request is in flight during a shutdown.
      workers_.emplace_back([reply] {
        std::this_thread::sleep_for(300ms);
        reply(Response::Text(200, "slow done"));
      });
      return;
    }
    if (req.path == "/stream") {
      auto n = std::make_shared<int>(0);
      Response r;
      r.content_type = "text/csv";
      r.stream = [n]() -> std::optional<std::string> {
        if (*n == 3) return std::nullopt;
        return "chunk" + std::to_string((*n)++) + "\n";
      };
      return reply(std::move(r));
    }
    reply(Response::Text(200, req.method + " " + req.path + " " + std::to_string(req.body.size())));
  }

  Metrics metrics_;
  std::unique_ptr<HttpServer> server_;
  std::uint16_t port_ = 0;
  std::vector<std::thread> workers_;
  std::atomic<bool> slow_started_{false};
};

TEST_F(HttpServerTest, KeepAliveServesManyRequestsOnOneConnection) {
  Start();
  Client c(port_);
  ASSERT_TRUE(c.connected());
  for (int i = 0; i < 5; ++i) {
    ASSERT_TRUE(c.Send(Get("/r" + std::to_string(i))));
    auto r = c.Read();
    ASSERT_TRUE(r) << "request " << i;
    EXPECT_EQ(r->status, 200);
    EXPECT_EQ(r->body, "GET /r" + std::to_string(i) + " 0");
  }
  // Pipelined: two requests in one write, answered in order.
  ASSERT_TRUE(c.Send(Get("/a") + "POST /b HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\n\r\nxyz"));
  auto a = c.Read();
  auto b = c.Read();
  ASSERT_TRUE(a && b);
  EXPECT_EQ(a->body, "GET /a 0");
  EXPECT_EQ(b->body, "POST /b 3");
  EXPECT_EQ(server_->live_connections(), 1u);
  EXPECT_EQ(metrics_.live_connections.value(), 1);
  // Connection: close is honoured.
  ASSERT_TRUE(c.Send(Get("/last", true)));
  ASSERT_TRUE(c.Read());
  EXPECT_TRUE(c.ClosedWithin(2000ms));
}

TEST_F(HttpServerTest, OversizedBodyIs413AndHeaderIs431) {
  ServerLimits l;
  l.body_limit_bytes = 1024;
  l.header_limit_bytes = 512;
  Start(l);
  {
    Client c(port_);
    ASSERT_TRUE(c.Send("POST /x HTTP/1.1\r\nHost: x\r\nContent-Length: 100000\r\n\r\n"));
    auto r = c.Read();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 413);
    EXPECT_NE(r->body.find("payload_too_large"), std::string::npos);
    EXPECT_TRUE(c.ClosedWithin(2000ms));
  }
  {
    Client c(port_);
    ASSERT_TRUE(
        c.Send("GET /x HTTP/1.1\r\nHost: x\r\nX-Big: " + std::string(2000, 'a') + "\r\n\r\n"));
    auto r = c.Read();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 431);
  }
  {
    // At the limit is fine.
    Client c(port_);
    ASSERT_TRUE(c.Send("POST /x HTTP/1.1\r\nHost: x\r\nContent-Length: 1024\r\n\r\n" +
                       std::string(1024, 'b')));
    auto r = c.Read();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_EQ(r->body, "POST /x 1024");
  }
  {
    Client c(port_);
    ASSERT_TRUE(c.Send("NOT HTTP AT ALL\r\n\r\n"));
    auto r = c.Read();
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
  }
}

// A transfer coding the server cannot decode leaves the body undelimited:
// 501 and close, and the body's bytes are never run as a second request.
TEST_F(HttpServerTest, UnknownTransferCodingIs501AndClosesTheConnection) {
  Start();
  const std::string smuggled = "GET /smuggled HTTP/1.1\r\nHost: x\r\n\r\n";
  for (const std::string coding : {"xchunked", "gzip, chunked", "chunked, gzip", "identity"}) {
    Client c(port_);
    ASSERT_TRUE(c.Send("POST /x HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: " + coding + "\r\n\r\n" +
                       smuggled));
    auto r = c.Read();
    ASSERT_TRUE(r) << coding;
    EXPECT_EQ(r->status, 501) << coding;
    EXPECT_NE(r->body.find("not_implemented"), std::string::npos) << coding;
    EXPECT_FALSE(c.Read(500ms)) << coding << ": the body was answered as a request";
    EXPECT_TRUE(c.ClosedWithin(2000ms)) << coding;
  }
  // Chunked (any case) still works.
  Client c(port_);
  ASSERT_TRUE(
      c.Send("POST /x HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: Chunked\r\n\r\n"
             "3\r\nxyz\r\n0\r\n\r\n"));
  auto r = c.Read();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(r->body, "POST /x 3");
}

// curl sends `Expect: 100-continue` for bodies over 1 MB and waits ~1 s for
// the interim answer before sending the body.
TEST_F(HttpServerTest, ExpectContinueIsAnsweredBeforeTheBody) {
  ServerLimits limits;
  limits.body_limit_bytes = 1000;
  Start(limits);
  Client c(port_);
  ASSERT_TRUE(
      c.Send("POST /up HTTP/1.1\r\nHost: x\r\nExpect: 100-continue\r\nContent-Length: 5\r\n\r\n"));
  auto interim = c.Read(500ms);
  ASSERT_TRUE(interim) << "no 100 Continue";
  EXPECT_EQ(interim->status, 100);
  ASSERT_TRUE(c.Send("hello"));
  auto r = c.Read();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(r->body, "POST /up 5");
  // A declared body over the limit is refused at once, without asking for it.
  Client big(port_);
  ASSERT_TRUE(big.Send(
      "POST /up HTTP/1.1\r\nHost: x\r\nExpect: 100-continue\r\nContent-Length: 5000\r\n\r\n"));
  auto refused = big.Read(500ms);
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->status, 413);
}

TEST_F(HttpServerTest, SlowClientIsCutOffWithoutStallingOthers) {
  ServerLimits l;
  l.read_timeout = 400ms;
  Start(l, 1);  // one I/O thread: a stall would show
  Client slow(port_);
  ASSERT_TRUE(slow.Send("GET /slowloris HTTP/1.1\r\nHo"));  // and never more
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 20; ++i) {
    Client fast(port_);
    const auto s = std::chrono::steady_clock::now();
    ASSERT_TRUE(fast.Send(Get("/fast", true)));
    auto r = fast.Read(2000ms);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_LT(std::chrono::steady_clock::now() - s, 200ms);
  }
  EXPECT_TRUE(slow.ClosedWithin(3000ms));
  const auto cut = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(cut, 350ms);
  EXPECT_LT(cut, 3000ms);
}

TEST_F(HttpServerTest, ConnectionCapRefusesBeyondMax) {
  ServerLimits l;
  l.max_connections = 2;
  l.reserved_connections = 0;  // the reserve: http_admission_test.cc
  Start(l);
  Client a(port_), b(port_);
  for (Client* c : {&a, &b}) {
    ASSERT_TRUE(c->Send(Get("/hold")));
    ASSERT_TRUE(c->Read());
  }
  Client third(port_);
  auto r = third.Read(2000ms);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 503);
  EXPECT_NE(r->body.find("too_many_connections"), std::string::npos);
  EXPECT_EQ(metrics_.connections_refused.value(), 1u);
  EXPECT_EQ(metrics_.connections_refused.value("max_connections"), 1u) << "labelled by the cap";
  EXPECT_NE(metrics_.RenderPrometheus().find(
                "servodrift_connections_refused_total{reason=\"max_connections\"} 1\n"),
            std::string::npos);
  // The held connections still work; after one closes, a new one is served.
  ASSERT_TRUE(a.Send(Get("/again")));
  ASSERT_TRUE(a.Read());
  ASSERT_TRUE(b.Send(Get("/bye", true)));
  ASSERT_TRUE(b.Read());
  ASSERT_TRUE(b.ClosedWithin(2000ms));
  ASSERT_TRUE(test_support::WaitFor([&] { return server_->live_connections() < 2; }));  // b is gone
  Client fourth(port_);
  ASSERT_TRUE(fourth.Send(Get("/new")));
  auto ok = fourth.Read();
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
}

TEST_F(HttpServerTest, HandlerExceptionIs500AndConnectionSurvives) {
  Start();
  Client c(port_);
  ASSERT_TRUE(c.Send(Get("/throw")));
  auto r = c.Read();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 500);
  EXPECT_NE(r->body.find("\"internal\""), std::string::npos);
  ASSERT_TRUE(c.Send(Get("/after")));
  auto again = c.Read();
  ASSERT_TRUE(again);
  EXPECT_EQ(again->status, 200);
}

TEST_F(HttpServerTest, StreamsChunkedBodies) {
  Start();
  Client c(port_);
  ASSERT_TRUE(c.Send(Get("/stream")));
  auto r = c.Read();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_NE(r->head.find("chunked"), std::string::npos);
  EXPECT_EQ(r->body, "chunk0\nchunk1\nchunk2\n");
  ASSERT_TRUE(c.Send(Get("/next")));  // keep-alive after a stream
  ASSERT_TRUE(c.Read());
}

TEST_F(HttpServerTest, GracefulShutdownFinishesInFlightRequests) {
  Start();
  Client idle(port_);
  ASSERT_TRUE(idle.Send(Get("/idle")));
  ASSERT_TRUE(idle.Read());
  Client busy(port_);
  ASSERT_TRUE(busy.Send(Get("/slow")));
  ASSERT_TRUE(test_support::WaitFor([&] { return slow_started_.load(); }));  // in the handler
  const auto t0 = std::chrono::steady_clock::now();
  std::thread stopper([this] { server_->Shutdown(5000ms); });
  auto r = busy.Read(3000ms);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(r->body, "slow done");
  EXPECT_NE(r->head.find("Connection: close"), std::string::npos);
  EXPECT_TRUE(idle.ClosedWithin(2000ms));
  stopper.join();
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 3000ms);
  EXPECT_EQ(server_->live_connections(), 0u);
  Client after(port_);
  EXPECT_FALSE(after.connected());  // no longer accepting
}

}  // namespace
}  // namespace servodrift::server
