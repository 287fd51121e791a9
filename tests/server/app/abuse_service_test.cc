// The real `servodrift serve` under abuse: weak tokens and a read token equal
// to the admin token refused at start with the rule in the message; the
// general connection cap held by Server-Sent Events streams while /healthz,
// /readyz and an admin request (the admin token or a named admin key) are
// still answered, a viewer's is not; 2,000 wrong admin tokens
// turned into 429s after the threshold.
#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "support/live_service.h"

namespace servodrift::test_support {
namespace {

class AbuseServiceTest : public LiveServiceTest {
 protected:
  // `serve` with `env`; its exit code within 20 s (nullopt: still running).
  std::optional<int> ServeExit(const std::vector<std::string>& env,
                               const std::vector<std::string>& extra = {}) {
    std::vector<std::string> argv = {SERVODRIFT_BINARY, "serve",         "--db",
                                     Path("weak.db"),   "--http-listen", "127.0.0.1:0",
                                     "--ingest-listen", "127.0.0.1:0"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    proc_ = std::make_unique<Process>(argv, Path("weak.out"), Path("weak.err"), env);
    return proc_->Wait(20s);
  }
  void WriteConfig(const std::string& text) { std::ofstream(Path("abuse.conf")) << text; }
  std::unique_ptr<Process> proc_;
};

TEST_F(AbuseServiceTest, WeakTokensAndReadEqualToAdminAreRefusedAtStart) {
  ASSERT_EQ(ServeExit({"SERVODRIFT_ADMIN_TOKEN=a"}), 1);
  EXPECT_NE(proc_->err().find("admin_token is too weak"), std::string::npos) << proc_->err();
  EXPECT_NE(proc_->err().find("128 bits"), std::string::npos) << proc_->err();
  ASSERT_EQ(ServeExit({std::string("SERVODRIFT_ADMIN_TOKEN=") + kAdminToken,
                       std::string("SERVODRIFT_READ_TOKEN=") + kAdminToken}),
            1);
  EXPECT_NE(proc_->err().find("read_token equals admin_token"), std::string::npos) << proc_->err();
  // --allow-weak-tokens: the weak token is accepted (the server starts).
  std::vector<std::string> argv = {SERVODRIFT_BINARY, "serve",         "--db",
                                   Path("weak.db"),   "--http-listen", "127.0.0.1:0",
                                   "--ingest-listen", "127.0.0.1:0",   "--allow-weak-tokens"};
  Process p(argv, Path("allow.out"), Path("allow.err"), {"SERVODRIFT_ADMIN_TOKEN=a"});
  EXPECT_TRUE(p.WaitForErrLine("listening http=", 30s)) << p.err();
  p.Signal(SIGTERM);
  EXPECT_EQ(p.Wait(20s), 0);
}

TEST_F(AbuseServiceTest, ProbesAndAdminAreAnsweredWhileEventStreamsHoldTheCap) {
  WriteConfig("max_connections = 4\nreserved_connections = 4\nmax_connections_per_address = 0\n");
  StartServer({"--config", Path("abuse.conf")});
  const auto [run, token] = CreateRun("T1", "G-0001");
  ASSERT_GT(run, 0);
  // Named keys: an admin's is served on the reserve like the admin token,
  // a viewer's is not.
  const std::string admin_key =
      Call("POST", "/api/v1/keys", kAdminToken, {{"name", "ops"}, {"role", "admin"}}, 201)
          .value("key", std::string());
  const std::string viewer_key =
      Call("POST", "/api/v1/keys", kAdminToken, {{"name", "eve"}, {"role", "viewer"}}, 201)
          .value("key", std::string());
  ASSERT_FALSE(admin_key.empty());
  ASSERT_FALSE(viewer_key.empty());
  std::vector<std::unique_ptr<HttpClient>> streams;
  for (int i = 0; i < 4; ++i) {
    auto c = std::make_unique<HttpClient>(http_port_);
    ASSERT_TRUE(c->Send(HttpRequest("GET", "/api/v1/runs/" + std::to_string(run) + "/live")));
    ASSERT_TRUE(c->ReadUntil("retry: 2000", 5s)) << c->buffered();
    streams.push_back(std::move(c));
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto health = Fetch(http_port_, "GET", "/healthz", "", "", "", 5s);
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  std::printf("/healthz with 4 of 4 connections held by event streams: %.2f ms\n", ms);
  auto ready = Fetch(http_port_, "GET", "/readyz", "", "", "", 5s);
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->status, 200);
  auto admin = Fetch(http_port_, "POST", "/api/v1/tables", kAdminToken,
                     R"({"name": "T2", "latitude_deg": 10})", "application/json", 5s);
  ASSERT_TRUE(admin);
  EXPECT_EQ(admin->status, 201) << admin->body;
  auto named_admin = Fetch(http_port_, "GET", "/api/v1/keys", admin_key, "", "", 5s);
  ASSERT_TRUE(named_admin);
  EXPECT_EQ(named_admin->status, 200) << named_admin->body;
  auto read = Fetch(http_port_, "GET", "/api/v1/runs", "", "", "", 5s);
  ASSERT_TRUE(read);
  EXPECT_EQ(read->status, 503);
  auto viewer = Fetch(http_port_, "GET", "/api/v1/runs", viewer_key, "", "", 5s);
  ASSERT_TRUE(viewer);
  EXPECT_EQ(viewer->status, 503);
}

TEST_F(AbuseServiceTest, TwoThousandWrongTokensGet429AfterTheThreshold) {
  StartServer();
  HttpClient c(http_port_);
  int unauthorized = 0, limited = 0;
  std::string retry_after;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 2000; ++i) {
    ASSERT_TRUE(c.Send(HttpRequest("POST", "/api/v1/tables", "wrong-" + std::to_string(i),
                                   R"({"name": "X", "latitude_deg": 1})")));
    auto r = c.Read(5s);
    ASSERT_TRUE(r) << i;
    if (r->status == 401) ++unauthorized;
    if (r->status == 429) {
      ++limited;
      const std::size_t at = r->head.find("Retry-After: ");
      if (at != std::string::npos)
        retry_after = r->head.substr(at + 13, r->head.find('\r', at) - at - 13);
    }
  }
  std::printf("2000 wrong admin tokens: %.3f s, %d x 401, %d x 429 (Retry-After: %s)\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
              unauthorized, limited, retry_after.c_str());
  EXPECT_EQ(unauthorized, 10);
  EXPECT_EQ(limited, 1990);
  EXPECT_FALSE(retry_after.empty());
  EXPECT_GE(std::stoi(retry_after.empty() ? "0" : retry_after), 1);
  // Another address with the right token is served.
  HttpClient other(http_port_, "127.0.0.2");
  ASSERT_TRUE(other.Send(
      HttpRequest("POST", "/api/v1/tables", kAdminToken, R"({"name": "T3", "latitude_deg": 1})")));
  auto ok = other.Read(5s);
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 201) << ok->body;
}

}  // namespace
}  // namespace servodrift::test_support
