// A gtest fixture that runs the real `servodrift` binary as a lab does:
// `serve` on fixed free loopback ports (so a restarted server comes back where
// `feed` reconnects) with a known admin token, plus `simulate`, `feed`, and
// JSON/CSV calls to the HTTP API. Server tests only (SERVODRIFT_BINARY).
#pragma once

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "support/http_client.h"
#include "support/process.h"
#include "support/temp_dir.h"
#include "support/wait_for.h"

namespace servodrift::test_support {

using namespace std::chrono_literals;
using nlohmann::json;

inline constexpr const char* kAdminToken =
    "9f2c4e7a1b3d5f60718293a4b5c6d7e8f90a1b2c3d4e5f6071829304a5b6c7d8";

// A port that was free a moment ago (bind to 0, read it, close). A restarted
// server must come back on the same ports so that `feed` can reconnect.
inline std::uint16_t FreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) return 0;
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

// FNV-1a 64 of a text: the checksum named in failure messages.
inline std::uint64_t Fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}

inline std::size_t CountLines(const std::string& s) {
  return static_cast<std::size_t>(std::count(s.begin(), s.end(), '\n'));
}

// The data lines of a CSV text (header dropped).
inline std::vector<std::string> DataLines(const std::string& csv) {
  std::vector<std::string> lines;
  std::size_t pos = csv.find('\n') + 1;
  while (pos < csv.size()) {
    const std::size_t nl = csv.find('\n', pos);
    lines.push_back(csv.substr(pos, nl - pos));
    pos = nl + 1;
  }
  return lines;
}

class LiveServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    http_port_ = FreePort();
    ingest_port_ = FreePort();
    ASSERT_NE(http_port_, 0);
    ASSERT_NE(ingest_port_, 0);
  }

  std::string Path(const std::string& name) const { return dir_.file(name); }

  // Starts (or restarts) the server on the test's ports and database, and
  // waits for its `listening` line.
  void StartServer(const std::vector<std::string>& extra = {}, std::vector<std::string> env = {}) {
    std::vector<std::string> argv = {SERVODRIFT_BINARY,
                                     "serve",
                                     "--db",
                                     db_path_.empty() ? Path("lab.db") : db_path_,
                                     "--http-listen",
                                     "127.0.0.1:" + std::to_string(http_port_),
                                     "--ingest-listen",
                                     "127.0.0.1:" + std::to_string(ingest_port_)};
    argv.insert(argv.end(), extra.begin(), extra.end());
    const std::size_t log_from = ReadWholeFile(Path("server.err")).size();
    server_ = std::make_unique<Process>(argv, Path("server.out"), Path("server.err"), [&] {
      env.push_back(std::string("SERVODRIFT_ADMIN_TOKEN=") + kAdminToken);
      return env;
    }());
    auto line = server_->WaitForErrLine("listening http=", 30s, log_from);
    ASSERT_TRUE(line) << "server did not start:\n" << server_->err();
    // The ingest listener is up, on the port asked for (plain string search:
    // libstdc++'s <regex> trips -Wmaybe-uninitialized under the sanitizers).
    const std::string want = " ingest=127.0.0.1:" + std::to_string(ingest_port_) + " ";
    ASSERT_NE(line->find(want), std::string::npos) << *line;
  }

  // The source campaign: `days` at 1 Hz from the servo generator.
  std::string Simulate(const std::string& name, double days, int seed,
                       const std::vector<std::string>& extra = {}) {
    std::vector<std::string> argv = {
        SERVODRIFT_BINARY, "simulate",           "--days", std::to_string(days),
        "--seed",          std::to_string(seed), "--out",  Path(name)};
    argv.insert(argv.end(), extra.begin(), extra.end());
    Process sim(argv, Path("sim.out"), Path("sim.err"));
    EXPECT_EQ(sim.Wait(120s), 0) << sim.err();
    return ReadWholeFile(Path(name));
  }

  json Call(const std::string& method, const std::string& path, const std::string& token,
            const json& body, int expect_status) {
    auto r = Fetch(http_port_, method, path, token, body.is_null() ? "" : body.dump());
    EXPECT_TRUE(r) << method << " " << path << ": no answer";
    if (!r) return json();
    EXPECT_EQ(r->status, expect_status) << method << " " << path << ": " << r->body;
    return json::parse(r->body, nullptr, false);
  }

  // A table and a run on it; returns {run id, run ingest token}.
  // `extra` is merged into the run's body (plan, limits, gyro_model, ...).
  std::pair<std::int64_t, std::string> CreateRun(const std::string& table, const std::string& gyro,
                                                 const json& extra = json::object()) {
    Call("POST", "/api/v1/tables", kAdminToken, {{"name", table}, {"latitude_deg", 45.0}}, 201);
    json spec = {{"gyro", gyro}, {"table", table}};
    spec.update(extra);
    const json run = Call("POST", "/api/v1/runs", kAdminToken, spec, 201);
    return {run.value("id", std::int64_t{0}), run.value("ingest_token", std::string())};
  }

  // GET of a JSON resource; null when it does not answer 200.
  json Get(const std::string& path) {
    auto r = Fetch(http_port_, "GET", path);
    if (!r || r->status != 200) return json();
    return json::parse(r->body, nullptr, false);
  }

  std::int64_t StoredSamples(std::int64_t run) {
    auto r = Fetch(http_port_, "GET", "/api/v1/runs/" + std::to_string(run));
    if (!r || r->status != 200) return -1;
    return json::parse(r->body).value("samples", std::int64_t{-1});
  }

  std::string ExportCsv(std::int64_t run) {
    auto r = Fetch(http_port_, "GET", "/api/v1/runs/" + std::to_string(run) + "/samples?format=csv",
                   "", "", "", 120s);
    EXPECT_TRUE(r && r->status == 200);
    return r ? r->body : "";
  }

  // The export must be the source, byte for byte.
  void ExpectStoredEqualsSource(std::int64_t run, const std::string& source) {
    const std::string stored = ExportCsv(run);
    EXPECT_EQ(CountLines(stored), CountLines(source));
    EXPECT_EQ(Fnv1a(stored), Fnv1a(source));
    if (stored != source) {
      const auto a = DataLines(stored), b = DataLines(source);
      std::size_t i = 0;
      while (i < a.size() && i < b.size() && a[i] == b[i]) ++i;
      ADD_FAILURE() << "stored and source differ from data line " << i + 1 << ": stored '"
                    << (i < a.size() ? a[i] : "<end>") << "', source '"
                    << (i < b.size() ? b[i] : "<end>") << "'";
    }
  }

  std::vector<std::string> FeedArgs(std::int64_t run, const std::string& token,
                                    const std::string& file) {
    return {SERVODRIFT_BINARY,
            "feed",
            "--server",
            "127.0.0.1:" + std::to_string(ingest_port_),
            "--run",
            std::to_string(run),
            "--token",
            token,
            "--connect-timeout",
            "60",
            file};
  }

  void WaitUntilStored(std::int64_t run, std::int64_t at_least, std::chrono::seconds timeout) {
    WaitFor([&] { return StoredSamples(run) >= at_least; }, timeout, 20ms);
  }

  TempDir dir_{"servodrift_live_service_"};
  std::string db_path_;  // the database of StartServer; "" = Path("lab.db")
  std::uint16_t http_port_ = 0, ingest_port_ = 0;
  std::unique_ptr<Process> server_;
};

}  // namespace servodrift::test_support
