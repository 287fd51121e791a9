// Table adapters (see client/table_source.h).
#include "client/table_source.h"

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstring>
#include <utility>

namespace servodrift::server {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

constexpr std::size_t kStreamChunk = 4096;
constexpr std::size_t kDatagramMax = 65536;
constexpr std::size_t kRecentKeys = 4096;
// Datagrams read per TryNext at most, when they hold no frame (blank).
constexpr int kDatagramsPerCall = 64;

double WallNowS() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::int64_t KeyUs(double t_s) { return std::llround(t_s * 1e6); }

// Shortest round-trip decimal.
void AppendNumber(std::string& out, double v) {
  char buf[64];
  auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}

core::Error IoError(std::string message) {
  return core::Error{core::ErrorCode::kIo, std::move(message)};
}

}  // namespace

// ------------------------------------------------------ FrameLineSource ---

FrameLineSource::FrameLineSource(FrameFormat format, std::string name)
    : format_(std::move(format)), name_(std::move(name)) {}

std::vector<std::string> FrameLineSource::TakeNotices() { return std::exchange(notices_, {}); }

void FrameLineSource::Append(const char* data, std::size_t n, double receive_time_s) {
  std::size_t i = 0;
  while (i < n) {
    const char* nl = static_cast<const char*>(std::memchr(data + i, '\n', n - i));
    const std::size_t end = nl != nullptr ? static_cast<std::size_t>(nl - data) : n;
    if (!discarding_) {
      const std::size_t room = format_.max_line_bytes + 1 - partial_.size();  // + a CR
      const std::size_t take = end - i;
      if (take > room) {
        // Report the over-long line once; drop the rest up to its LF.
        ++line_no_;
        ++stats_.lines;
        ++stats_.faults[static_cast<std::size_t>(FrameFault::kTooLong)];
        SourceItem bad;
        bad.kind = SourceItem::Kind::kBad;
        bad.line = line_no_;
        bad.error = "frame longer than " + std::to_string(format_.max_line_bytes) +
                    " bytes (--frame-max-bytes); dropped up to its newline";
        ready_.push_back(std::move(bad));
        partial_.clear();
        discarding_ = true;
      } else {
        partial_.append(data + i, take);
      }
    }
    if (nl == nullptr) break;
    if (discarding_) {
      discarding_ = false;
    } else {
      TakeLine(partial_, receive_time_s);
      partial_.clear();
    }
    i = end + 1;
  }
}

void FrameLineSource::EndLine(double receive_time_s) {
  if (discarding_) {
    discarding_ = false;
  } else if (!partial_.empty()) {
    TakeLine(partial_, receive_time_s);
  }
  partial_.clear();
}

bool FrameLineSource::DropPartial() {
  const bool had = !partial_.empty();
  partial_.clear();
  discarding_ = false;
  return had;
}

bool FrameLineSource::Pop(SourceItem& out) {
  if (ready_.empty()) return false;
  out = std::move(ready_.front());
  ready_.pop_front();
  return true;
}

void FrameLineSource::TakeLine(std::string_view line, double receive_time_s) {
  ++line_no_;
  if (line.find_first_not_of(" \t\r") == std::string_view::npos) return;
  ++stats_.lines;
  double stamp = receive_time_s;
  if (format_.time_source == FrameTimeSource::kWall) {
    std::int64_t us = KeyUs(receive_time_s);
    if (us <= last_wall_us_) us = last_wall_us_ + 1;
    stamp = static_cast<double>(us) * 1e-6;
  }
  FrameOutcome o = ParseFrame(line, format_, stamp);
  if (!o.ok()) {
    ++stats_.faults[static_cast<std::size_t>(o.fault)];
    if (o.fault == FrameFault::kOtherTag) return;
    SourceItem bad;
    bad.kind = SourceItem::Kind::kBad;
    bad.line = line_no_;
    bad.error = std::string(FrameFaultName(o.fault)) + ": " + o.message;
    ready_.push_back(std::move(bad));
    return;
  }
  ++stats_.frames;
  const std::int64_t key = KeyUs(o.sample.t_s);
  if (format_.time_source == FrameTimeSource::kWall) last_wall_us_ = key;
  if (recent_set_.count(key) > 0) {
    ++stats_.duplicates;
  } else {
    if (key < newest_us_) ++stats_.out_of_order;
    recent_.push_back(key);
    recent_set_.insert(key);
    if (recent_.size() > kRecentKeys) {
      recent_set_.erase(recent_.front());
      recent_.pop_front();
    }
  }
  newest_us_ = std::max(newest_us_, key);
  SourceItem item;
  item.kind = SourceItem::Kind::kSample;
  item.line = line_no_;
  item.t_s = o.sample.t_s;
  AppendNumber(item.wire, o.sample.t_s);
  item.wire += ',';
  AppendNumber(item.wire, o.sample.theta_x_deg);
  item.wire += ',';
  AppendNumber(item.wire, o.sample.theta_y_deg);
  ready_.push_back(std::move(item));
}

// ------------------------------------------------------ FileFrameSource ---

FileFrameSource::FileFrameSource(int fd, bool owned, std::string name, FrameFormat format)
    : FrameLineSource(std::move(format), std::move(name)), fd_(fd), owned_(owned) {}

FileFrameSource::~FileFrameSource() {
  if (owned_ && fd_ >= 0) ::close(fd_);
}

core::Result<std::unique_ptr<FileFrameSource>> FileFrameSource::Open(const std::string& path,
                                                                     FrameFormat format) {
  if (path == "-") {
    return std::make_unique<FileFrameSource>(STDIN_FILENO, false, "<stdin>", std::move(format));
  }
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return IoError("cannot open '" + path + "': " + std::strerror(errno));
  return std::make_unique<FileFrameSource>(fd, true, path, std::move(format));
}

core::Result<LineSource::Status> FileFrameSource::TryNext(SourceItem& out) {
  while (true) {
    if (Pop(out)) return Status::kItem;
    if (eof_) return Status::kEnd;
    pollfd p{fd_, POLLIN, 0};
    const int r = ::poll(&p, 1, 0);
    if (r < 0 && errno != EINTR) return IoError("poll " + name() + ": " + std::strerror(errno));
    if (r <= 0) return Status::kWait;
    char buf[kStreamChunk];
    const ssize_t n = ::read(fd_, buf, sizeof buf);
    if (n < 0) {
      if (errno == EINTR || errno == EAGAIN) return Status::kWait;
      return IoError("cannot read '" + name() + "': " + std::strerror(errno));
    }
    const double now = WallNowS();
    if (n == 0) {
      eof_ = true;
      EndLine(now);  // a last line without newline
      continue;
    }
    Append(buf, static_cast<std::size_t>(n), now);
  }
}

std::string FileFrameSource::stats() const { return FormatFrameStats(stats_, false, false); }

// ---------------------------------------------------------------- serial ---

core::Result<SerialFraming> ParseSerialFraming(std::string_view text) {
  const auto bad = [&] {
    return core::Error{core::ErrorCode::kUsage,
                       "--serial-format '" + std::string(text) +
                           "': expected DATA PARITY STOP, e.g. 8N1 or 7E1 (data bits 5-8, "
                           "parity N, E or O, stop bits 1 or 2)"};
  };
  if (text.size() != 3) return bad();
  SerialFraming f;
  if (text[0] < '5' || text[0] > '8') return bad();
  f.data_bits = text[0] - '0';
  const char p = static_cast<char>(text[1] & ~0x20);  // upper case
  if (p != 'N' && p != 'E' && p != 'O') return bad();
  f.parity = p;
  if (text[2] != '1' && text[2] != '2') return bad();
  f.stop_bits = text[2] - '0';
  return f;
}

namespace {

struct BaudEntry {
  long baud;
  speed_t constant;
};

constexpr BaudEntry kBauds[] = {
    {50, B50},           {75, B75},           {110, B110},         {134, B134},
    {150, B150},         {200, B200},         {300, B300},         {600, B600},
    {1200, B1200},       {1800, B1800},       {2400, B2400},       {4800, B4800},
    {9600, B9600},       {19200, B19200},     {38400, B38400},     {57600, B57600},
    {115200, B115200},   {230400, B230400},   {460800, B460800},   {500000, B500000},
    {576000, B576000},   {921600, B921600},   {1000000, B1000000}, {1152000, B1152000},
    {1500000, B1500000}, {2000000, B2000000}, {2500000, B2500000}, {3000000, B3000000},
    {3500000, B3500000}, {4000000, B4000000},
};

}  // namespace

core::Result<speed_t> BaudConstant(long baud) {
  std::string valid;
  for (const BaudEntry& e : kBauds) {
    if (e.baud == baud) return e.constant;
    if (!valid.empty()) valid += ", ";
    valid += std::to_string(e.baud);
  }
  return core::Error{core::ErrorCode::kUsage,
                     "--baud " + std::to_string(baud) + " is not a standard rate; valid: " + valid};
}

core::Result<int> OpenSerialDevice(const SerialOptions& o) {
  auto speed = BaudConstant(o.baud);
  if (!speed) return speed.error();
  const int fd = ::open(o.device.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) return IoError("cannot open '" + o.device + "': " + std::strerror(errno));
  termios tio{};
  if (::tcgetattr(fd, &tio) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    return IoError("'" + o.device + "' is not a serial device (tcgetattr: " + why + ")");
  }
  ::cfmakeraw(&tio);
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cflag &= ~static_cast<tcflag_t>(CSIZE | PARENB | PARODD | CSTOPB | CRTSCTS);
  switch (o.framing.data_bits) {
    case 5:
      tio.c_cflag |= CS5;
      break;
    case 6:
      tio.c_cflag |= CS6;
      break;
    case 7:
      tio.c_cflag |= CS7;
      break;
    default:
      tio.c_cflag |= CS8;
      break;
  }
  if (o.framing.parity != 'N') {
    tio.c_cflag |= PARENB;
    if (o.framing.parity == 'O') tio.c_cflag |= PARODD;
    tio.c_iflag |= INPCK;  // check parity; a bad byte reads as NUL (IGNPAR off, PARMRK off)
  }
  if (o.framing.stop_bits == 2) tio.c_cflag |= CSTOPB;
  if (o.rtscts) tio.c_cflag |= CRTSCTS;
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  ::cfsetispeed(&tio, *speed);
  ::cfsetospeed(&tio, *speed);
  if (::tcsetattr(fd, TCSANOW, &tio) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    return IoError("cannot configure '" + o.device + "' (tcsetattr: " + why + ")");
  }
  return fd;
}

SerialLineSource::SerialLineSource(SerialOptions options, FrameFormat format, int fd)
    : FrameLineSource(std::move(format), options.device),
      options_(std::move(options)),
      fd_(fd),
      backoff_(options_.reopen_initial) {}

SerialLineSource::~SerialLineSource() {
  if (fd_ >= 0) ::close(fd_);
}

core::Result<std::unique_ptr<SerialLineSource>> SerialLineSource::Open(SerialOptions options,
                                                                       FrameFormat format) {
  auto fd = OpenSerialDevice(options);
  if (!fd) return fd.error();
  return std::unique_ptr<SerialLineSource>(
      new SerialLineSource(std::move(options), std::move(format), *fd));
}

void SerialLineSource::Lost(const std::string& why) {
  ::close(fd_);
  fd_ = -1;
  const bool partial = DropPartial();
  backoff_ = options_.reopen_initial;
  reopen_at_ = Clock::now() + backoff_;
  last_open_error_.clear();
  Notice("serial device " + options_.device + " lost (" + why + ")" +
         (partial ? "; a partial frame was dropped" : "") + "; reopening with backoff");
}

std::chrono::milliseconds SerialLineSource::retry_after() const {
  if (fd_ >= 0) return milliseconds(100);
  const auto left = std::chrono::duration_cast<milliseconds>(reopen_at_ - Clock::now());
  return std::max(milliseconds(1), left);
}

core::Result<LineSource::Status> SerialLineSource::TryNext(SourceItem& out) {
  if (Pop(out)) return Status::kItem;
  if (fd_ < 0) {
    if (Clock::now() < reopen_at_) return Status::kWait;
    auto fd = OpenSerialDevice(options_);
    if (!fd) {
      if (fd.error().message != last_open_error_) {
        last_open_error_ = fd.error().message;
        Notice("serial device " + options_.device + " not back yet: " + last_open_error_);
      }
      backoff_ = std::min(backoff_ * 2, options_.reopen_max);
      reopen_at_ = Clock::now() + backoff_;
      return Status::kWait;
    }
    fd_ = *fd;
    ++stats_.reopens;
    Notice("serial device " + options_.device + " reopened");
  }
  char buf[kStreamChunk];
  const ssize_t n = ::read(fd_, buf, sizeof buf);
  if (n < 0) {
    if (errno == EAGAIN || errno == EINTR) return Status::kWait;
    Lost(std::strerror(errno));
    return Status::kWait;
  }
  if (n == 0) {
    // Non-blocking raw mode: 0 with poll() reporting input is a hangup.
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, 0) > 0 && (p.revents & (POLLHUP | POLLERR | POLLNVAL)) != 0) {
      Lost("hangup");
    }
    return Status::kWait;
  }
  Append(buf, static_cast<std::size_t>(n), WallNowS());
  return Pop(out) ? Status::kItem : Status::kWait;
}

std::string SerialLineSource::stats() const { return FormatFrameStats(stats_, false, true); }

// ------------------------------------------------------------------- UDP ---

UdpLineSource::UdpLineSource(int fd, std::uint16_t port, std::string name, FrameFormat format)
    : FrameLineSource(std::move(format), std::move(name)),
      fd_(fd),
      port_(port),
      buf_(kDatagramMax) {}

UdpLineSource::~UdpLineSource() {
  if (fd_ >= 0) ::close(fd_);
}

core::Result<std::unique_ptr<UdpLineSource>> UdpLineSource::Open(const UdpOptions& o,
                                                                 FrameFormat format) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_DGRAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* res = nullptr;
  const std::string service = std::to_string(o.port);
  const std::string label =
      (o.host.find(':') != std::string::npos ? "[" + o.host + "]" : o.host) + ":" + service;
  const int gai = ::getaddrinfo(o.host.c_str(), service.c_str(), &hints, &res);
  if (gai != 0) return IoError("cannot resolve '" + o.host + "': " + gai_strerror(gai));
  std::string last = "no address";
  for (addrinfo* ai = res; ai != nullptr; ai = ai->ai_next) {
    const int fd =
        ::socket(ai->ai_family, ai->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, ai->ai_protocol);
    if (fd < 0) {
      last = std::string("socket: ") + std::strerror(errno);
      continue;
    }
    const int one = 1;
    ::setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one);
    ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &o.receive_buffer, sizeof o.receive_buffer);
    if (::bind(fd, ai->ai_addr, ai->ai_addrlen) != 0) {
      last = std::string("bind: ") + std::strerror(errno);
      ::close(fd);
      continue;
    }
    sockaddr_storage ss{};
    socklen_t len = sizeof ss;
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&ss), &len);
    const std::uint16_t port = ss.ss_family == AF_INET6
                                   ? ntohs(reinterpret_cast<sockaddr_in6*>(&ss)->sin6_port)
                                   : ntohs(reinterpret_cast<sockaddr_in*>(&ss)->sin_port);
    ::freeaddrinfo(res);
    return std::unique_ptr<UdpLineSource>(
        new UdpLineSource(fd, port, "udp:" + label, std::move(format)));
  }
  ::freeaddrinfo(res);
  return IoError("cannot bind UDP " + label + ": " + last);
}

core::Result<LineSource::Status> UdpLineSource::TryNext(SourceItem& out) {
  for (int i = 0; i < kDatagramsPerCall; ++i) {
    if (Pop(out)) return Status::kItem;
    iovec iov{buf_.data(), buf_.size()};
    alignas(cmsghdr) char control[CMSG_SPACE(sizeof(std::uint32_t))];
    msghdr msg{};
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control;
    msg.msg_controllen = sizeof control;
    const ssize_t n = ::recvmsg(fd_, &msg, MSG_DONTWAIT);
    if (n < 0) {
      if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) return Status::kWait;
      // An ICMP error queued on the socket (e.g. ECONNREFUSED) is not fatal.
      if (errno == ECONNREFUSED || errno == EHOSTUNREACH || errno == ENETUNREACH) continue;
      return IoError("UDP receive on " + name() + ": " + std::strerror(errno));
    }
    for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
      if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
        std::uint32_t drops = 0;
        std::memcpy(&drops, CMSG_DATA(c), sizeof drops);
        // A running count (wraps at 2^32): add what is new.
        stats_.dropped += static_cast<std::uint32_t>(drops - kernel_drops_);
        kernel_drops_ = drops;
      }
    }
    ++stats_.datagrams;
    const double now = WallNowS();
    Append(buf_.data(), static_cast<std::size_t>(n), now);
    EndLine(now);
  }
  return Pop(out) ? Status::kItem : Status::kWait;
}

std::string UdpLineSource::stats() const { return FormatFrameStats(stats_, true, false); }

}  // namespace servodrift::server
