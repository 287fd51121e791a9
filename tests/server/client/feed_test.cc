// The TCP ingest client (client/feed.h) against a fake server that speaks the
// protocol of wire/ingest_protocol.h, with faults injected: dropped
// connections, rejected lines, a refused hello, nobody listening. Plus the
// real binary for `feed` / `simulate --live` argument checks and exit codes.
#include "client/feed.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "support/temp_dir.h"
#include "support/wait_for.h"
#include "wire/ingest_protocol.h"

namespace servodrift::server {
namespace {

using std::chrono::milliseconds;
using test_support::TempDir;

constexpr auto kWaitLimit = std::chrono::seconds(20);  // a hung test fails instead

// A one-connection-at-a-time server of the TCP ingest protocol on
// 127.0.0.1:port(). It "stores" each sample line it reads (recording its text)
// and acks after each read batch; the knobs inject faults.
class FakeServer {
 public:
  struct Knobs {
    std::optional<double> last_t;  // answered to every hello
    std::string refuse;            // non-empty: refuse every hello with this reason
    std::set<double> reject_t;     // samples with this t get an error line
    // Answered (with last_t) to hellos that ask for "gaps"; unset: answers
    // like a server that predates them.
    std::optional<HelloGaps> gaps;
    // First connection only: after this many sample lines, close without
    // acking anything received after ack_limit sample lines (0: never).
    int drop_after = 0;
    int ack_limit = 0;
    // Non-empty: these bytes answer every hello, then the connection closes
    // (an HTTP server, say).
    std::string raw_answer;
  };

  explicit FakeServer(Knobs knobs) : knobs_(std::move(knobs)) {
    listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    int one = 1;
    ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
        ::listen(listen_fd_, 8) != 0) {
      ADD_FAILURE() << "bind/listen failed";
    }
    socklen_t len = sizeof addr;
    ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
    thread_ = std::thread([this] { Serve(); });
  }
  ~FakeServer() {
    quit_ = true;
    thread_.join();
    ::close(listen_fd_);
  }

  std::uint16_t port() const { return port_; }

  // Every sample line stored, in arrival order (duplicates included).
  std::vector<std::string> stored() const {
    std::lock_guard<std::mutex> lock(mu_);
    return stored_;
  }
  // Sample lines received on the first connection after its last ack (those
  // the client may legitimately resend).
  std::vector<std::string> unacked_on_first() const {
    std::lock_guard<std::mutex> lock(mu_);
    return unacked_first_;
  }
  int connections() const {
    std::lock_guard<std::mutex> lock(mu_);
    return connections_;
  }
  int hellos() const {
    std::lock_guard<std::mutex> lock(mu_);
    return hellos_;
  }
  std::string last_hello() const {
    std::lock_guard<std::mutex> lock(mu_);
    return last_hello_;
  }
  std::vector<std::string> all_hellos() const {
    std::lock_guard<std::mutex> lock(mu_);
    return all_hellos_;
  }
  int keepalives() const {
    std::lock_guard<std::mutex> lock(mu_);
    return keepalives_;
  }

  // Waits until at least n sample lines are stored.
  bool WaitStored(std::size_t n) const {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, kWaitLimit, [&] { return stored_.size() >= n; });
  }

 private:
  void Serve() {
    while (!quit_) {
      pollfd p{listen_fd_, POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      const int fd = ::accept(listen_fd_, nullptr, nullptr);
      if (fd < 0) continue;
      int n;
      {
        std::lock_guard<std::mutex> lock(mu_);
        n = ++connections_;
      }
      Session(fd, n == 1);
      ::close(fd);
    }
  }

  static void Send(int fd, const std::string& line) {
    const std::string msg = line + "\n";
    ::send(fd, msg.data(), msg.size(), MSG_NOSIGNAL);
  }

  void Session(int fd, bool first) {
    // The first connection of a dropping server acks only its first
    // ack_limit samples (and the lines before them).
    const bool limited = first && knobs_.drop_after > 0;
    std::string in;
    std::int64_t line_no = 0;
    std::int64_t samples = 0;  // sample lines stored on this connection
    std::int64_t ackable = 0;  // highest line number that may be acked
    std::int64_t acked = 0;    // highest line number acked
    std::optional<double> newest;
    bool hello_done = false;
    std::vector<std::pair<std::int64_t, std::string>> since_ack;  // stored, not acked
    char buf[65536];
    while (!quit_) {
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
      if (n <= 0) return;
      in.append(buf, static_cast<std::size_t>(n));
      std::size_t start = 0;
      bool drop = false;
      for (std::size_t nl; (nl = in.find('\n', start)) != std::string::npos; start = nl + 1) {
        const std::string line = in.substr(start, nl - start);
        ++line_no;
        if (!hello_done) {
          hello_done = true;
          auto hello = ParseHello(line);
          {
            std::lock_guard<std::mutex> lock(mu_);
            ++hellos_;
            last_hello_ = line;
            all_hellos_.push_back(line);
          }
          if (!knobs_.raw_answer.empty()) {
            (void)::send(fd, knobs_.raw_answer.data(), knobs_.raw_answer.size(), MSG_NOSIGNAL);
            return;
          }
          if (!hello) {
            Send(fd, FormatHelloRefused(hello.error().message));
            return;
          }
          if (!knobs_.refuse.empty()) {
            Send(fd, FormatHelloRefused(knobs_.refuse));
            return;
          }
          Send(fd, FormatHelloOk(7, knobs_.last_t,
                                 hello->gaps && knobs_.gaps ? &*knobs_.gaps : nullptr));
          acked = ackable = line_no;
          continue;
        }
        const bool within = !limited || samples < knobs_.ack_limit;
        Sample s;
        const ParsedLine parsed = ParseSampleLine(line, s);
        if (parsed.kind == LineKind::kSkip) {
          std::lock_guard<std::mutex> lock(mu_);
          if (line.empty()) ++keepalives_;
        } else if (parsed.kind == LineKind::kError || knobs_.reject_t.count(s.t_s) > 0) {
          Send(fd, FormatLineError(parsed.kind == LineKind::kError ? parsed.error : "conflict",
                                   line_no));
        } else {
          ++samples;
          newest = newest ? std::max(*newest, s.t_s) : s.t_s;
          {
            std::lock_guard<std::mutex> lock(mu_);
            stored_.push_back(line);
          }
          cv_.notify_all();
          since_ack.emplace_back(line_no, line);
        }
        if (within) ackable = line_no;
        if (limited && samples >= knobs_.drop_after) {
          drop = true;
          break;
        }
      }
      in.erase(0, std::min(start, in.size()));
      if (ackable > acked) {
        acked = ackable;
        Send(fd, FormatAck(newest, samples, acked));
        std::erase_if(since_ack, [&](const auto& e) { return e.first <= acked; });
      }
      if (drop) {
        {
          std::lock_guard<std::mutex> lock(mu_);
          for (const auto& e : since_ack) unacked_first_.push_back(e.second);
        }
        // Close gracefully: a close with the client's lines still unread
        // sends a reset, which can destroy the acks just sent before the
        // client reads them (then it rightly resends acked lines). FIN
        // first, then discard what still comes until the client closes.
        ::shutdown(fd, SHUT_WR);
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
        while (!quit_ && std::chrono::steady_clock::now() < until) {
          pollfd q{fd, POLLIN, 0};
          if (::poll(&q, 1, 50) <= 0) continue;
          if (::recv(fd, buf, sizeof buf, 0) <= 0) break;
        }
        return;
      }
    }
  }

  Knobs knobs_;
  int listen_fd_ = -1;
  std::uint16_t port_ = 0;
  std::thread thread_;
  std::atomic<bool> quit_{false};
  mutable std::mutex mu_;
  mutable std::condition_variable cv_;
  std::vector<std::string> stored_;
  std::vector<std::string> unacked_first_;
  int connections_ = 0;
  int hellos_ = 0;
  int keepalives_ = 0;
  std::string last_hello_;
  std::vector<std::string> all_hellos_;
};

// Records what the client reports.
class Recorder : public FeedObserver {
 public:
  struct Reject {
    std::string source;
    std::int64_t line;
    std::string error;
    bool local;
  };
  void OnReject(const std::string& source, std::int64_t line, const std::string& error,
                bool local) override {
    std::lock_guard<std::mutex> lock(mu);
    rejects.push_back({source, line, error, local});
  }
  void OnNotice(const std::string& text) override {
    std::lock_guard<std::mutex> lock(mu);
    notices.push_back(text);
  }
  std::mutex mu;
  std::vector<Reject> rejects;
  std::vector<std::string> notices;
};

// Sample line i of the test data, in wire form.
std::string Row(int i) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "%d.5,%d.25,-%d.125", 1767225600 + i, i % 7, i % 5);
  return buf;
}

std::string Csv(int first, int last, const std::string& header = "t,theta_x,theta_y") {
  std::string text = header.empty() ? "" : header + "\n";
  for (int i = first; i <= last; ++i) text += Row(i) + "\n";
  return text;
}

void WriteFile(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}
void AppendFile(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary | std::ios::app) << text;
}

FeedOptions Options(std::uint16_t port) {
  FeedOptions o;
  o.host = "127.0.0.1";
  o.port = port;
  o.hello.run = 7;
  o.hello.token = "secret";
  o.connect_timeout = milliseconds(5000);
  o.backoff_initial = milliseconds(20);
  o.backoff_max = milliseconds(200);
  return o;
}

std::vector<std::string> Rows(int first, int last) {
  std::vector<std::string> v;
  for (int i = first; i <= last; ++i) v.push_back(Row(i));
  return v;
}

class FeedTest : public ::testing::Test {
 protected:
  TempDir dir_{"servodrift_feed_test_"};

  FeedSummary FeedFile(const FeedOptions& o, const std::string& text, Recorder* rec = nullptr) {
    const std::string path = dir_.file("data.csv");
    WriteFile(path, text);
    auto source = FdLineSource::Open(path, false);
    EXPECT_TRUE(source.ok());
    return RunFeed(o, **source, rec);
  }
};

TEST_F(FeedTest, StreamsAFileAndEveryLineIsAcked) {
  FakeServer server({});
  const FeedSummary s = FeedFile(Options(server.port()), Csv(1, 5000));
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(s.sent, 5000);
  EXPECT_EQ(s.acked, 5000);
  EXPECT_EQ(s.unsettled, 0);
  EXPECT_EQ(s.rejected(), 0);
  EXPECT_EQ(s.connections, 1);
  EXPECT_EQ(s.run, 7);
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(server.stored(), Rows(1, 5000));  // sent as they are, in order
  // The first hello asks for the run's holes (a server without them ignores
  // the key and answers as before).
  EXPECT_EQ(server.last_hello(), R"({"gaps":true,"run":7,"token":"secret"})");
}

TEST_F(FeedTest, HelloByTable) {
  FakeServer server({});
  FeedOptions o = Options(server.port());
  o.hello.run.reset();
  o.hello.table = "T1";
  o.hello.gyro = "G-42";
  const FeedSummary s = FeedFile(o, Csv(1, 3));
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  auto hello = ParseHello(server.last_hello());
  ASSERT_TRUE(hello.ok());
  EXPECT_FALSE(hello->run);
  EXPECT_EQ(hello->table, "T1");
  EXPECT_EQ(hello->gyro, "G-42");
}

TEST_F(FeedTest, ColumnsInAnyOrderAreReformattedExactly) {
  FakeServer server({});
  const FeedSummary s = FeedFile(Options(server.port()),
                                 "theta_y, t ,extra,theta_x\r\n-0.125,1767225601.5,x,0.1\r\n"
                                 "2e-3,1767225602.25,y,-3\r\n");
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(server.stored(),
            (std::vector<std::string>{"1767225601.5,0.1,-0.125", "1767225602.25,-3,0.002"}));
}

TEST_F(FeedTest, FileWithoutHeaderAndWithoutFinalNewline) {
  FakeServer server({});
  std::string text = Csv(1, 3, "");
  text.pop_back();
  const FeedSummary s = FeedFile(Options(server.port()), text);
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(server.stored(), Rows(1, 3));
}

TEST_F(FeedTest, ServerRejectionsAreReportedWithFileLineAndExitThree) {
  FakeServer::Knobs k;
  k.reject_t = {1767225603.5, 1767225610.5};  // rows 3 and 10: file lines 4 and 11
  FakeServer server(k);
  Recorder rec;
  const FeedSummary s = FeedFile(Options(server.port()), Csv(1, 20), &rec);
  EXPECT_FALSE(s.error);
  EXPECT_EQ(s.sent, 20);
  EXPECT_EQ(s.acked, 18);
  EXPECT_EQ(s.rejected_server, 2);
  EXPECT_EQ(FeedExitCode(s), kFeedExitRejected);
  ASSERT_EQ(rec.rejects.size(), 2u);
  EXPECT_EQ(rec.rejects[0].line, 4);
  EXPECT_EQ(rec.rejects[1].line, 11);
  EXPECT_EQ(rec.rejects[0].error, "conflict");
  EXPECT_FALSE(rec.rejects[0].local);
  EXPECT_NE(rec.rejects[0].source.find("data.csv"), std::string::npos);
}

TEST_F(FeedTest, BadLinesAreRejectedLocallyAndTheStreamGoesOn) {
  FakeServer server({});
  Recorder rec;
  const std::string text = "t,theta_x,theta_y\n" + Row(1) + "\nnot,a,number\n\n" + Row(2) +
                           "\n1767225700,1\n" + Row(3) + "\n";
  const FeedSummary s = FeedFile(Options(server.port()), text, &rec);
  EXPECT_EQ(s.rejected_local, 2);
  EXPECT_EQ(s.acked, 3);
  EXPECT_EQ(FeedExitCode(s), kFeedExitRejected);
  EXPECT_EQ(server.stored(), Rows(1, 3));
  ASSERT_EQ(rec.rejects.size(), 2u);
  EXPECT_EQ(rec.rejects[0].line, 3);
  EXPECT_EQ(rec.rejects[1].line, 6);
  EXPECT_TRUE(rec.rejects[1].local);
}

TEST_F(FeedTest, ReconnectsAndResendsWhatWasNotAcked) {
  FakeServer::Knobs k;
  k.ack_limit = 300;   // the first connection acks at most its first 300 samples...
  k.drop_after = 700;  // ...and closes after storing 700
  FakeServer server(k);
  Recorder rec;
  FeedOptions o = Options(server.port());
  o.batch_bytes = 4096;  // several batches before the drop
  const FeedSummary s = FeedFile(o, Csv(1, 3000), &rec);
  EXPECT_FALSE(s.error);
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(s.acked, 3000);
  EXPECT_EQ(s.connections, 2);
  EXPECT_EQ(s.reconnects, 1);
  EXPECT_GE(server.connections(), 2);
  EXPECT_GT(s.resent, 0);

  // Every source line stored; duplicates only among the unacked lines of the
  // first connection.
  std::vector<std::string> stored = server.stored();
  std::map<std::string, int> times;
  for (const std::string& line : stored) ++times[line];
  const std::vector<std::string> expected = Rows(1, 3000);
  EXPECT_EQ(times.size(), expected.size());
  for (const std::string& line : expected) EXPECT_GE(times[line], 1) << line;
  const std::vector<std::string> unacked = server.unacked_on_first();
  EXPECT_FALSE(unacked.empty());
  const std::set<std::string> may_repeat(unacked.begin(), unacked.end());
  std::size_t duplicates = 0;
  for (const auto& [line, n] : times) {
    if (n > 1) {
      EXPECT_TRUE(may_repeat.count(line)) << "duplicated although acked: " << line;
      EXPECT_EQ(n, 2) << line;
      ++duplicates;
    }
  }
  EXPECT_EQ(duplicates, unacked.size());  // all of them resent once
  EXPECT_FALSE(rec.notices.empty());      // "connection lost ..."
}

TEST_F(FeedTest, SmallWindowStillDeliversEverything) {
  FakeServer::Knobs k;
  k.ack_limit = 10;
  k.drop_after = 20;  // reached: 10 acked + a window of 16 unacked
  FakeServer server(k);
  FeedOptions o = Options(server.port());
  o.window_lines = 16;  // reading stops while 16 lines wait
  o.ack_timeout = std::chrono::seconds(30);
  const FeedSummary s = FeedFile(o, Csv(1, 500));
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(s.acked, 500);
  std::set<std::string> unique;
  for (const std::string& line : server.stored()) unique.insert(line);
  EXPECT_EQ(unique.size(), 500u);
}

TEST_F(FeedTest, SilentServerIsLeftAfterAckTimeout) {
  FakeServer::Knobs k;
  k.ack_limit = 5;         // the first connection stops acking after 5 samples
  k.drop_after = 1000000;  // and never closes
  FakeServer server(k);
  FeedOptions o = Options(server.port());
  o.window_lines = 16;
  o.ack_timeout = milliseconds(300);
  const auto t0 = std::chrono::steady_clock::now();
  const FeedSummary s = FeedFile(o, Csv(1, 100));
  const double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(s.acked, 100);
  EXPECT_EQ(s.reconnects, 1);
  EXPECT_GE(elapsed, 0.3);
}

TEST_F(FeedTest, StartUpSkipsWhatTheServerHas) {
  FakeServer::Knobs k;
  k.last_t = 1767225603.5;  // row 3
  FakeServer server(k);
  const FeedSummary s = FeedFile(Options(server.port()), Csv(1, 10));
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(s.skipped, 3);
  EXPECT_EQ(s.sent, 7);
  EXPECT_EQ(server.stored(), Rows(4, 10));
}

// Row i's t as the server stores it.
double RowT(int i) { return 1767225600 + i + 0.5; }

TEST_F(FeedTest, StartUpSkipsOnlyWhatTheServerHoldsAndFillsItsHoles) {
  FakeServer::Knobs k;
  k.last_t = RowT(20);  // holds rows 1..20 but 6..8 and 13
  HelloGaps g;
  g.first_t = RowT(1);
  g.gaps = {{RowT(5), RowT(9)}, {RowT(12), RowT(14)}};
  k.gaps = g;
  k.ack_limit = 3;  // the first connection drops after 5 samples: a reconnect
  k.drop_after = 5;
  FakeServer server(k);
  // Rows 1..25, then row 7 again and row 2 again (out of order).
  const FeedSummary s =
      FeedFile(Options(server.port()), Csv(1, 25) + Row(7) + "\n" + Row(2) + "\n");
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_TRUE(s.gaps_known);
  EXPECT_EQ(s.skipped, 16 + 1);  // row 2 again is held too
  EXPECT_EQ(s.filled, 4 + 1);    // 6, 7, 8, 13, and 7 again
  EXPECT_EQ(s.sent, 4 + 1 + 5);
  EXPECT_EQ(s.reconnects, 1);
  std::set<std::string> unique;
  for (const std::string& line : server.stored()) unique.insert(line);
  std::set<std::string> expected{Row(6), Row(7), Row(8), Row(13)};
  for (int i = 21; i <= 25; ++i) expected.insert(Row(i));
  EXPECT_EQ(unique, expected);
  // Only the first hello asks; the reconnect resends the window instead.
  const std::vector<std::string> hellos = server.all_hellos();
  ASSERT_GE(hellos.size(), 2u);
  EXPECT_NE(hellos[0].find("\"gaps\":true"), std::string::npos) << hellos[0];
  for (std::size_t i = 1; i < hellos.size(); ++i) {
    EXPECT_EQ(hellos[i].find("gaps"), std::string::npos) << hellos[i];
  }
  EXPECT_NE(FormatFeedSummary(s).find("skipped 17 held by the server, 5 sent to fill its holes"),
            std::string::npos)
      << FormatFeedSummary(s);
}

TEST_F(FeedTest, IncompleteGapListingIsTrustedOnlyUpToGapsThrough) {
  FakeServer::Knobs k;
  k.last_t = RowT(20);
  HelloGaps g;
  g.first_t = RowT(1);
  g.gaps = {{RowT(5), RowT(9)}};
  g.complete = false;
  g.through_t = RowT(12);  // the next hole starts after row 12
  k.gaps = g;
  FakeServer server(k);
  const FeedSummary s = FeedFile(Options(server.port()), Csv(1, 25));
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(s.skipped, 12 - 3);
  EXPECT_EQ(s.filled, 3 + 8);  // 6..8 and 13..20
  std::vector<std::string> expected = Rows(6, 8);
  for (const std::string& r : Rows(13, 25)) expected.push_back(r);
  EXPECT_EQ(server.stored(), expected);

  // Without gaps_through: trusted up to the last listed hole's end (row 9).
  g.through_t.reset();
  k.gaps = g;
  FakeServer old_style(k);
  const FeedSummary s2 = FeedFile(Options(old_style.port()), Csv(1, 25));
  EXPECT_EQ(s2.skipped, 9 - 3);
  std::vector<std::string> expected2 = Rows(6, 8);
  for (const std::string& r : Rows(10, 25)) expected2.push_back(r);
  EXPECT_EQ(old_style.stored(), expected2);
}

TEST_F(FeedTest, RefusedHelloFailsAtOnceWithoutRetry) {
  FakeServer::Knobs k;
  k.refuse = "bad token";
  FakeServer server(k);
  const auto t0 = std::chrono::steady_clock::now();
  const FeedSummary s = FeedFile(Options(server.port()), Csv(1, 10));
  const double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(s.error);
  EXPECT_EQ(s.error->name(), "hello_refused");
  EXPECT_NE(s.error->message.find("bad token"), std::string::npos);
  EXPECT_EQ(FeedExitCode(s), kFeedExitFailed);
  EXPECT_EQ(server.hellos(), 1);
  EXPECT_EQ(s.sent, 0);
  EXPECT_LT(elapsed, 4.0);  // well inside connect_timeout: no retries
}

TEST_F(FeedTest, UnreachableServerHonoursConnectTimeout) {
  // A port nobody listens on: bind, read the port, close.
  std::uint16_t port;
  {
    FakeServer probe({});
    port = probe.port();
  }
  FeedOptions o = Options(port);
  o.connect_timeout = milliseconds(600);
  Recorder rec;
  const auto t0 = std::chrono::steady_clock::now();
  const FeedSummary s = FeedFile(o, Csv(1, 10), &rec);
  const double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(s.error);
  EXPECT_EQ(s.error->name(), "unreachable");
  EXPECT_EQ(FeedExitCode(s), kFeedExitFailed);
  EXPECT_GE(elapsed, 0.6);
  EXPECT_LT(elapsed, 10.0);
}

TEST_F(FeedTest, FollowPicksUpAppendedLinesAndStopsCleanly) {
  FakeServer server({});
  const std::string path = dir_.file("growing.csv");
  WriteFile(path, Csv(1, 3));
  auto source = FdLineSource::Open(path, true);
  ASSERT_TRUE(source.ok());
  std::atomic<bool> stop{false};
  FeedOptions o = Options(server.port());
  o.stop = &stop;
  FeedSummary s;
  std::thread feeder([&] { s = RunFeed(o, **source); });
  EXPECT_TRUE(server.WaitStored(3));
  // A line written in two pieces: only the whole line may be sent.
  const std::string row4 = Row(4);
  AppendFile(path, row4.substr(0, 8));
  // Nothing to wait for: the point is that the half line is not sent in the
  // time the feeder has to (wrongly) send it.
  std::this_thread::sleep_for(milliseconds(500));
  EXPECT_EQ(server.stored().size(), 3u);
  AppendFile(path, row4.substr(8) + "\n" + Row(5) + "\n");
  EXPECT_TRUE(server.WaitStored(5));
  stop = true;
  feeder.join();
  EXPECT_TRUE(s.stopped);
  EXPECT_FALSE(s.error);
  EXPECT_EQ(s.sent, 5);
  EXPECT_EQ(s.acked, 5);
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(server.stored(), Rows(1, 5));
}

TEST_F(FeedTest, KeepaliveWhenIdle) {
  FakeServer server({});
  const std::string path = dir_.file("idle.csv");
  WriteFile(path, Csv(1, 2));
  auto source = FdLineSource::Open(path, true);
  ASSERT_TRUE(source.ok());
  std::atomic<bool> stop{false};
  FeedOptions o = Options(server.port());
  o.stop = &stop;
  o.keepalive = milliseconds(100);
  FeedSummary s;
  std::thread feeder([&] { s = RunFeed(o, **source); });
  EXPECT_TRUE(server.WaitStored(2));
  ASSERT_TRUE(test_support::WaitFor([&] { return server.keepalives() >= 2; }));
  // Lines after keepalives are numbered right (a wrong number would leave
  // them unsettled).
  AppendFile(path, Row(3) + "\n");
  EXPECT_TRUE(server.WaitStored(3));
  stop = true;  // the feeder drains: waits for the ack of line 3
  feeder.join();
  EXPECT_GE(server.keepalives(), 2);
  EXPECT_EQ(s.acked, 3);
  EXPECT_EQ(s.unsettled, 0);
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
}

// Paced (simulate --live) resume into a run with an old hole: the hole is
// filled at once, pacing starts after the server's last_t.
TEST_F(FeedTest, PacedResumeFillsHolesAtOnceAndPacesOnlyNewData) {
  constexpr double kStart = 1767225600.0;
  const auto t = [&](int i) { return kStart + 0.5 * i; };
  FakeServer::Knobs k;
  k.last_t = t(180);
  HelloGaps g;
  g.first_t = t(0);
  g.gaps = {{t(20), t(200 - 40)}};  // rows 21..159 missing: 70 s of data
  k.gaps = g;
  FakeServer server(k);
  core::Series series;
  for (int i = 0; i <= 200; ++i) series.push_back(t(i), 0.1 * i, 2.0);
  SeriesLineSource source(series);
  FeedOptions o = Options(server.port());
  o.speed = 10;  // rows 181..200 (9.5 s of data after the first new one) → ≥ 0.95 s
  const auto t0 = std::chrono::steady_clock::now();
  const FeedSummary s = RunFeed(o, source);
  const double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(s.filled, 139);
  EXPECT_EQ(s.sent, 139 + 20);
  EXPECT_GE(elapsed, 0.95 - 0.02);
  // Pacing the fill too would take ≥ 7 s more (70 s of data at 10×).
  EXPECT_LT(elapsed, 4.0);
}

TEST_F(FeedTest, PacedSourceIsNotFasterThanDataTimeOverSpeed) {
  FakeServer server({});
  core::Series series;
  for (int i = 0; i <= 20; ++i) series.push_back(1767225600.0 + 0.5 * i, 0.1 * i, 2.0);
  SeriesLineSource source(series);
  FeedOptions o = Options(server.port());
  o.speed = 10;  // 10 s of data → at least 1 s of wall time
  const auto t0 = std::chrono::steady_clock::now();
  const FeedSummary s = RunFeed(o, source);
  const double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  EXPECT_EQ(s.acked, 21);
  EXPECT_GE(elapsed, 1.0 - 0.02);
  const std::vector<std::string> stored = server.stored();
  ASSERT_EQ(stored.size(), 21u);
  EXPECT_EQ(stored[1], "1767225600.500000,0.100000000,2.000000000");
}

TEST_F(FeedTest, ParseServerAddress) {
  auto a = ParseServerAddress("ingest.example.org:7411");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->first, "ingest.example.org");
  EXPECT_EQ(a->second, 7411);
  auto b = ParseServerAddress("[::1]:9");
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(b->first, "::1");
  for (const char* bad : {"", "host", "host:", ":80", "host:0", "host:65536", "::1:80", "h:8x"}) {
    auto r = ParseServerAddress(bad);
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_EQ(r.error().name(), "bad_server");
  }
}

// ------------------------------------------------------ the real binary ---

struct Output {
  int exit_code = -1;
  std::string err;
};

Output RunBinary(const std::string& args, const std::string& err_file) {
  const std::string cmd =
      std::string("'") + SERVODRIFT_BINARY + "' " + args + " >/dev/null 2>'" + err_file + "'";
  Output o;
  const int status = std::system(cmd.c_str());
  o.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream in(err_file);
  std::stringstream ss;
  ss << in.rdbuf();
  o.err = ss.str();
  return o;
}

TEST_F(FeedTest, CliValidationErrorsExitOne) {
  const std::string err = dir_.file("err.txt");
  const std::string csv = dir_.file("x.csv");
  WriteFile(csv, Csv(1, 2));
  const std::string base = "--server 127.0.0.1:9 --token t ";
  for (const std::string& args : std::vector<std::string>{
           "feed " + csv,                                          // no --server/--token
           "feed --server 127.0.0.1:9 --run 1 " + csv,             // no token
           "feed " + base + csv,                                   // neither --run nor --table
           "feed " + base + "--run 1 --table T --gyro G " + csv,   // both hello forms
           "feed " + base + "--table T " + csv,                    // --table without --gyro
           "feed " + base + "--gyro G " + csv,                     // --gyro without --table
           "feed " + base + "--run 0 " + csv,                      // run must be positive
           "feed --server nohost --token t --run 1 " + csv,        // bad address
           "feed --server 127.0.0.1:0 --token t --run 1 " + csv,   // port 0
           "feed " + base + "--run 1 --connect-timeout 0 " + csv,  // bad timeout
           "simulate --speed 5",                                   // --speed needs --live
           "simulate --server 127.0.0.1:9",                        // needs --live
           "simulate --live --token t --run 1",                    // no --server
           "simulate --live " + base,                              // no --run/--table
           "simulate --live " + base + "--run 1 --speed 0",        // speed > 0
           "simulate --live " + base + "--run 1 --out x.csv",      // --out excludes --live
       }) {
    const Output o = RunBinary(args, err);
    EXPECT_EQ(o.exit_code, 1) << args << "\n" << o.err;
    EXPECT_FALSE(o.err.empty()) << args;
  }
}

TEST_F(FeedTest, CliHelpDocumentsExitCodes) {
  const std::string out = dir_.file("help.txt");
  const std::string cmd = std::string("'") + SERVODRIFT_BINARY + "' feed --help >'" + out + "'";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  std::ifstream in(out);
  std::stringstream ss;
  ss << in.rdbuf();
  for (const char* s : {"Exit codes", "--follow", "--connect-timeout", "--table", "--gyro",
                        "SERVODRIFT_TOKEN", "3 finished"}) {
    EXPECT_NE(ss.str().find(s), std::string::npos) << s << "\n" << ss.str();
  }
}

TEST_F(FeedTest, CliFeedExitCodes) {
  const std::string err = dir_.file("err.txt");
  const std::string csv = dir_.file("x.csv");
  WriteFile(csv, Csv(1, 50));
  {
    FakeServer server({});
    const Output o = RunBinary(
        "feed --server 127.0.0.1:" + std::to_string(server.port()) + " --token t --run 7 " + csv,
        err);
    EXPECT_EQ(o.exit_code, 0) << o.err;
    EXPECT_NE(o.err.find("acked 50"), std::string::npos) << o.err;
    EXPECT_EQ(server.stored().size(), 50u);
  }
  {
    FakeServer::Knobs k;
    k.reject_t = {1767225605.5};
    FakeServer server(k);
    const Output o = RunBinary("feed -q --server 127.0.0.1:" + std::to_string(server.port()) +
                                   " --token t --run 7 - < " + csv,
                               err);
    EXPECT_EQ(o.exit_code, 3) << o.err;
    EXPECT_NE(o.err.find("<stdin>:6: server rejected: conflict"), std::string::npos) << o.err;
    EXPECT_EQ(o.err.find("acked"), std::string::npos) << "quiet prints no summary\n" << o.err;
  }
  {
    FakeServer::Knobs k;
    k.refuse = "invalid token";
    FakeServer server(k);
    const Output o = RunBinary(
        "feed --server 127.0.0.1:" + std::to_string(server.port()) + " --token t --run 7 " + csv,
        err);
    EXPECT_EQ(o.exit_code, 2) << o.err;
    EXPECT_NE(o.err.find("invalid token"), std::string::npos) << o.err;
  }
  {
    const Output o =
        RunBinary("feed --connect-timeout 0.3 --server 127.0.0.1:1 --token t --run 7 " + csv, err);
    EXPECT_EQ(o.exit_code, 2) << o.err;
    EXPECT_NE(o.err.find("unreachable"), std::string::npos) << o.err;
  }
  {
    const Output o =
        RunBinary("feed --server 127.0.0.1:1 --token t --run 7 " + dir_.file("missing.csv"), err);
    EXPECT_EQ(o.exit_code, 2) << o.err;
  }
}

TEST_F(FeedTest, CliSimulateLive) {
  FakeServer server({});
  const std::string err = dir_.file("err.txt");
  const Output o = RunBinary(
      "simulate --live --days 0.01 --rate-hz 1 --speed 1e6 --server "
      "127.0.0.1:" +
          std::to_string(server.port()) + " --token t --table T --gyro G",
      err);
  EXPECT_EQ(o.exit_code, 0) << o.err;
  EXPECT_EQ(server.stored().size(), 864u);  // 0.01 day at 1 Hz
  auto hello = ParseHello(server.last_hello());
  ASSERT_TRUE(hello.ok());
  EXPECT_EQ(hello->table, "T");
}

// feed pointed at an HTTP port: the answer is HTTP, so it stops at the first
// hello (no retries for --connect-timeout) and names the mistake.
TEST_F(FeedTest, CliNamesTheHttpPortMistakeAtOnce) {
  FakeServer::Knobs knobs;
  knobs.raw_answer =
      "HTTP/1.1 400 Bad Request\r\nContent-Type: application/json\r\nContent-Length: 2\r\n\r\n{}";
  FakeServer server(knobs);
  const std::string csv = dir_.file("h.csv");
  WriteFile(csv, Csv(1, 4));
  const std::string err = dir_.file("err.txt");
  const std::string port = "127.0.0.1:" + std::to_string(server.port());
  const Output o =
      RunBinary("feed --connect-timeout 600 --server " + port + " --token t --run 7 " + csv, err);
  EXPECT_EQ(o.exit_code, 2) << o.err;
  EXPECT_NE(o.err.find(port + " is an HTTP port (it answered the hello with \"HTTP/1.1 400 Bad "
                              "Request\")"),
            std::string::npos)
      << o.err;
  EXPECT_NE(o.err.find("ingest_listen (default 7411"), std::string::npos) << o.err;
  EXPECT_EQ(server.hellos(), 1);  // not retried

  // Not the protocol at all: the same, without waiting either.
  knobs.raw_answer = "SSH-2.0-OpenSSH_9.2\r\n";
  FakeServer ssh(knobs);
  const std::string ssh_port = "127.0.0.1:" + std::to_string(ssh.port());
  const Output o2 = RunBinary(
      "feed --connect-timeout 600 --server " + ssh_port + " --token t --run 7 " + csv, err);
  EXPECT_EQ(o2.exit_code, 2) << o2.err;
  EXPECT_NE(o2.err.find("does not speak the servodrift ingest protocol"), std::string::npos)
      << o2.err;
  EXPECT_EQ(ssh.hellos(), 1);
}

TEST_F(FeedTest, CliNewGyroGoesInTheTableHello) {
  FakeServer server({});
  const std::string err = dir_.file("err.txt");
  const Output o =
      RunBinary("simulate --live --days 0.01 --rate-hz 1 --speed 1e6 --server 127.0.0.1:" +
                    std::to_string(server.port()) + " --token t --table T --gyro G-NEW --new-gyro",
                err);
  EXPECT_EQ(o.exit_code, 0) << o.err;
  auto hello = ParseHello(server.last_hello());
  ASSERT_TRUE(hello.ok());
  EXPECT_TRUE(hello->new_gyro);
  EXPECT_EQ(hello->gyro, "G-NEW");
  // --new-gyro needs --gyro (a hello by run names no gyro).
  const Output bad = RunBinary("feed --server 127.0.0.1:1 --token t --run 7 --new-gyro x.csv", err);
  EXPECT_EQ(bad.exit_code, 1) << bad.err;
}

TEST_F(FeedTest, CliStopsOnSigtermAfterSettling) {
  FakeServer server({});
  const std::string csv = dir_.file("f.csv");
  WriteFile(csv, Csv(1, 4));
  const std::string err = dir_.file("err.txt");
  const std::string port = "127.0.0.1:" + std::to_string(server.port());
  std::vector<std::string> args = {SERVODRIFT_BINARY, "feed", "--follow", "--server", port,
                                   "--token",         "t",    "--run",    "7",        csv};
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, err.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = 0;
  ASSERT_EQ(posix_spawn(&pid, SERVODRIFT_BINARY, &actions, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&actions);
  EXPECT_TRUE(server.WaitStored(4));
  ASSERT_EQ(::kill(pid, SIGTERM), 0);  // a drain: the feeder waits for the acks
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  std::ifstream in(err);
  std::stringstream ss;
  ss << in.rdbuf();
  EXPECT_NE(ss.str().find("acked 4"), std::string::npos) << ss.str();
}

}  // namespace
}  // namespace servodrift::server
