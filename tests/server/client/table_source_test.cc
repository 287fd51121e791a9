// Table adapters (client/table_source.h) without a server: a serial source on
// a pseudo-terminal pair (openpty), fed in pieces, lost and reopened; a UDP
// source on loopback (lines per datagram, duplicates, reordering, the
// kernel's drops counted); frames from a file; the serial option parsers.
#include "client/table_source.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <pty.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "support/frame_format.h"
#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

using test_support::Fmt;

using std::chrono::milliseconds;
using test_support::TempDir;

constexpr auto kWaitLimit = std::chrono::seconds(10);  // a hung test fails instead

// Calls TryNext (waiting on the source as RunFeed does) until `done()` holds,
// the source ends or kWaitLimit passes; items and notices are appended.
template <typename Done>
void Pump(LineSource& source, std::vector<SourceItem>& items, std::vector<std::string>& notices,
          Done done) {
  const auto deadline = std::chrono::steady_clock::now() + kWaitLimit;
  while (!done() && std::chrono::steady_clock::now() < deadline) {
    SourceItem item;
    auto r = source.TryNext(item);
    for (auto& s : source.TakeNotices()) notices.push_back(s);
    if (!r.ok()) {
      ADD_FAILURE() << r.error().message;
      return;
    }
    if (*r == LineSource::Status::kEnd) return;
    if (*r == LineSource::Status::kItem) {
      items.push_back(std::move(item));
      continue;
    }
    pollfd p{source.wait_fd(), POLLIN, 0};
    const bool fd = source.wait_fd() >= 0;
    ::poll(fd ? &p : nullptr, fd ? 1 : 0, static_cast<int>(source.retry_after().count()));
  }
}

// Reads until `n` items arrived (or the source ends, or kWaitLimit).
std::vector<SourceItem> ReadItems(LineSource& source, std::size_t n) {
  std::vector<SourceItem> items;
  std::vector<std::string> notices;
  Pump(source, items, notices, [&] { return items.size() >= n; });
  return items;
}

// Reads what is there now: TryNext until it waits (after up to 1 s for the
// source to become readable).
std::vector<SourceItem> ReadNow(LineSource& source) {
  pollfd p{source.wait_fd(), POLLIN, 0};
  ::poll(&p, 1, 1000);
  std::vector<SourceItem> items;
  SourceItem item;
  while (true) {
    auto r = source.TryNext(item);
    if (!r.ok() || *r != LineSource::Status::kItem) break;
    items.push_back(item);
  }
  return items;
}

bool Contains(const std::vector<std::string>& v, const char* what) {
  for (const std::string& s : v)
    if (s.find(what) != std::string::npos) return true;
  return false;
}

void WriteAll(int fd, const std::string& s) {
  std::size_t off = 0;
  while (off < s.size()) {
    const ssize_t n = ::write(fd, s.data() + off, s.size() - off);
    ASSERT_GT(n, 0);
    off += static_cast<std::size_t>(n);
  }
}

std::string Nmea(const std::string& body) {
  char cs[4];
  std::snprintf(cs, sizeof cs, "%02X", FrameXor8(body));
  return "$" + body + "*" + cs;
}

FrameFormat NmeaFormat() {
  auto f = ParseFrameFormat(Fmt("columns=_,t,x,y|checksum=nmea|tag=$ANG"));
  EXPECT_TRUE(f.ok());
  return *f;
}

// A pty pair; the slave's path is what the source opens.
struct Pty {
  int master = -1, slave = -1;
  std::string path;
  bool Open() {
    if (::openpty(&master, &slave, nullptr, nullptr, nullptr) != 0) return false;
    path = ::ttyname(slave);
    return true;
  }
  ~Pty() {
    if (master >= 0) ::close(master);
    if (slave >= 0) ::close(slave);
  }
};

TEST(SerialOptions, FramingAndBaud) {
  auto f = ParseSerialFraming("7e2");
  ASSERT_TRUE(f.ok());
  EXPECT_EQ(f->data_bits, 7);
  EXPECT_EQ(f->parity, 'E');
  EXPECT_EQ(f->stop_bits, 2);
  EXPECT_FALSE(ParseSerialFraming("9N1").ok());
  EXPECT_FALSE(ParseSerialFraming("8X1").ok());
  EXPECT_FALSE(ParseSerialFraming("8N3").ok());
  EXPECT_FALSE(ParseSerialFraming("8N1x").ok());
  ASSERT_TRUE(BaudConstant(115200).ok());
  EXPECT_EQ(*BaudConstant(115200), static_cast<speed_t>(B115200));
  auto bad = BaudConstant(12345);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("valid: 50, 75"), std::string::npos);
  EXPECT_NE(bad.error().message.find("115200"), std::string::npos);
}

TEST(SerialLineSource, NotASerialDeviceOrMissing) {
  TempDir dir("servodrift_serial_");
  std::ofstream(dir.file("plain")) << "x\n";
  SerialOptions o;
  o.device = dir.file("plain");
  auto s = SerialLineSource::Open(o, NmeaFormat());
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("not a serial device"), std::string::npos);
  o.device = dir.file("absent");
  s = SerialLineSource::Open(o, NmeaFormat());
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("No such file"), std::string::npos);
}

TEST(SerialLineSource, PartialReadsCrLfBadFramesAndReopen) {
  Pty pty;
  if (!pty.Open()) GTEST_SKIP() << "no pseudo-terminals on this system";
  TempDir dir("servodrift_serial_");
  // The source opens a symlink, as udev's /dev/serial/by-id/ names are.
  const std::string link = dir.file("table");
  std::filesystem::create_symlink(pty.path, link);
  SerialOptions o;
  o.device = link;
  o.baud = 115200;
  o.reopen_initial = milliseconds(5);
  o.reopen_max = milliseconds(20);
  auto opened = SerialLineSource::Open(o, NmeaFormat());
  ASSERT_TRUE(opened.ok()) << opened.error().message;
  SerialLineSource& src = **opened;
  ::close(pty.slave);
  pty.slave = -1;

  const std::string f1 = Nmea("ANG,1700000000.1,1.5,-2.5");
  const std::string f2 = Nmea("ANG,1700000000.2,1.6,-2.6");
  // A frame split over writes, CR LF, a bad checksum, another sentence, a
  // wrong field count.
  WriteAll(pty.master, f1.substr(0, 7));
  EXPECT_TRUE(ReadNow(src).empty());  // read, but no line complete yet
  WriteAll(pty.master, f1.substr(7) + "\r\n" + "$ANG,1700000000.3,1,2*00\r\n" + Nmea("STS,OK,1,2") +
                           "\n" + Nmea("ANG,1,2") + "\n" + f2 + "\n");
  std::vector<SourceItem> items = ReadItems(src, 4);
  ASSERT_EQ(items.size(), 4u);
  EXPECT_EQ(items[0].kind, SourceItem::Kind::kSample);
  EXPECT_EQ(items[0].wire, "1700000000.1,1.5,-2.5");
  EXPECT_EQ(items[0].line, 1);
  EXPECT_EQ(items[1].kind, SourceItem::Kind::kBad);
  EXPECT_NE(items[1].error.find("checksum"), std::string::npos);
  EXPECT_EQ(items[1].line, 2);
  EXPECT_EQ(items[2].kind, SourceItem::Kind::kBad);
  EXPECT_NE(items[2].error.find("field_count"), std::string::npos);
  EXPECT_EQ(items[3].wire, "1700000000.2,1.6,-2.6");
  EXPECT_EQ(items[3].line, 5);
  EXPECT_EQ(src.frame_stats().frames, 2);
  EXPECT_EQ(src.frame_stats().faults[static_cast<std::size_t>(FrameFault::kChecksum)], 1);
  EXPECT_EQ(src.frame_stats().faults[static_cast<std::size_t>(FrameFault::kOtherTag)], 1);
  EXPECT_EQ(src.frame_stats().bad(), 2);

  // Unplugged: the other side closes with a partial frame pending; a new
  // device appears under the same name later.
  WriteAll(pty.master, "$ANG,17000");
  EXPECT_TRUE(ReadNow(src).empty());  // takes the partial bytes
  // The name goes first (as udev removes it), so that a pty another test
  // opens meanwhile under the same number is never opened here.
  std::filesystem::remove(link);
  ::close(pty.master);
  pty.master = -1;
  std::vector<std::string> notices;
  items.clear();
  Pump(src, items, notices, [&] { return Contains(notices, "not back yet"); });
  EXPECT_TRUE(items.empty());
  ASSERT_TRUE(Contains(notices, "lost")) << (notices.empty() ? "" : notices[0]);
  EXPECT_TRUE(Contains(notices, "partial frame was dropped")) << notices[0];

  Pty again;
  ASSERT_TRUE(again.Open());
  std::filesystem::create_symlink(again.path, link);
  Pump(src, items, notices, [&] { return Contains(notices, "reopened"); });
  ASSERT_TRUE(Contains(notices, "reopened"));
  WriteAll(again.master, Nmea("ANG,1700000000.3,1.7,-2.7") + "\n");
  Pump(src, items, notices, [&] { return !items.empty(); });
  ASSERT_EQ(items.size(), 1u);
  EXPECT_EQ(items[0].wire, "1700000000.3,1.7,-2.7");
  EXPECT_EQ(src.frame_stats().reopens, 1);
  EXPECT_NE(src.stats().find("reopens 1"), std::string::npos) << src.stats();
}

TEST(SerialLineSource, OverLongLineIsBoundedAndReportedOnce) {
  Pty pty;
  if (!pty.Open()) GTEST_SKIP() << "no pseudo-terminals on this system";
  SerialOptions o;
  o.device = pty.path;
  auto f = ParseFrameFormat(Fmt("max_line_bytes=64"));
  ASSERT_TRUE(f.ok());
  auto opened = SerialLineSource::Open(o, *f);
  ASSERT_TRUE(opened.ok()) << opened.error().message;
  // 20 KiB without a newline (several reads), then a good frame.
  // (Written on a thread: more than the pty's buffer holds.)
  std::thread writer([&] { WriteAll(pty.master, std::string(20000, '7') + "\n1700000000,1,2\n"); });
  std::vector<SourceItem> items = ReadItems(**opened, 2);
  writer.join();
  ASSERT_EQ(items.size(), 2u);
  EXPECT_EQ(items[0].kind, SourceItem::Kind::kBad);
  EXPECT_NE(items[0].error.find("frame longer than 64 bytes"), std::string::npos);
  EXPECT_EQ(items[1].kind, SourceItem::Kind::kSample);
  EXPECT_EQ(items[1].wire, "1.7e+09,1,2");  // shortest round trip
  EXPECT_EQ(items[1].line, 2);
}

class UdpSender {
 public:
  explicit UdpSender(std::uint16_t port) : fd_(::socket(AF_INET, SOCK_DGRAM, 0)) {
    to_.sin_family = AF_INET;
    to_.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    to_.sin_port = htons(port);
  }
  ~UdpSender() { ::close(fd_); }
  void Send(const std::string& d) {
    ASSERT_EQ(
        ::sendto(fd_, d.data(), d.size(), 0, reinterpret_cast<const sockaddr*>(&to_), sizeof to_),
        static_cast<ssize_t>(d.size()));
  }

 private:
  int fd_;
  sockaddr_in to_{};
};

TEST(UdpLineSource, LinesPerDatagramReorderAndDuplicates) {
  UdpOptions o;
  o.host = "127.0.0.1";
  auto opened = UdpLineSource::Open(o, *ParseFrameFormat({}));
  ASSERT_TRUE(opened.ok()) << opened.error().message;
  UdpLineSource& src = **opened;
  ASSERT_NE(src.bound_port(), 0);
  UdpSender tx(src.bound_port());
  tx.Send("1700000000.1,1,2\n1700000000.2,1,2\n");  // two lines
  tx.Send("1700000000.4,1,2");                      // no newline: the datagram ends it
  tx.Send("1700000000.3,1,2\r\n");                  // older: reordered
  tx.Send("1700000000.4,1,2\n");                    // the same again: a duplicate
  tx.Send("1700000000.5,x,2\n");                    // bad
  tx.Send("\n");                                    // blank: nothing
  std::vector<SourceItem> items = ReadItems(src, 6);
  ASSERT_EQ(items.size(), 6u);
  EXPECT_EQ(items[2].wire, "1700000000.4,1,2");
  EXPECT_EQ(items[3].wire, "1700000000.3,1,2");
  EXPECT_EQ(items[5].kind, SourceItem::Kind::kBad);
  // The blank datagram is read after the bad one.
  ReadNow(src);
  const FrameStats& s = src.frame_stats();
  EXPECT_EQ(s.datagrams, 6);
  EXPECT_EQ(s.frames, 5);
  EXPECT_EQ(s.out_of_order, 1);
  EXPECT_EQ(s.duplicates, 1);
  EXPECT_EQ(s.faults[static_cast<std::size_t>(FrameFault::kNumber)], 1);
  EXPECT_EQ(s.dropped, 0);
  EXPECT_NE(src.stats().find("datagrams 6, dropped 0, out of order 1, duplicates 1"),
            std::string::npos)
      << src.stats();
}

TEST(UdpLineSource, KernelDropsAreCounted) {
  UdpOptions o;
  o.host = "127.0.0.1";
  o.receive_buffer = 4096;  // the kernel's minimum-ish: a few datagrams fit
  auto opened = UdpLineSource::Open(o, *ParseFrameFormat({}));
  ASSERT_TRUE(opened.ok()) << opened.error().message;
  UdpLineSource& src = **opened;
  UdpSender tx(src.bound_port());
  constexpr int kSent = 500;
  for (int i = 0; i < kSent; ++i) {
    tx.Send(std::to_string(1700000000 + i) + ",1,2\n");
  }
  std::vector<SourceItem> items = ReadNow(src);
  // The kernel reports its running drop count with the next datagram queued
  // after the drops: one more.
  tx.Send("1800000000,1,2\n");
  const std::vector<SourceItem> last = ReadNow(src);
  items.insert(items.end(), last.begin(), last.end());
  const FrameStats& s = src.frame_stats();
  EXPECT_GT(s.dropped, 0) << "the small buffer should have overflowed";
  EXPECT_LT(s.datagrams, kSent);
  EXPECT_EQ(s.datagrams + s.dropped, kSent + 1);
  EXPECT_EQ(static_cast<std::int64_t>(items.size()), s.datagrams);
}

TEST(UdpLineSource, BindErrorNamesTheAddress) {
  UdpOptions o;
  o.host = "192.0.2.1";  // TEST-NET-1: not an address of this host
  o.port = 5000;
  auto opened = UdpLineSource::Open(o, *ParseFrameFormat({}));
  ASSERT_FALSE(opened.ok());
  EXPECT_NE(opened.error().message.find("192.0.2.1:5000"), std::string::npos)
      << opened.error().message;
}

TEST(FileFrameSource, ReadsToTheEndWithWallStamps) {
  TempDir dir("servodrift_frames_");
  std::ofstream(dir.file("f.txt")) << "1 2\n3 4\n\n5 6";  // last line without newline
  auto f = ParseFrameFormat(Fmt("columns=x,y|time_source=wall"));
  ASSERT_TRUE(f.ok());
  auto opened = FileFrameSource::Open(dir.file("f.txt"), *f);
  ASSERT_TRUE(opened.ok());
  const std::vector<SourceItem> items = ReadItems(**opened, 10);
  ASSERT_EQ(items.size(), 3u);
  // Read together, stamped 1 µs apart at least: distinct, increasing keys.
  EXPECT_LT(std::llround(items[0].t_s * 1e6), std::llround(items[1].t_s * 1e6));
  EXPECT_LT(std::llround(items[1].t_s * 1e6), std::llround(items[2].t_s * 1e6));
  EXPECT_EQ(items[2].line, 4);
  EXPECT_NE(items[2].wire.find(",5,6"), std::string::npos) << items[2].wire;
  EXPECT_EQ((*opened)->frame_stats().duplicates, 0);
}

}  // namespace
}  // namespace servodrift::server
