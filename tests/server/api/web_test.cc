// The dashboard's side of the server: static files (ETag, 304,
// cache headers, no path traversal, symlinks skipped) and the Server-Sent
// Events stream of a run's new samples, called directly and over a socket.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "api/api.h"
#include "metrics/metrics.h"
#include "net/http_server.h"
#include "net/static_files.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/api_fixture.h"
#include "support/http_client.h"
#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using test_support::HttpClient;
using test_support::TempDir;

constexpr const char* kAdmin = test_support::kAdminToken;

void WriteFile(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

std::string HeaderOf(const Response& r, const std::string& name) {
  for (const auto& [k, v] : r.headers) {
    if (k == name) return v;
  }
  return "";
}

Request Get(const std::string& target, const std::string& if_none_match = "") {
  Request r = MakeRequest("GET", target);
  if (!if_none_match.empty()) r.headers["if-none-match"] = if_none_match;
  return r;
}

// A web root: index.html, app.js, vendor/lib.css; a secret beside the root
// and a symlink to it inside.
class StaticFilesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = dir_.path() / "dist";
    WriteFile(root_ / "index.html", "<!doctype html><title>x</title>");
    WriteFile(root_ / "app.js", "console.log(1);");
    WriteFile(root_ / "vendor" / "lib.css", "body{}");
    WriteFile(dir_.path() / "secret.txt", "top secret");
    fs::create_symlink(dir_.path() / "secret.txt", root_ / "link.txt");
  }
  TempDir dir_{"sd-web-"};
  fs::path root_;
};

TEST_F(StaticFilesTest, ServesFilesWithTypesEtagsAndCacheHeaders) {
  auto web = StaticFiles::Load(root_);
  ASSERT_TRUE(web.ok()) << web.error().message;
  EXPECT_EQ(web->file_count(), 3u);  // the symlink is skipped

  auto index = web->Serve(Get("/"));
  ASSERT_TRUE(index);
  EXPECT_EQ(index->status, 200);
  EXPECT_EQ(index->body, "<!doctype html><title>x</title>");
  EXPECT_EQ(index->content_type, "text/html; charset=utf-8");
  EXPECT_EQ(HeaderOf(*index, "Cache-Control"), "no-cache");
  EXPECT_NE(HeaderOf(*index, "Content-Security-Policy").find("default-src 'self'"),
            std::string::npos);
  const std::string etag = HeaderOf(*index, "ETag");
  ASSERT_EQ(etag.size(), 34u) << etag;  // "…32 hex…"
  EXPECT_EQ(web->Serve(Get("/index.html"))->body, index->body);

  auto js = web->Serve(Get("/app.js"));
  ASSERT_TRUE(js);
  EXPECT_EQ(js->content_type, "text/javascript; charset=utf-8");
  EXPECT_EQ(HeaderOf(*js, "Cache-Control"), "no-cache");  // revalidated: names are not hashed
  EXPECT_EQ(HeaderOf(*js, "X-Content-Type-Options"), "nosniff");
  EXPECT_NE(HeaderOf(*js, "ETag"), etag);
  EXPECT_EQ(web->Serve(Get("/vendor/lib.css"))->content_type, "text/css; charset=utf-8");

  // Revalidation: 304 with no body for a matching tag (also in a list or
  // weak), 200 for another.
  auto same = web->Serve(Get("/", etag));
  ASSERT_TRUE(same);
  EXPECT_EQ(same->status, 304);
  EXPECT_TRUE(same->body.empty());
  EXPECT_EQ(web->Serve(Get("/", "\"other\", W/" + etag))->status, 304);
  EXPECT_EQ(web->Serve(Get("/", "\"other\""))->status, 200);
  EXPECT_EQ(web->Serve(Get("/", "*"))->status, 304);
  EXPECT_EQ(web->Serve(Get("/", "\"a*b\""))->status, 200);  // only a bare * is the wildcard
}

TEST_F(StaticFilesTest, NothingOutsideTheRootIsReachable) {
  auto web = StaticFiles::Load(root_);
  ASSERT_TRUE(web.ok()) << web.error().message;
  for (const char* target :
       {"/../secret.txt", "/%2e%2e/secret.txt", "/vendor/../../secret.txt", "/link.txt",
        "//etc/passwd", "/etc/passwd", "/vendor", "/missing.js", "/app.js/", "/%00"}) {
    EXPECT_FALSE(web->Serve(Get(target))) << target;
  }
  // A file created after loading is not served either (restart to serve it).
  WriteFile(root_ / "late.js", "x");
  EXPECT_FALSE(web->Serve(Get("/late.js")));
}

TEST_F(StaticFilesTest, LoadErrorsNameTheDirectory) {
  auto missing = StaticFiles::Load(dir_.path() / "nope");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().name(), "web_root");
  EXPECT_NE(missing.error().message.find("nope"), std::string::npos);
  fs::remove(root_ / "index.html");
  auto no_index = StaticFiles::Load(root_);
  ASSERT_FALSE(no_index.ok());
  EXPECT_NE(no_index.error().message.find("index.html"), std::string::npos);
  WriteFile(root_ / "index.html", std::string(2000, 'x'));
  auto too_big = StaticFiles::Load(root_, 1000);
  ASSERT_FALSE(too_big.ok());
  EXPECT_NE(too_big.error().message.find("more than 1000 bytes"), std::string::npos);
}

// An Api on an in-memory store, with a run to stream.
class LiveTest : public test_support::ApiFixture {
 protected:
  void SetUp() override {
    ASSERT_NO_FATAL_FAILURE(ApiFixture::SetUp());
    t0_ = std::floor(NowUnixSeconds() / 86400.0) * 86400.0 - 2 * 86400.0;
    Call("POST", "/api/v1/tables", R"({"name": "T1", "latitude_deg": 45.5})");
    Response r = Call("POST", "/api/v1/runs", R"({"gyro": "G-LIVE", "table": "T1"})");
    ASSERT_EQ(r.status, 201) << r.body;
    const json j = json::parse(r.body);
    run_ = j["id"].get<std::int64_t>();
    token_ = j["ingest_token"].get<std::string>();
  }

  // Posts samples t0 + i, i in [from, to), and waits for the 200.
  void Post(int from, int to) {
    std::string body = "t,theta_x,theta_y\n";
    for (int i = from; i < to; ++i) {
      char line[96];
      std::snprintf(line, sizeof line, "%.6f,%.9f,%.9f\n", t0_ + i, 0.001 * i, -0.002 * i);
      body += line;
    }
    Response r = Call("POST", Url("/samples"), body, token_, "text/csv");
    ASSERT_EQ(r.status, 200) << r.body;
  }

  std::string Url(const std::string& tail = "") const {
    return "/api/v1/runs/" + std::to_string(run_) + tail;
  }

  // The `data:` JSON of the last event named `name` in `text`.
  static json LastEvent(const std::string& text, const std::string& name) {
    const std::size_t at = text.rfind("event: " + name + "\n");
    if (at == std::string::npos) return nullptr;
    const std::size_t data = text.find("data: ", at);
    const std::size_t end = text.find("\n\n", data);
    return json::parse(text.substr(data + 6, end - data - 6));
  }

  double t0_ = 0;
  std::int64_t run_ = 0;
  std::string token_;
};

TEST_F(LiveTest, StreamsOnlyNewSamplesThenResumesFromLastEventId) {
  Post(0, 100);
  Response live = Call("GET", Url("/live"), "", "");
  ASSERT_EQ(live.status, 200) << live.body;
  EXPECT_EQ(live.content_type, "text/event-stream");
  EXPECT_EQ(HeaderOf(live, "Cache-Control"), "no-cache");
  ASSERT_TRUE(live.stream);
  EXPECT_GT(live.stream_poll.count(), 0);

  // First: the retry hint and the run as it is; no samples (they are old).
  std::optional<std::string> first = live.stream();
  ASSERT_TRUE(first);
  EXPECT_EQ(first->rfind("retry: 2000\n\n", 0), 0u) << *first;
  const json run = LastEvent(*first, "run");
  ASSERT_TRUE(run.is_object()) << *first;
  EXPECT_EQ(run["samples"], 100);
  EXPECT_EQ(first->find("event: samples"), std::string::npos);
  // Nothing new: "nothing yet" (empty), not the end of the stream.
  std::optional<std::string> idle = live.stream();
  ASSERT_TRUE(idle);
  EXPECT_EQ(*idle, "");

  Post(100, 150);
  std::optional<std::string> next = live.stream();
  ASSERT_TRUE(next);
  const json samples = LastEvent(*next, "samples");
  ASSERT_TRUE(samples.is_object()) << *next;
  ASSERT_EQ(samples["t"].size(), 50u);
  EXPECT_DOUBLE_EQ(samples["t"].front().get<double>(), t0_ + 100);
  EXPECT_DOUBLE_EQ(samples["t"].back().get<double>(), t0_ + 149);
  EXPECT_DOUBLE_EQ(samples["theta_y"].back().get<double>(), -0.002 * 149);
  char id[64];
  std::snprintf(id, sizeof id, "id: %.6f\n", t0_ + 149);
  EXPECT_NE(next->find(id), std::string::npos) << *next;

  // A reconnect with Last-Event-ID gets what came after it, decimated to
  // max_points with the exact count.
  Post(150, 1150);
  Request again = Get(Url("/live?max_points=100"));
  char last[64];
  std::snprintf(last, sizeof last, "%.6f", t0_ + 149);
  again.headers["last-event-id"] = last;
  Response resumed = api_->Call(std::move(again));
  ASSERT_EQ(resumed.status, 200);
  const json more = LastEvent(resumed.stream().value(), "samples");
  ASSERT_TRUE(more.is_object());
  EXPECT_EQ(more["source_count"], 1000);
  EXPECT_EQ(more["decimated"], true);
  EXPECT_LE(more["t"].size(), 100u);
  EXPECT_DOUBLE_EQ(more["t"].back().get<double>(), t0_ + 1149);
  EXPECT_GT(more["t"].front().get<double>(), t0_ + 149);

  // ?after= from the beginning: everything.
  Response all = Call("GET", Url("/live?after=0&max_points=5000"), "", "");
  EXPECT_EQ(LastEvent(all.stream().value(), "samples")["t"].size(), 1150u);
}

TEST_F(LiveTest, BadRequestsAreRefusedBeforeStreaming) {
  EXPECT_EQ(Call("GET", "/api/v1/runs/999/live", "", "").status, 404);
  EXPECT_EQ(Call("GET", Url("/live?after=x"), "", "").status, 400);
  EXPECT_EQ(Call("GET", Url("/live?max_points=1"), "", "").status, 400);
  EXPECT_EQ(Call("GET", Url("/live?after=1e300"), "", "").status, 400);  // no key overflow
  Request wild = Get(Url("/live"));
  wild.headers["last-event-id"] = "-1e300";
  EXPECT_EQ(api_->Call(std::move(wild)).status, 400);
  Request bad = Get(Url("/live"));
  bad.headers["last-event-id"] = "yesterday";
  EXPECT_EQ(api_->Call(std::move(bad)).status, 400);
}

// Over a socket: the events arrive as samples commit, and a server shutdown
// ends the stream cleanly (last chunk) within the drain period.
TEST_F(LiveTest, OverHttpEventsArriveAndShutdownEndsTheStream) {
  HttpServerOptions o;
  o.listen = {"127.0.0.1", 0};
  o.limits.read_timeout = std::chrono::seconds(5);
  HttpServer server(o, [this](Request req, Reply reply) { api_->Handle(std::move(req), reply); });
  auto bound = server.Start();
  ASSERT_TRUE(bound.ok()) << bound.error().message;
  HttpClient c(bound->port);
  ASSERT_TRUE(c.connected());
  ASSERT_TRUE(c.Send("GET " + Url("/live") + " HTTP/1.1\r\nHost: x\r\n\r\n"));
  ASSERT_TRUE(c.ReadUntil("event: run", std::chrono::seconds(5))) << c.buffered();
  EXPECT_NE(c.buffered().find("Content-Type: text/event-stream"), std::string::npos);
  EXPECT_NE(c.buffered().find("Transfer-Encoding: chunked"), std::string::npos);
  EXPECT_EQ(c.buffered().find("event: samples"), std::string::npos);

  Post(0, 10);
  const auto posted = std::chrono::steady_clock::now();
  ASSERT_TRUE(c.ReadUntil("event: samples", std::chrono::seconds(5))) << c.buffered();
  // Pushed within a poll interval or so (250 ms), not on a client poll.
  EXPECT_LT(std::chrono::steady_clock::now() - posted, std::chrono::seconds(2));
  EXPECT_NE(c.buffered().find(R"("source_count":10)"), std::string::npos) << c.buffered();

  const auto stop = std::chrono::steady_clock::now();
  server.Shutdown(std::chrono::seconds(5));
  EXPECT_LT(std::chrono::steady_clock::now() - stop, std::chrono::seconds(2));
  EXPECT_TRUE(c.ReadUntil("\r\n0\r\n\r\n", std::chrono::seconds(2))) << c.buffered();
}

TEST(WebApiTest, ApiServesTheDashboardBesideTheRoutes) {
  TempDir dir("sd-webapi-");
  WriteFile(dir.path() / "index.html", "<p>dashboard</p>");
  auto web = StaticFiles::Load(dir.path());
  ASSERT_TRUE(web.ok()) << web.error().message;
  auto store = Store::Open(":memory:");
  ASSERT_TRUE(store.ok());
  Metrics metrics;
  IngestWriter writer(std::move(store).value(), &metrics);
  ApiOptions o;
  o.admin_token = kAdmin;
  o.web = &*web;
  Api api(o, &writer, &metrics);
  EXPECT_EQ(api.Call(Get("/")).body, "<p>dashboard</p>");
  EXPECT_EQ(api.Call(Get("/healthz")).status, 200);
  Response missing = api.Call(Get("/api/v1/nothing"));
  EXPECT_EQ(missing.status, 404);
  EXPECT_EQ(missing.content_type, "application/json");
  EXPECT_EQ(api.Call(Get("/nothing.js")).status, 404);
  WriteFile(dir.path() / "metrics-help.html", "x");  // not an API path: only /metrics is
  auto web2 = StaticFiles::Load(dir.path());
  ASSERT_TRUE(web2.ok());
  o.web = &*web2;
  Api api2(o, &writer, &metrics);
  EXPECT_EQ(api2.Call(Get("/metrics-help.html")).body, "x");
  EXPECT_EQ(api2.Call(Get("/metrics")).status, 200);
  api2.Stop();
  EXPECT_EQ(api.Call(MakeRequest("POST", "/")).status, 404);

  ApiOptions bare = o;
  bare.web = nullptr;
  Api without(bare, &writer, &metrics);
  Response hint = without.Call(Get("/"));
  EXPECT_EQ(hint.status, 404);
  EXPECT_NE(hint.body.find("--web-root"), std::string::npos);
  api.Stop();
  without.Stop();
  writer.Stop();
}

}  // namespace
}  // namespace servodrift::server
