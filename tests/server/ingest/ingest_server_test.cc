// The TCP ingest listener in process (Store on a file DB + IngestWriter +
// IngestServer on 127.0.0.1, port 0) and the real `servodrift serve`: hello,
// acks after commit, count/lines, error lines, duplicates and conflicts,
// overlong and partial lines, a long stream, limits, timeouts and graceful
// shutdown.
#include "ingest/ingest_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <future>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "metrics/metrics.h"
#include "net/auth_limiter.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/temp_dir.h"
#include "wire/ingest_protocol.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;

constexpr double kT0 = 1.7e9;  // a valid sample time (2023-11)

// A blocking loopback client reading server lines with a deadline.
class Client {
 public:
  // `from`: the local IPv4 address to connect from (another client address
  // on loopback); null: the kernel's choice.
  explicit Client(std::uint16_t port, const char* from = nullptr) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    if (from != nullptr) {
      sockaddr_in local{};
      local.sin_family = AF_INET;
      ::inet_pton(AF_INET, from, &local.sin_addr);
      ::bind(fd_, reinterpret_cast<sockaddr*>(&local), sizeof local);
    }
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  }
  ~Client() {
    if (fd_ >= 0) ::close(fd_);
  }
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  bool connected() const { return connected_; }

  bool Send(const std::string& s) {
    std::size_t done = 0;
    while (done < s.size()) {
      const ssize_t n = ::send(fd_, s.data() + done, s.size() - done, MSG_NOSIGNAL);
      if (n <= 0) return false;
      done += static_cast<std::size_t>(n);
    }
    return true;
  }
  void ShutdownWrite() { ::shutdown(fd_, SHUT_WR); }

  // The next line from the server (without the newline); nullopt on EOF,
  // error or timeout.
  std::optional<std::string> ReadLine(std::chrono::milliseconds timeout = 5000ms) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    std::size_t nl;
    while ((nl = buf_.find('\n')) == std::string::npos) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          end - std::chrono::steady_clock::now());
      if (left.count() <= 0 || eof_) return std::nullopt;
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) return std::nullopt;
      char tmp[65536];
      const ssize_t n = ::recv(fd_, tmp, sizeof tmp, 0);
      if (n <= 0) {
        eof_ = true;
        return std::nullopt;
      }
      buf_.append(tmp, static_cast<std::size_t>(n));
    }
    std::string line = buf_.substr(0, nl);
    buf_.erase(0, nl + 1);
    return line;
  }

  std::optional<ServerMessage> ReadMessage(std::chrono::milliseconds timeout = 5000ms) {
    auto line = ReadLine(timeout);
    if (!line) return std::nullopt;
    auto m = ParseServerMessage(*line);
    EXPECT_TRUE(m.ok()) << "unparsable server line: " << *line;
    if (!m) return std::nullopt;
    return std::move(m).value();
  }

  // True when the server closes the connection within `timeout` (pending
  // lines are discarded).
  bool ClosedWithin(std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (!eof_ && std::chrono::steady_clock::now() < end) {
      buf_.clear();
      ReadLine(20ms);
    }
    return eof_;
  }

 private:
  int fd_ = -1;
  bool connected_ = false;
  bool eof_ = false;
  std::string buf_;
};

std::string Line(double t, double x, double y) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "%.6f,%.6f,%.6f\n", t, x, y);
  return buf;
}

// Messages up to and including the first ack with lines ≥ `lines`, checking
// the ordering contract on the way: every error line k arrives before any
// ack with lines ≥ k, and acks never go backwards.
struct Transcript {
  std::vector<ServerMessage> errors;
  std::optional<ServerMessage> last_ack;
};
Transcript ReadUntilLines(Client& c, std::int64_t lines,
                          std::chrono::milliseconds timeout = 10'000ms) {
  Transcript tr;
  std::int64_t acked_lines = 0, acked_count = 0;
  for (;;) {
    auto m = c.ReadMessage(timeout);
    if (!m) {
      ADD_FAILURE() << "no ack with lines >= " << lines << " (last lines " << acked_lines << ")";
      return tr;
    }
    if (m->kind == ServerMessage::Kind::kLineError) {
      EXPECT_GT(m->line, acked_lines) << "error for line " << m->line << " after its ack";
      tr.errors.push_back(*m);
      continue;
    }
    EXPECT_EQ(m->kind, ServerMessage::Kind::kAck);
    EXPECT_GE(m->lines, acked_lines);
    EXPECT_GE(m->count, acked_count);
    acked_lines = m->lines;
    acked_count = m->count;
    tr.last_ack = *m;
    if (m->lines >= lines) return tr;
  }
}

class IngestServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    db_ = dir_.file("ingest.db");
    auto store = Store::Open(db_);
    ASSERT_TRUE(store.ok()) << store.error().message;
    auto table = (*store)->CreateTable("T1", 45.0);
    ASSERT_TRUE(table.ok()) << table.error().message;
    table_token_ = table->ingest_token;
    RunSpec spec;
    spec.gyro_serial = "G1";
    spec.table_name = "T1";
    auto run = (*store)->CreateRun(spec);
    ASSERT_TRUE(run.ok()) << run.error().message;
    run_ = run->id;
    run_token_ = run->ingest_token;
    spec.gyro_serial = "G2";
    auto run2 = (*store)->CreateRun(spec);
    ASSERT_TRUE(run2.ok());
    run2_ = run2->id;
    run2_token_ = run2->ingest_token;
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), &metrics_);
  }

  void StartServer(IngestServerOptions o = {}) {
    o.listen = {"127.0.0.1", 0};
    server_ = std::make_unique<IngestServer>(o, writer_.get(), &metrics_);
    auto bound = server_->Start();
    ASSERT_TRUE(bound.ok()) << bound.error().message;
    ASSERT_NE(bound->port, 0);
    port_ = bound->port;
  }

  void TearDown() override {
    if (server_) server_->Shutdown(2000ms);
    if (writer_) writer_->Stop();
    server_.reset();
  }

  std::string HelloRun(std::int64_t run, const std::string& token) {
    Hello h;
    h.run = run;
    h.token = token;
    return FormatHello(h) + "\n";
  }

  // Connects and says hello to run_; expects it accepted.
  std::unique_ptr<Client> Open(std::int64_t run, const std::string& token) {
    auto c = std::make_unique<Client>(port_);
    EXPECT_TRUE(c->connected());
    EXPECT_TRUE(c->Send(HelloRun(run, token)));
    auto m = c->ReadMessage();
    EXPECT_TRUE(m && m->kind == ServerMessage::Kind::kHelloOk);
    if (m) {
      EXPECT_EQ(m->run, run);
    }
    return c;
  }

  // The committed samples of a run, read on a fresh connection to the file.
  std::vector<Sample> Stored(std::int64_t run) {
    std::vector<Sample> out;
    auto reader = StoreReader::Open(db_);
    EXPECT_TRUE(reader.ok());
    if (!reader) return out;
    auto n = (*reader)->ReadSamples(run, {}, [&](std::span<const Sample> block) {
      out.insert(out.end(), block.begin(), block.end());
      return true;
    });
    EXPECT_TRUE(n.ok());
    return out;
  }

  test_support::TempDir dir_{"servodrift_ingest_test_"};
  std::string db_;
  Metrics metrics_;
  std::unique_ptr<IngestWriter> writer_;
  std::unique_ptr<IngestServer> server_;
  std::uint16_t port_ = 0;
  std::int64_t run_ = 0, run2_ = 0;
  std::string run_token_, run2_token_, table_token_;
};

TEST_F(IngestServerTest, HelloByRunAnswersLastTNullThenTheStoredT) {
  StartServer();
  {
    Client c(port_);
    ASSERT_TRUE(c.Send(HelloRun(run_, run_token_)));
    auto hello = c.ReadLine();
    ASSERT_TRUE(hello);
    EXPECT_EQ(*hello, FormatHelloOk(run_, std::nullopt));
    ASSERT_TRUE(c.Send(Line(kT0, 1, 2) + Line(kT0 + 1, 1, 2) + Line(kT0 + 2, 1, 2)));
    Transcript tr = ReadUntilLines(c, 4);
    ASSERT_TRUE(tr.last_ack);
    EXPECT_TRUE(tr.errors.empty());
    EXPECT_EQ(tr.last_ack->count, 3);
    EXPECT_EQ(tr.last_ack->lines, 4);
    ASSERT_TRUE(tr.last_ack->t);
    EXPECT_DOUBLE_EQ(*tr.last_ack->t, kT0 + 2);
    EXPECT_EQ(server_->live_connections(), 1u);
    EXPECT_EQ(metrics_.ingest_connections.value(), 1);
  }
  Client c(port_);
  ASSERT_TRUE(c.Send(HelloRun(run_, run_token_)));
  auto m = c.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloOk);
  ASSERT_TRUE(m->t);
  EXPECT_DOUBLE_EQ(*m->t, kT0 + 2);
  EXPECT_EQ(metrics_.samples_accepted.value(), 3u);
  EXPECT_NE(metrics_.RenderPrometheus().find("servodrift_ingest_connections "), std::string::npos);
}

TEST_F(IngestServerTest, WrongTokenAndUnknownRunGetTheSameRefusalThenClose) {
  StartServer();
  std::string refusals[2];
  const std::string hellos[2] = {HelloRun(run_, run2_token_), HelloRun(run_ + 1000, run_token_)};
  for (int i = 0; i < 2; ++i) {
    Client c(port_);
    ASSERT_TRUE(c.Send(hellos[i] + Line(kT0, 1, 2)));
    auto m = c.ReadMessage();
    ASSERT_TRUE(m);
    EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
    refusals[i] = m->error;
    EXPECT_TRUE(c.ClosedWithin(3000ms));
  }
  EXPECT_FALSE(refusals[0].empty());
  EXPECT_EQ(refusals[0], refusals[1]);
  // A malformed hello, too.
  Client c(port_);
  ASSERT_TRUE(c.Send("not json\n"));
  auto m = c.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_TRUE(c.ClosedWithin(3000ms));
  EXPECT_EQ(metrics_.ingest_hello_refused.value(), 3u);
  EXPECT_TRUE(Stored(run_).empty());
}

TEST_F(IngestServerTest, InactiveRunIsRefused) {
  std::promise<Status> finished;
  ASSERT_TRUE(writer_->TrySubmit(
      [this, &finished](Store& s) { finished.set_value(s.FinishRun(run_)); }, nullptr));
  ASSERT_TRUE(finished.get_future().get().ok());
  StartServer();
  Client c(port_);
  ASSERT_TRUE(c.Send(HelloRun(run_, run_token_)));
  auto m = c.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_NE(m->error.find("not active"), std::string::npos) << m->error;
  EXPECT_TRUE(c.ClosedWithin(3000ms));
}

TEST_F(IngestServerTest, HelloByTableCreatesThenResumesTheRun) {
  StartServer();
  Hello h;
  h.table = "T1";
  h.gyro = "G9";
  h.token = table_token_;
  h.new_gyro = true;  // a gyro the store does not know yet
  std::int64_t first = 0;
  for (int i = 0; i < 2; ++i) {
    Client c(port_);
    ASSERT_TRUE(c.Send(FormatHello(h) + "\n" + Line(kT0 + i, 1, 2)));
    auto m = c.ReadMessage();
    ASSERT_TRUE(m);
    ASSERT_EQ(m->kind, ServerMessage::Kind::kHelloOk) << m->error;
    if (i == 0) {
      first = m->run;
      EXPECT_NE(first, run_);
      EXPECT_NE(first, run2_);
      EXPECT_FALSE(m->t);
    } else {
      EXPECT_EQ(m->run, first);
      ASSERT_TRUE(m->t);
      EXPECT_DOUBLE_EQ(*m->t, kT0);
    }
    Transcript tr = ReadUntilLines(c, 2);
    ASSERT_TRUE(tr.last_ack);
    EXPECT_EQ(tr.last_ack->count, 1);
  }
  EXPECT_EQ(Stored(first).size(), 2u);
  // Wrong table token.
  h.token = run_token_;
  Client c(port_);
  ASSERT_TRUE(c.Send(FormatHello(h) + "\n"));
  auto m = c.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_TRUE(c.ClosedWithin(3000ms));
}

TEST_F(IngestServerTest, BadLinesGetErrorLinesWithTheirNumbersAndTheStreamGoesOn) {
  StartServer();
  auto c = Open(run_, run_token_);
  // Line 1 is the hello.
  const std::string text = Line(kT0, 1, 2) +          // 2 ok
                           "garbage\n" +              // 3 bad syntax
                           "\n" +                     // 4 blank: skipped
                           "t,theta_x,theta_y\r\n" +  // 5 header: skipped
                           Line(kT0 + 1, 3, 4) +      // 6 ok
                           "1.7e9,2\n" +              // 7 two fields
                           Line(kT0 + 2, 100, 0) +    // 8 |theta_x| > 90: invalid
                           Line(kT0 + 3, 5, 6);       // 9 ok
  ASSERT_TRUE(c->Send(text));
  Transcript tr = ReadUntilLines(*c, 9);
  ASSERT_TRUE(tr.last_ack);
  ASSERT_EQ(tr.errors.size(), 3u);
  EXPECT_EQ(tr.errors[0].line, 3);
  EXPECT_EQ(tr.errors[1].line, 7);
  EXPECT_EQ(tr.errors[2].line, 8);
  EXPECT_NE(tr.errors[2].error.find("90"), std::string::npos) << tr.errors[2].error;
  EXPECT_EQ(tr.last_ack->count, 3);
  EXPECT_EQ(tr.last_ack->lines, 9);
  // The stream goes on after errors; an error-only batch is answered too.
  ASSERT_TRUE(c->Send("x,y,z\n" + Line(kT0 + 4, 1, 1)));
  tr = ReadUntilLines(*c, 11);
  ASSERT_EQ(tr.errors.size(), 1u);
  EXPECT_EQ(tr.errors[0].line, 10);
  EXPECT_EQ(tr.last_ack->count, 4);
  EXPECT_EQ(Stored(run_).size(), 4u);
  EXPECT_EQ(metrics_.samples_rejected.value(), 4u);
}

TEST_F(IngestServerTest, AcksComeAfterCommitAndMatchTheStore) {
  StartServer();
  auto c = Open(run_, run_token_);
  std::string text;
  for (int i = 0; i < 500; ++i) text += Line(kT0 + i * 0.1, 0.001 * i, -0.002 * i);
  ASSERT_TRUE(c->Send(text));
  Transcript tr = ReadUntilLines(*c, 501);
  ASSERT_TRUE(tr.last_ack);
  EXPECT_EQ(tr.last_ack->count, 500);
  ASSERT_TRUE(tr.last_ack->t);
  EXPECT_NEAR(*tr.last_ack->t, kT0 + 49.9, 1e-6);
  // Right after the ack, another connection to the file sees all of it.
  const std::vector<Sample> stored = Stored(run_);
  ASSERT_EQ(stored.size(), 500u);
  EXPECT_NEAR(stored[250].t_s, kT0 + 25.0, 1e-6);
  EXPECT_NEAR(stored[250].theta_x_deg, 0.25, 1e-9);
  EXPECT_NEAR(stored[250].theta_y_deg, -0.5, 1e-9);
}

TEST_F(IngestServerTest, DuplicatesAreCountedConflictsReportedAndNotOverwritten) {
  StartServer();
  auto c = Open(run_, run_token_);
  ASSERT_TRUE(c->Send(Line(kT0, 1, 2) + Line(kT0 + 1, 1, 2)));
  Transcript tr = ReadUntilLines(*c, 3);
  ASSERT_TRUE(tr.last_ack);
  EXPECT_EQ(tr.last_ack->count, 2);
  // Line 4 duplicates line 2; line 5 conflicts with line 3; line 6 is new.
  ASSERT_TRUE(c->Send(Line(kT0, 1, 2) + Line(kT0 + 1, 7, 7) + Line(kT0 + 2, 1, 2)));
  tr = ReadUntilLines(*c, 6);
  ASSERT_TRUE(tr.last_ack);
  ASSERT_EQ(tr.errors.size(), 1u);
  EXPECT_EQ(tr.errors[0].line, 5);
  EXPECT_NE(tr.errors[0].error.find("conflict"), std::string::npos) << tr.errors[0].error;
  EXPECT_EQ(tr.last_ack->count, 4);  // 2 + duplicate + new
  const std::vector<Sample> stored = Stored(run_);
  ASSERT_EQ(stored.size(), 3u);
  EXPECT_DOUBLE_EQ(stored[1].theta_x_deg, 1.0);  // kept
  EXPECT_EQ(metrics_.samples_duplicate.value(), 1u);
  EXPECT_EQ(metrics_.samples_accepted.value(), 3u);
}

TEST_F(IngestServerTest, OutOfOrderSamplesAreStoredAndAckedWithTheNewestT) {
  StartServer();
  auto c = Open(run_, run_token_);
  ASSERT_TRUE(c->Send(Line(kT0 + 10, 1, 1) + Line(kT0 + 20, 1, 1)));
  ASSERT_TRUE(ReadUntilLines(*c, 3).last_ack);
  ASSERT_TRUE(c->Send(Line(kT0 + 5, 2, 2) + Line(kT0 + 15, 3, 3) + Line(kT0 + 1, 4, 4)));
  Transcript tr = ReadUntilLines(*c, 6);
  ASSERT_TRUE(tr.last_ack && tr.last_ack->t);
  EXPECT_DOUBLE_EQ(*tr.last_ack->t, kT0 + 20);
  EXPECT_EQ(tr.last_ack->count, 5);
  const std::vector<Sample> stored = Stored(run_);
  ASSERT_EQ(stored.size(), 5u);
  EXPECT_DOUBLE_EQ(stored.front().t_s, kT0 + 1);
  EXPECT_DOUBLE_EQ(stored.back().t_s, kT0 + 20);
}

TEST_F(IngestServerTest, OverlongLineIsReportedAndSkipped) {
  StartServer();
  auto c = Open(run_, run_token_);
  // Line 2: 100 kB without a newline for a while (sent in pieces), line 3 ok.
  const std::string chunk(10'000, '7');
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(c->Send(chunk));
  ASSERT_TRUE(c->Send("\n" + Line(kT0, 1, 2)));
  Transcript tr = ReadUntilLines(*c, 3);
  ASSERT_TRUE(tr.last_ack);
  ASSERT_EQ(tr.errors.size(), 1u);
  EXPECT_EQ(tr.errors[0].line, 2);
  EXPECT_NE(tr.errors[0].error.find("longer"), std::string::npos) << tr.errors[0].error;
  EXPECT_EQ(tr.last_ack->count, 1);
  // Exactly at the limit (with CRLF) is not overlong.
  std::string at_limit = Line(kT0 + 1, 1, 2);
  at_limit.pop_back();
  at_limit.insert(0, kMaxSampleLineBytes - at_limit.size(), ' ');
  ASSERT_TRUE(c->Send(at_limit + "\r\n"));
  tr = ReadUntilLines(*c, 4);
  EXPECT_TRUE(tr.errors.empty());
  EXPECT_EQ(tr.last_ack->count, 2);
}

TEST_F(IngestServerTest, HalfCloseGetsFinalAckAndAPartialLastLineIsNotStored) {
  StartServer();
  auto c = Open(run_, run_token_);
  std::string partial = Line(kT0 + 1, 1, 2);
  partial.pop_back();
  ASSERT_TRUE(c->Send(Line(kT0, 1, 2) + partial));
  c->ShutdownWrite();
  Transcript tr = ReadUntilLines(*c, 2);
  ASSERT_TRUE(tr.last_ack);
  EXPECT_EQ(tr.last_ack->count, 1);
  EXPECT_EQ(tr.last_ack->lines, 2);
  EXPECT_TRUE(c->ClosedWithin(3000ms));
  const std::vector<Sample> stored = Stored(run_);
  ASSERT_EQ(stored.size(), 1u);
  EXPECT_DOUBLE_EQ(stored[0].t_s, kT0);
}

// 200k samples on one connection, sent by one thread while another reads.
TEST_F(IngestServerTest, ManySamplesAreAllAckedWithAnExactCount) {
  StartServer();
  auto c = Open(run_, run_token_);
  constexpr int kN = 200'000;
  const auto t_start = std::chrono::steady_clock::now();
  std::thread sender([&c] {
    std::string text;
    for (int i = 0; i < kN; ++i) {
      text += Line(kT0 + i * 0.01, 1e-4 * (i % 1000), -1e-4 * (i % 777));
      if (text.size() > 256 * 1024) {
        ASSERT_TRUE(c->Send(text));
        text.clear();
      }
    }
    ASSERT_TRUE(c->Send(text));
  });
  Transcript tr = ReadUntilLines(*c, kN + 1, 60'000ms);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  sender.join();
  ASSERT_TRUE(tr.last_ack);
  EXPECT_TRUE(tr.errors.empty());
  EXPECT_EQ(tr.last_ack->count, kN);
  EXPECT_EQ(tr.last_ack->lines, kN + 1);
  EXPECT_EQ(Stored(run_).size(), static_cast<std::size_t>(kN));
  std::printf("[ throughput ] %d samples in %.3f s: %.0f samples/s on one connection\n", kN,
              seconds, kN / seconds);
}

TEST_F(IngestServerTest, TwoConcurrentConnectionsToDifferentRuns) {
  IngestServerOptions o;
  o.io_threads = 2;
  StartServer(o);
  auto a = Open(run_, run_token_);
  auto b = Open(run2_, run2_token_);
  constexpr int kN = 20'000;
  auto feed = [](Client& c, double dx) {
    std::string text;
    for (int i = 0; i < kN; ++i) text += Line(kT0 + i, dx, dx);
    return c.Send(text);
  };
  std::thread ta([&] { EXPECT_TRUE(feed(*a, 1.0)); });
  std::thread tb([&] { EXPECT_TRUE(feed(*b, 2.0)); });
  Transcript ra = ReadUntilLines(*a, kN + 1, 30'000ms);
  Transcript rb = ReadUntilLines(*b, kN + 1, 30'000ms);
  ta.join();
  tb.join();
  ASSERT_TRUE(ra.last_ack && rb.last_ack);
  EXPECT_EQ(ra.last_ack->count, kN);
  EXPECT_EQ(rb.last_ack->count, kN);
  const auto sa = Stored(run_);
  const auto sb = Stored(run2_);
  ASSERT_EQ(sa.size(), static_cast<std::size_t>(kN));
  ASSERT_EQ(sb.size(), static_cast<std::size_t>(kN));
  EXPECT_DOUBLE_EQ(sa[kN / 2].theta_x_deg, 1.0);
  EXPECT_DOUBLE_EQ(sb[kN / 2].theta_x_deg, 2.0);
}

TEST_F(IngestServerTest, ConnectionCapRefusesTheExtraConnection) {
  IngestServerOptions o;
  o.limits.max_connections = 2;
  StartServer(o);
  auto a = Open(run_, run_token_);
  auto b = Open(run2_, run2_token_);
  Client c(port_);
  ASSERT_TRUE(c.connected());
  auto m = c.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_EQ(m->error, "too many connections");
  EXPECT_TRUE(c.ClosedWithin(3000ms));
  EXPECT_EQ(metrics_.ingest_connections_refused.value(), 1u);
  // Both said hello, so none could be displaced: refused for the total cap.
  EXPECT_EQ(metrics_.ingest_connections_refused.value("max_connections"), 1u);
  EXPECT_NE(metrics_.RenderPrometheus().find(
                "servodrift_ingest_connections_refused_total{reason=\"max_connections\"} 1\n"),
            std::string::npos);
  // The two connections still work.
  ASSERT_TRUE(a->Send(Line(kT0, 1, 1)));
  EXPECT_EQ(ReadUntilLines(*a, 2).last_ack->count, 1);
}

TEST_F(IngestServerTest, SilentClientIsClosedAfterTheHelloTimeout) {
  IngestServerOptions o;
  o.limits.read_timeout = 200ms;
  StartServer(o);
  Client c(port_);
  ASSERT_TRUE(c.connected());
  const auto t0 = std::chrono::steady_clock::now();
  auto m = c.ReadMessage(3000ms);
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_TRUE(c.ClosedWithin(3000ms));
  EXPECT_GE(std::chrono::steady_clock::now() - t0, 190ms);
}

TEST_F(IngestServerTest, IdleTimeoutClosesButBlankLinesKeepAlive) {
  IngestServerOptions o;
  o.idle_timeout = 300ms;
  StartServer(o);
  auto keep = Open(run_, run_token_);
  auto idle = Open(run2_, run2_token_);
  ASSERT_TRUE(idle->Send(Line(kT0, 1, 1)));
  ASSERT_TRUE(ReadUntilLines(*idle, 2).last_ack);
  for (int i = 0; i < 10; ++i) {
    ASSERT_TRUE(keep->Send("\n"));
    std::this_thread::sleep_for(100ms);
  }
  EXPECT_TRUE(idle->ClosedWithin(2000ms));
  // The keep-alive connection is still served.
  ASSERT_TRUE(keep->Send(Line(kT0, 1, 1)));
  Transcript tr = ReadUntilLines(*keep, 12);
  ASSERT_TRUE(tr.last_ack);
  EXPECT_EQ(tr.last_ack->count, 1);
}

TEST_F(IngestServerTest, RunFinishedMidStreamGetsErrorLinesAndClose) {
  StartServer();
  auto c = Open(run_, run_token_);
  ASSERT_TRUE(c->Send(Line(kT0, 1, 1)));
  ASSERT_TRUE(ReadUntilLines(*c, 2).last_ack);
  std::promise<Status> finished;
  ASSERT_TRUE(writer_->TrySubmit(
      [this, &finished](Store& s) { finished.set_value(s.FinishRun(run_)); }, nullptr));
  ASSERT_TRUE(finished.get_future().get().ok());
  ASSERT_TRUE(c->Send(Line(kT0 + 1, 1, 1) + Line(kT0 + 2, 1, 1)));
  std::vector<std::int64_t> error_lines;
  for (;;) {
    auto m = c->ReadMessage(3000ms);
    if (!m) break;
    EXPECT_EQ(m->kind, ServerMessage::Kind::kLineError) << "no ack for unstored data";
    error_lines.push_back(m->line);
  }
  EXPECT_EQ(error_lines, (std::vector<std::int64_t>{3, 4}));
  EXPECT_TRUE(c->ClosedWithin(1000ms));
  EXPECT_EQ(Stored(run_).size(), 1u);
}

// A full writer queue: the connection stops reading and retries; once the
// writer catches up everything is acked.
TEST_F(IngestServerTest, FullWriterQueueIsRetriedUntilAccepted) {
  StartServer();
  auto c = Open(run_, run_token_);
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  ASSERT_TRUE(writer_->TrySubmit([released](Store&) { released.wait(); }, nullptr));
  int fillers = 0;
  while (writer_->TrySubmit([](Store&) {}, nullptr)) ++fillers;
  ASSERT_GT(fillers, 0);
  ASSERT_TRUE(c->Send(Line(kT0, 1, 1) + Line(kT0 + 1, 1, 1)));
  // Nothing can be committed while the writer is blocked.
  EXPECT_FALSE(c->ReadMessage(300ms));
  release.set_value();
  Transcript tr = ReadUntilLines(*c, 3);
  ASSERT_TRUE(tr.last_ack);
  EXPECT_EQ(tr.last_ack->count, 2);
  EXPECT_EQ(Stored(run_).size(), 2u);
}

// Shutdown while a client streams: everything acked is stored, the stored
// samples are a gap-free prefix of the stream, and the connection closes.
TEST_F(IngestServerTest, GracefulShutdownWhileStreamingLosesNoAckedData) {
  StartServer();
  auto c = Open(run_, run_token_);
  std::atomic<bool> stop{false};
  std::atomic<int> sent{0};
  std::thread sender([&] {
    for (int i = 0; !stop.load(); i += 100) {
      std::string text;
      for (int k = i; k < i + 100; ++k) text += Line(kT0 + k * 0.01, 1, 1);
      if (!c->Send(text)) return;
      sent.store(i + 100);
    }
  });
  std::optional<ServerMessage> last_ack;
  std::mutex mu;
  std::thread reader([&] {
    for (;;) {
      auto m = c->ReadMessage(10'000ms);
      if (!m) return;
      EXPECT_EQ(m->kind, ServerMessage::Kind::kAck);
      std::lock_guard lock(mu);
      last_ack = *m;
    }
  });
  while (sent.load() < 20'000) std::this_thread::sleep_for(1ms);
  const auto t0 = std::chrono::steady_clock::now();
  server_->Shutdown(5000ms);
  const double shutdown_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(server_->live_connections(), 0u);
  stop.store(true);
  sender.join();  // its last send fails once the server has closed
  reader.join();  // ends at the server's close
  c.reset();
  EXPECT_LT(shutdown_s, 4.0);
  ASSERT_TRUE(last_ack);
  const std::vector<Sample> stored = Stored(run_);
  EXPECT_GE(static_cast<std::int64_t>(stored.size()), last_ack->count);
  EXPECT_EQ(last_ack->lines, last_ack->count + 1);
  for (std::size_t i = 0; i < stored.size(); ++i) {
    ASSERT_NEAR(stored[i].t_s, kT0 + static_cast<double>(i) * 0.01, 1e-6) << "gap at " << i;
  }
  // A shut-down server accepts nothing.
  Client late(port_);
  EXPECT_TRUE(!late.connected() || late.ClosedWithin(1000ms));
}

// ---------------------------------------------------------------------------
// The real binary: `servodrift serve` logs both bound ports, takes a TCP
// stream and stops gracefully on SIGTERM.

// Polls `cond` every 5 ms until it holds or `timeout` passes.
template <typename F>
bool Eventually(F cond, std::chrono::milliseconds timeout = 5000ms) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (!cond()) {
    if (std::chrono::steady_clock::now() > end) return false;
    std::this_thread::sleep_for(5ms);
  }
  return true;
}

// Clients that connect and never say hello fill both the connection cap and
// the awaiting-hello cap; an authenticated feed still gets in (the oldest
// silent one makes room) and streams.
TEST_F(IngestServerTest, NeverHelloClientsDoNotKeepAnAuthenticatedFeedOut) {
  IngestServerOptions o;
  o.limits.max_connections = 6;
  o.limits.max_connections_per_address = 0;
  o.max_pending_hellos = 3;
  o.hello_timeout = 60s;  // the squatters would stay for the whole test
  StartServer(o);
  std::vector<std::unique_ptr<Client>> squatters;
  for (int i = 0; i < 6; ++i) {
    squatters.push_back(std::make_unique<Client>(port_));
    ASSERT_TRUE(squatters.back()->connected());
  }
  // Never more than max_pending_hellos of them stay: the others were refused
  // to make room for the newer ones. (Waiting for the evictions first: on a
  // loaded machine live == 3 also holds before the last three are accepted.)
  ASSERT_TRUE(
      Eventually([&] { return metrics_.ingest_connections_refused.value("evicted") >= 3u; }));
  ASSERT_TRUE(Eventually([&] { return server_->live_connections() == 3; }));
  EXPECT_GE(metrics_.ingest_connections_refused.value(), 3u);
  // Each was displaced for a newcomer: evicted, never refused at the door.
  EXPECT_GE(metrics_.ingest_connections_refused.value("evicted"), 3u);
  EXPECT_EQ(metrics_.ingest_connections_refused.value("max_pending_hellos"), 0u);
  EXPECT_EQ(metrics_.ingest_connections_refused.value("max_connections"), 0u);
  auto feed = Open(run_, run_token_);
  ASSERT_TRUE(feed->Send(Line(kT0, 1, 1)));
  Transcript tr = ReadUntilLines(*feed, 2);
  ASSERT_TRUE(tr.last_ack);
  EXPECT_EQ(tr.last_ack->count, 1);
  // The streaming feed is never displaced: more silent clients only push
  // out silent ones.
  for (int i = 0; i < 4; ++i) squatters.push_back(std::make_unique<Client>(port_));
  ASSERT_TRUE(Eventually([&] { return server_->live_connections() == 4; }));
  ASSERT_TRUE(feed->Send(Line(kT0 + 1, 1, 1)));
  tr = ReadUntilLines(*feed, 3);
  ASSERT_TRUE(tr.last_ack);
  EXPECT_EQ(tr.last_ack->count, 2);
}

// With no room for a connection waiting for its hello and nobody waiting to
// displace, the newcomer is refused under the awaiting-hello cap's reason.
TEST_F(IngestServerTest, PendingHelloCapWithNobodyToDisplaceRefusesTheNewcomer) {
  IngestServerOptions o;
  o.max_pending_hellos = 0;  // no connection may wait for its hello
  StartServer(o);
  Client c(port_);
  ASSERT_TRUE(c.connected());
  auto m = c.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_EQ(m->error, "too many connections");
  EXPECT_TRUE(c.ClosedWithin(3000ms));
  EXPECT_EQ(metrics_.ingest_connections_refused.value("max_pending_hellos"), 1u);
  EXPECT_EQ(metrics_.ingest_connections_refused.value(), 1u);
}

TEST_F(IngestServerTest, SilentClientIsClosedAfterTheShortHelloDeadline) {
  IngestServerOptions o;
  o.hello_timeout = 300ms;  // read_timeout stays 30 s
  StartServer(o);
  Client c(port_);
  const auto t0 = std::chrono::steady_clock::now();
  auto m = c.ReadMessage(5000ms);
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_TRUE(c.ClosedWithin(3000ms));
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(took, 290ms);
  EXPECT_LT(took, 5000ms);
}

TEST_F(IngestServerTest, PerAddressConnectionLimit) {
  IngestServerOptions o;
  o.limits.max_connections_per_address = 2;
  StartServer(o);
  auto a = Open(run_, run_token_);
  auto b = Open(run2_, run2_token_);
  Client third(port_, "127.0.0.1");
  auto m = third.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
  EXPECT_EQ(m->error, "too many connections");
  EXPECT_TRUE(third.ClosedWithin(3000ms));
  EXPECT_EQ(metrics_.ingest_connections_refused.value("max_connections_per_address"), 1u);
  EXPECT_EQ(metrics_.ingest_connections_refused.value(), 1u) << "under that reason only";
  // Another address is not affected.
  Client other(port_, "127.0.0.2");
  ASSERT_TRUE(other.connected());
  Hello h;
  h.table = "T1";
  h.gyro = "G9";
  h.token = table_token_;
  h.new_gyro = true;  // a gyro the store does not know yet
  ASSERT_TRUE(other.Send(FormatHello(h) + "\n"));
  auto ok = other.ReadMessage();
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->kind, ServerMessage::Kind::kHelloOk);
}

// Wrong hello tokens count against the address: after the limit the hello is
// refused before its token is checked, even a correct one; another address
// is served.
TEST_F(IngestServerTest, WrongHelloTokensAreRateLimitedPerAddress) {
  IngestServerOptions o;
  AuthLimiterOptions lo;
  lo.max_failures = 3;
  lo.window = 600s;
  o.auth_limiter = std::make_shared<AuthFailureLimiter>(lo);
  StartServer(o);
  for (int i = 0; i < 3; ++i) {
    Client c(port_);
    ASSERT_TRUE(c.Send(HelloRun(run_, "wrong-token-" + std::to_string(i))));
    auto m = c.ReadMessage();
    ASSERT_TRUE(m);
    EXPECT_EQ(m->error, "unknown run or wrong token");
  }
  {
    Client c(port_);
    ASSERT_TRUE(c.Send(HelloRun(run_, run_token_)));
    auto m = c.ReadMessage();
    ASSERT_TRUE(m);
    EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
    EXPECT_EQ(m->error, "too many failed authentications from this address");
    ASSERT_TRUE(m->retry_ms);
    EXPECT_GT(*m->retry_ms, 0);
  }
  Client other(port_, "127.0.0.2");
  ASSERT_TRUE(other.Send(HelloRun(run_, run_token_)));
  auto m = other.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloOk);
}

// A rotated table token: the old one is refused for new hellos at once, the
// new one is accepted, and a stream opened before the rotation goes on.
TEST_F(IngestServerTest, RotatedTableTokenRefusesTheOldOne) {
  StartServer();
  Hello h;
  h.table = "T1";
  h.gyro = "G7";
  h.token = table_token_;
  h.new_gyro = true;  // a gyro the store does not know yet
  Client before(port_);
  ASSERT_TRUE(before.Send(FormatHello(h) + "\n"));
  auto ok = before.ReadMessage();
  ASSERT_TRUE(ok && ok->kind == ServerMessage::Kind::kHelloOk);
  std::promise<core::Result<std::string>> rotated;
  ASSERT_TRUE(writer_->TrySubmit([&](Store& s) { rotated.set_value(s.RotateTableToken("T1")); },
                                 [](const Status&) {}, 0));
  auto fresh = rotated.get_future().get();
  ASSERT_TRUE(fresh.ok()) << fresh.error().message;
  EXPECT_NE(*fresh, table_token_);
  {
    Client c(port_);
    ASSERT_TRUE(c.Send(FormatHello(h) + "\n"));
    auto m = c.ReadMessage();
    ASSERT_TRUE(m);
    EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloRefused);
    EXPECT_EQ(m->error, "unknown table or wrong token");
  }
  h.token = *fresh;
  Client c(port_);
  ASSERT_TRUE(c.Send(FormatHello(h) + "\n"));
  auto m = c.ReadMessage();
  ASSERT_TRUE(m);
  EXPECT_EQ(m->kind, ServerMessage::Kind::kHelloOk);
  // The stream from before the rotation still stores.
  ASSERT_TRUE(before.Send(Line(kT0, 1, 1)));
  Transcript tr = ReadUntilLines(before, 2);
  ASSERT_TRUE(tr.last_ack);
  EXPECT_EQ(tr.last_ack->count, 1);
}

TEST(ServeBinaryTest, ListeningLineNamesTheIngestPortAndTcpIngestWorks) {
  test_support::TempDir dir("servodrift_serve_test_");
  const std::string db = dir.file("serve.db");
  std::int64_t run = 0;
  std::string token;
  {
    auto store = Store::Open(db);
    ASSERT_TRUE(store.ok());
    ASSERT_TRUE((*store)->CreateTable("T", 10).ok());
    RunSpec spec;
    spec.gyro_serial = "G";
    spec.table_name = "T";
    auto r = (*store)->CreateRun(spec);
    ASSERT_TRUE(r.ok());
    run = r->id;
    token = r->ingest_token;
  }
  const std::string log = dir.file("stderr.txt");
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    ::dup2(fd, 2);
    ::setenv("SERVODRIFT_ADMIN_TOKEN",
             "a8f3c1e5b7d9f0a2c4e6b8d0f1a3c5e7b9d1f3a5c7e9b0d2f4a6c8e0b1d3f5a7", 1);
    ::execl(SERVODRIFT_BINARY, SERVODRIFT_BINARY, "serve", "--http-listen", "127.0.0.1:0",
            "--ingest-listen", "127.0.0.1:0", "--db", db.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  std::uint16_t port = 0;
  const auto deadline = std::chrono::steady_clock::now() + 10s;
  std::string text;
  while (port == 0 && std::chrono::steady_clock::now() < deadline) {
    std::ifstream in(log);
    std::stringstream ss;
    ss << in.rdbuf();
    text = ss.str();
    const std::size_t at = text.find("ingest=127.0.0.1:");
    if (at != std::string::npos && text.find(" db=", at) != std::string::npos) {
      port = static_cast<std::uint16_t>(std::stoi(text.substr(at + 17)));
    } else {
      std::this_thread::sleep_for(20ms);
    }
  }
  ASSERT_NE(port, 0) << text;
  EXPECT_NE(text.find("listening http=127.0.0.1:"), std::string::npos) << text;
  {
    Client c(port);
    ASSERT_TRUE(c.connected());
    Hello h;
    h.run = run;
    h.token = token;
    ASSERT_TRUE(c.Send(FormatHello(h) + "\n" + Line(kT0, 1, 2) + Line(kT0 + 1, 1, 2)));
    auto m = c.ReadMessage();
    ASSERT_TRUE(m && m->kind == ServerMessage::Kind::kHelloOk);
    Transcript tr = ReadUntilLines(c, 3);
    ASSERT_TRUE(tr.last_ack);
    EXPECT_EQ(tr.last_ack->count, 2);
    // Shut down with the connection open and one more line pending.
    ASSERT_TRUE(c.Send(Line(kT0 + 2, 1, 2)));
    ::kill(pid, SIGTERM);
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  }
  auto reader = StoreReader::Open(db);
  ASSERT_TRUE(reader.ok());
  auto info = (*reader)->GetRun(run);
  ASSERT_TRUE(info.ok());
  EXPECT_GE(info->samples, 2);
}

}  // namespace
}  // namespace servodrift::server
