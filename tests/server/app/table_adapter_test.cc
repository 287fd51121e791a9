// Table adapters end to end: frames written to a pseudo-terminal (openpty)
// or sent as loopback UDP datagrams, read by the serial / UDP source, fed by
// RunFeed through the real TCP ingest listener into a stored run; the run
// then holds exactly the good frames, and bad frames were counted, never
// sent.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <pty.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "client/feed.h"
#include "client/table_source.h"
#include "metrics/metrics.h"
#include "storage/store.h"
#include "support/frame_format.h"
#include "support/loopback_ingest.h"
#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

using test_support::Fmt;

using namespace std::chrono_literals;
using servodrift::test_support::TempDir;

constexpr double kT0 = 1.7e9;
constexpr double kDt = 0.1;
constexpr int kFrames = 300;
constexpr auto kWaitLimit = 20s;
// The frames' decimals read back and converted: a few ulps of a degree.
constexpr double kAngleTolDeg = 1e-12;

std::string Nmea(const std::string& body) {
  char cs[4];
  std::snprintf(cs, sizeof cs, "%02X", FrameXor8(body));
  return "$" + body + "*" + cs;
}

// Counts acks as the feed reports them (the feed's own thread).
class AckWatcher : public FeedObserver {
 public:
  void OnProgress(const FeedSummary& s, double) override { acked_ = s.acked; }
  std::int64_t acked() const { return acked_; }

 private:
  std::atomic<std::int64_t> acked_{0};
};

class TableAdapterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    StoreOptions so;
    so.max_block_samples = 256;
    auto store = Store::Open(dir_.file("lab.db"), so);
    ASSERT_TRUE(store.ok()) << store.error().message;
    ASSERT_TRUE((*store)->CreateTable("T1", 45.0).ok());
    RunSpec spec;
    spec.gyro_serial = "G1";
    spec.table_name = "T1";
    auto run = (*store)->CreateRun(spec);
    ASSERT_TRUE(run.ok());
    run_ = run->id;
    token_ = run->ingest_token;
    ingest_.Start(std::move(store).value(), &metrics_);
  }

  void TearDown() override { ingest_.Stop(); }

  // Runs the feed on `source` in a thread; `produce` writes the frames;
  // stops once `want` samples are acked (or kWaitLimit) and returns the
  // summary.
  template <typename Produce>
  FeedSummary FeedWhile(LineSource& source, std::int64_t want, Produce produce) {
    FeedOptions o;
    o.host = "127.0.0.1";
    o.port = ingest_.port();
    o.connect_timeout = 10s;
    o.progress_interval = 5ms;
    o.drain_timeout = 5s;
    o.hello.run = run_;
    o.hello.token = token_;
    std::atomic<bool> stop{false};
    o.stop = &stop;
    AckWatcher watcher;
    FeedSummary s;
    std::thread feed([&] { s = RunFeed(o, source, &watcher); });
    produce();
    const auto deadline = std::chrono::steady_clock::now() + kWaitLimit;
    while (watcher.acked() < want && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(5ms);
    }
    stop = true;
    feed.join();
    return s;
  }

  // The stored samples of the run, in key order.
  std::vector<Sample> Stored() {
    std::vector<Sample> out;
    ingest_.writer().WithStore([&](Store& s) {
      auto n = s.reader().ReadSamples(run_, {}, [&](std::span<const Sample> b) {
        out.insert(out.end(), b.begin(), b.end());
        return true;
      });
      EXPECT_TRUE(n.ok());
    });
    return out;
  }

  void ExpectStoredAreTheFrames() {
    const std::vector<Sample> stored = Stored();
    ASSERT_EQ(stored.size(), static_cast<std::size_t>(kFrames));
    for (int i = 0; i < kFrames; ++i) {
      const Sample& s = stored[static_cast<std::size_t>(i)];
      ASSERT_EQ(std::llround(s.t_s * 1e6), std::llround((kT0 + i * kDt) * 1e6)) << i;
      EXPECT_NEAR(s.theta_x_deg, 0.001 * (i % 500), kAngleTolDeg) << i;
      EXPECT_NEAR(s.theta_y_deg, -0.001 * (i % 300), kAngleTolDeg) << i;
    }
  }

  TempDir dir_{"servodrift_table_adapter_"};
  Metrics metrics_;
  test_support::LoopbackIngest ingest_;
  std::int64_t run_ = 0;
  std::string token_;
};

TEST_F(TableAdapterTest, SerialFramesOnAPtyAreStoredAndBadOnesCounted) {
  int master = -1, slave = -1;
  if (::openpty(&master, &slave, nullptr, nullptr, nullptr) != 0) {
    GTEST_SKIP() << "no pseudo-terminals on this system";
  }
  SerialOptions so;
  so.device = ::ttyname(slave);
  so.baud = 115200;
  auto f = ParseFrameFormat(Fmt("columns=_,t,x,y|checksum=nmea|tag=$ANG"));
  ASSERT_TRUE(f.ok());
  auto source = SerialLineSource::Open(so, *f);
  ASSERT_TRUE(source.ok()) << source.error().message;
  ::close(slave);
  const FeedSummary s = FeedWhile(**source, kFrames, [&] {
    std::string all;
    for (int i = 0; i < kFrames; ++i) {
      // y in degrees here: the frame carries -0.001 × (i % 300).
      char b[96];
      std::snprintf(b, sizeof b, "ANG,%.6f,%.6f,%.6f", kT0 + i * kDt, 0.001 * (i % 500),
                    -0.001 * (i % 300));
      all += Nmea(b) + "\r\n";
      if (i % 50 == 0) all += "$ANG,1700000000,1,2*00\r\n";  // bad checksum: 6
      if (i % 100 == 0) all += Nmea("STS,OK") + "\r\n";      // another sentence: 3
    }
    // Written in odd-sized pieces, so lines span reads.
    for (std::size_t off = 0; off < all.size(); off += 777) {
      const std::string piece = all.substr(off, 777);
      ASSERT_EQ(::write(master, piece.data(), piece.size()), static_cast<ssize_t>(piece.size()));
    }
  });
  ::close(master);
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_TRUE(s.stopped);
  EXPECT_EQ(s.sent, kFrames);
  EXPECT_EQ(s.acked, kFrames);
  EXPECT_EQ(s.rejected_local, 6);
  EXPECT_EQ(s.rejected_server, 0);
  EXPECT_EQ(s.unsettled, 0);
  const FrameStats& st = (*source)->frame_stats();
  EXPECT_EQ(st.frames, kFrames);
  EXPECT_EQ(st.faults[static_cast<std::size_t>(FrameFault::kChecksum)], 6);
  EXPECT_EQ(st.faults[static_cast<std::size_t>(FrameFault::kOtherTag)], 3);
  EXPECT_NE(FormatFeedSummary(s).find("frames 300, bad 6 (checksum 6), other sentences 3"),
            std::string::npos)
      << FormatFeedSummary(s);
  ExpectStoredAreTheFrames();
}

TEST_F(TableAdapterTest, UdpDatagramsAreStoredWithArcsecondsConverted) {
  UdpOptions uo;
  uo.host = "127.0.0.1";
  auto f = ParseFrameFormat(
      Fmt("columns=_,t,x,y|delim=space|angle_unit=arcsec|time_unit=ms|checksum=crc16"));
  ASSERT_TRUE(f.ok());
  auto source = UdpLineSource::Open(uo, *f);
  ASSERT_TRUE(source.ok()) << source.error().message;
  const int tx = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  to.sin_port = htons((*source)->bound_port());
  const auto send = [&](const std::string& d) {
    ASSERT_EQ(
        ::sendto(tx, d.data(), d.size(), 0, reinterpret_cast<const sockaddr*>(&to), sizeof to),
        static_cast<ssize_t>(d.size()));
  };
  const auto frame = [](int i) {
    char b[96];
    std::snprintf(b, sizeof b, "A %lld %.6f %.6f", std::llround((kT0 + i * kDt) * 1e3),
                  3.6 * (i % 500), -3.6 * (i % 300));
    char cs[8];
    std::snprintf(cs, sizeof cs, "%04X", FrameCrc16Ccitt(b));
    return std::string(b) + "*" + cs;
  };
  const FeedSummary s = FeedWhile(**source, kFrames, [&] {
    // Ten frames a datagram, the datagrams sent in reverse pairs (reordered),
    // every tenth datagram twice (duplicated), a pause now and then so the
    // socket buffer never overflows.
    std::vector<std::string> datagrams;
    for (int i = 0; i < kFrames; i += 10) {
      std::string d;
      for (int j = i; j < i + 10; ++j) d += frame(j) + "\n";
      datagrams.push_back(d);
    }
    for (std::size_t k = 0; k + 1 < datagrams.size(); k += 2) {
      send(datagrams[k + 1]);
      send(datagrams[k]);
      if (k % 10 == 0) send(datagrams[k]);
      if (k % 6 == 0) std::this_thread::sleep_for(1ms);
    }
    send("A 1 2 3*0000\n");  // bad crc
  });
  ::close(tx);
  EXPECT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(s.acked, s.sent);
  EXPECT_EQ(s.unsettled, 0);
  EXPECT_EQ(s.rejected_local, 1);
  const FrameStats& st = (*source)->frame_stats();
  EXPECT_EQ(st.dropped, 0);
  EXPECT_EQ(st.datagrams, 30 + 3 + 1);
  EXPECT_EQ(st.duplicates, 3 * 10);
  EXPECT_EQ(st.out_of_order, 15 * 10);  // every second datagram's frames are older
  EXPECT_EQ(s.sent, kFrames + 30);      // duplicates are sent; the service keeps one
  ExpectStoredAreTheFrames();
}

}  // namespace
}  // namespace servodrift::server
