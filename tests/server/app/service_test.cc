// The real `servodrift serve`, `feed` and `simulate` binaries on loopback, as
// a lab runs them: 3 simulated days at 1 Hz streamed over TCP
// with the server killed (-9) and the feeder killed mid-stream, HTTP batches
// with duplicates, conflicts and garbage across a server kill, a slow client,
// an oversized body, and graceful shutdown. Every check ends with the stored
// samples compared to the source exactly: the full-resolution CSV export is
// byte-for-byte the source file (same header, same fixed-point text).
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "support/live_service.h"

namespace servodrift::test_support {
namespace {

class ServiceTest : public LiveServiceTest {};

// 3 days at 1 Hz (259 200 samples) through `feed --follow` on a file that
// grows as a logger writes it; the server is killed with SIGKILL and
// restarted at a third, the feeder killed with SIGKILL at two thirds and a
// new one started on the complete file. Nothing lost, nothing doubled.
TEST_F(ServiceTest, FeedSurvivesKill9OfServerAndFeeder) {
  const std::string source = Simulate("campaign.csv", 3, 11);
  ASSERT_EQ(CountLines(source), 259'201u);  // header + 3 × 86 400
  StartServer();
  const auto [run, token] = CreateRun("T1", "G-0001");
  ASSERT_GT(run, 0);

  // The "logger": appends the source in chunks, as a table PC would.
  const std::string growing = Path("growing.csv");
  std::atomic<std::size_t> written{0};
  std::thread writer([&] {
    std::ofstream out(growing, std::ios::binary);
    constexpr std::size_t kChunk = 64 * 1024;
    for (std::size_t at = 0; at < source.size(); at += kChunk) {
      out.write(source.data() + at,
                static_cast<std::streamsize>(std::min(kChunk, source.size() - at)));
      out.flush();
      written = std::min(source.size(), at + kChunk);
      std::this_thread::sleep_for(15ms);  // ≈ 4 MB/s: the whole file in ~2.5 s
    }
  });
  std::ofstream(growing, std::ios::app).close();  // exists before feed opens it
  auto args = FeedArgs(run, token, growing);
  args.push_back("--follow");
  auto feed = std::make_unique<Process>(args, Path("feed1.out"), Path("feed1.err"));

  WaitUntilStored(run, 259'200 / 3, 60s);
  const std::int64_t before_kill = StoredSamples(run);
  EXPECT_LT(before_kill, 259'200) << "the stream ended before the kill: test too weak";
  server_->Signal(SIGKILL);
  ASSERT_EQ(server_->Wait(10s), 128 + SIGKILL);
  // The feeder notices and retries while the server is down.
  EXPECT_TRUE(feed->WaitForErrLine("connection lost", 10s)) << feed->err();
  StartServer();
  EXPECT_GE(StoredSamples(run), before_kill) << "acknowledged samples lost in the crash";

  WaitUntilStored(run, 2 * 259'200 / 3, 60s);
  EXPECT_LT(StoredSamples(run), 259'200) << "the feeder finished before its kill: test too weak";
  feed->Signal(SIGKILL);
  ASSERT_EQ(feed->Wait(10s), 128 + SIGKILL);
  writer.join();
  ASSERT_EQ(written.load(), source.size());

  // A new feeder on the complete file resumes from the server's last_t and
  // exits 0 once everything is acknowledged.
  Process feed2(FeedArgs(run, token, growing), Path("feed2.out"), Path("feed2.err"));
  ASSERT_EQ(feed2.Wait(120s), 0) << feed2.err();
  EXPECT_EQ(StoredSamples(run), 259'200);
  ExpectStoredEqualsSource(run, source);
  EXPECT_EQ(server_->err().find("ERROR"), std::string::npos) << server_->err();
}

// The same over HTTP: batches overlapping their predecessor (duplicates),
// with a conflicting value and garbage lines injected, one batch sent to a
// server that is killed before answering and retried after the restart.
TEST_F(ServiceTest, HttpBatchesWithDuplicatesConflictsGarbageAndAKill) {
  const std::string source = Simulate("campaign.csv", 0.5, 12);
  const std::vector<std::string> lines = DataLines(source);
  ASSERT_EQ(lines.size(), 43'200u);
  StartServer();
  const auto [run, token] = CreateRun("T2", "G-0002");
  const std::string path = "/api/v1/runs/" + std::to_string(run) + "/samples";

  constexpr std::size_t kBatch = 5000, kOverlap = 100;
  std::int64_t accepted = 0, duplicates = 0, stored_unanswered = 0;
  int batch_no = 0;
  for (std::size_t from = 0; from < lines.size(); from += kBatch, ++batch_no) {
    const std::size_t begin = from >= kOverlap ? from - kOverlap : 0;
    const std::size_t end = std::min(lines.size(), from + kBatch);
    std::string body = "t,theta_x,theta_y\n";
    for (std::size_t i = begin; i < end; ++i) body += lines[i] + "\n";
    // Injected: garbage, a value that conflicts with a stored sample, a
    // non-finite angle and an angle beyond 90°. Body line numbers: header = 1.
    const std::size_t base = end - begin + 1;
    std::vector<std::size_t> bad_lines;
    if (from > 0) {
      const std::string t_old = lines[from - 1].substr(0, lines[from - 1].find(','));
      body += t_old + ",1.5,2.5\n";  // conflict with the previous batch
      bad_lines.push_back(base + 1);
    } else {
      body += "1767225600.5,nan,0\n";
      bad_lines.push_back(base + 1);
    }
    body += "this is not a sample\n";
    body += "1767225600.25,91,0\n";
    bad_lines.push_back(base + 2);
    bad_lines.push_back(base + 3);

    if (batch_no == 3) {
      // Sent, then the server dies before (or while) answering; the client
      // cannot know whether it was stored, so it sends it again.
      HttpClient c(http_port_);
      ASSERT_TRUE(c.Send(HttpRequest("POST", path, token, body, "text/csv")));
      server_->Signal(SIGKILL);
      ASSERT_EQ(server_->Wait(10s), 128 + SIGKILL);
      StartServer();
    }
    auto r = Fetch(http_port_, "POST", path, token, body, "text/csv");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 400) << r->body;
    const json j = json::parse(r->body);
    ASSERT_EQ(j["rejected_total"], bad_lines.size()) << r->body;
    for (std::size_t k = 0; k < bad_lines.size(); ++k) {
      EXPECT_EQ(j["rejected"][k]["line"], bad_lines[k]) << r->body;
    }
    accepted += j["accepted"].get<std::int64_t>();
    duplicates += j["duplicates"].get<std::int64_t>();
    if (batch_no != 3) {
      EXPECT_EQ(j["duplicates"], begin == from ? 0 : kOverlap) << "batch " << batch_no;
    } else {
      // Its first copy was committed (and never answered) if the kill came
      // late: then its new samples come back as duplicates.
      stored_unanswered = j["duplicates"].get<std::int64_t>() - static_cast<std::int64_t>(kOverlap);
    }
  }
  // Every source sample was accepted exactly once over all batches (the
  // retried batch's first copy counted when it was committed), and stored.
  EXPECT_EQ(accepted + stored_unanswered, static_cast<std::int64_t>(lines.size()));
  EXPECT_EQ(StoredSamples(run), static_cast<std::int64_t>(lines.size()));
  EXPECT_GE(duplicates, static_cast<std::int64_t>(kOverlap * (lines.size() / kBatch)));
  // A clean batch of already stored samples: 200, all duplicates.
  auto again =
      Fetch(http_port_, "POST", path, token, "t,theta_x,theta_y\n" + lines[0] + "\n", "text/csv");
  ASSERT_TRUE(again);
  EXPECT_EQ(again->status, 200) << again->body;
  EXPECT_EQ(json::parse(again->body)["duplicates"], 1);
  ExpectStoredEqualsSource(run, source);
}

// A client that sends its headers a byte at a time is cut off at the read
// timeout without delaying anyone else; a body over the limit gets 413.
TEST_F(ServiceTest, SlowClientAndOversizedBody) {
  std::ofstream(Path("serve.conf")) << "read_timeout_s = 1\nbody_limit_bytes = 100000\n";
  StartServer({"--config", Path("serve.conf")});
  HttpClient slow(http_port_);
  ASSERT_TRUE(slow.connected());
  ASSERT_TRUE(slow.Send("GET /healthz HTTP/1.1\r\nHo"));
  const auto t0 = std::chrono::steady_clock::now();
  auto ok = Fetch(http_port_, "GET", "/healthz");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 900ms) << "a slow client stalled others";
  EXPECT_TRUE(slow.ClosedWithin(5s)) << "slow client not cut off";

  const auto [run, token] = CreateRun("T3", "G-0003");
  std::string big = "t,theta_x,theta_y\n";
  while (big.size() <= 100'000) big += "1767225600.000000,1.000000000,2.000000000\n";
  auto r = Fetch(http_port_, "POST", "/api/v1/runs/" + std::to_string(run) + "/samples", token, big,
                 "text/csv");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 413) << r->body;
  EXPECT_EQ(StoredSamples(run), 0);
}

// SIGTERM while `simulate --live` streams a day at 20 000× (≈ 4 s): the
// server stops accepting, commits and acknowledges what it received, and
// exits 0; restarted, it takes the rest, and the stored record is exactly
// what `simulate` writes for the same seed.
TEST_F(ServiceTest, GracefulShutdownWhileStreaming) {
  const std::string source = Simulate("campaign.csv", 1, 13);
  StartServer();
  const auto [run, token] = CreateRun("T4", "G-0004");
  Process live({SERVODRIFT_BINARY, "simulate", "--days", "1", "--seed", "13", "--live", "--server",
                "127.0.0.1:" + std::to_string(ingest_port_), "--run", std::to_string(run),
                "--token", token, "--speed", "20000"},
               Path("live.out"), Path("live.err"));
  WaitUntilStored(run, 20'000, 60s);
  server_->Signal(SIGTERM);
  EXPECT_EQ(server_->Wait(15s), 0) << server_->err();
  EXPECT_NE(server_->err().find("stopped in"), std::string::npos) << server_->err();
  StartServer();
  EXPECT_LT(StoredSamples(run), 86'400) << "the stream ended before the shutdown: test too weak";
  ASSERT_EQ(live.Wait(120s), 0) << live.err();
  ExpectStoredEqualsSource(run, source);
}

// Type=notify: READY=1 once both listeners are up, STOPPING=1 on SIGTERM.
TEST_F(ServiceTest, NotifiesSystemdWhenReadyAndStopping) {
  const std::string sock_path = Path("notify.sock");
  const int fd = ::socket(AF_UNIX, SOCK_DGRAM, 0);
  ASSERT_GE(fd, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  ASSERT_LT(sock_path.size(), sizeof addr.sun_path);
  std::memcpy(addr.sun_path, sock_path.c_str(), sock_path.size() + 1);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  const auto receive = [fd]() -> std::string {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 10'000) <= 0) return "";
    char buf[512];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    return n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : "";
  };
  StartServer({}, {"NOTIFY_SOCKET=" + sock_path});
  const std::string ready = receive();
  EXPECT_EQ(ready.rfind("READY=1\n", 0), 0u) << ready;
  EXPECT_NE(ready.find("ingest=127.0.0.1:" + std::to_string(ingest_port_)), std::string::npos);
  server_->Signal(SIGTERM);
  EXPECT_EQ(receive(), "STOPPING=1");
  EXPECT_EQ(server_->Wait(15s), 0);
  ::close(fd);
}

}  // namespace
}  // namespace servodrift::test_support
