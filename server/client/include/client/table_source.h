// Table adapters: sample sources for `servodrift feed` that read a servo
// table's frames (client/frame.h) from a serial device, UDP datagrams or a
// file, and hand them to RunFeed (client/feed.h) like any LineSource, so they
// go through the same acknowledged, resending transport.
//
// Bounded, never an unbounded queue:
//  - A source holds at most one read chunk (4 KiB serial and file; one
//    datagram, ≤ 64 KiB, UDP) of parsed frames plus one partial line of at
//    most max_line_bytes; a longer line is reported once ("frame longer
//    than N bytes") and dropped up to its newline.
//  - RunFeed reads a source only while its window of unacknowledged lines
//    has room (FeedOptions::window_lines). When the service is slower than
//    the table for longer than the window lasts: a serial device is not read,
//    so the kernel's tty buffer fills and then overflows (or, with RTS/CTS
//    flow control, the table is paused) — backpressure; UDP datagrams queue
//    in the socket's receive buffer (SO_RCVBUF, asked for 4 MiB) and past
//    that the kernel drops them, which is counted (SO_RXQ_OVFL: the kernel
//    reports its running count with the next datagram it queues after the
//    drops) and reported as "dropped".
//
// Threads: like every LineSource, called on the feed's thread only.
#pragma once

#include <termios.h>

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <memory>
#include <string>
#include <unordered_set>
#include <vector>

#include "client/feed.h"
#include "client/frame.h"
#include "core/result.h"

namespace servodrift::server {

// The lines of a byte stream (or of datagrams) as frames. Lines end at LF
// (CR LF accepted); blank lines are skipped; line numbers count every line
// (blank ones too) from 1 since the source began. Frames with a bad
// checksum, a wrong field count, a bad or non-finite number or too long are
// SourceItem::kBad (counted by FrameFault, reported, never sent); frames of
// another tag are skipped and counted. Each taken frame's time is checked
// against the newest seen and the last 4096 seen: FrameStats::out_of_order
// and duplicates (both are still sent: the service keeps out-of-order
// samples and stores an identical duplicate once).
//
// Wall-clock stamps (time_source wall) are the receive time in whole
// microseconds, made strictly increasing (+1 µs) when several frames arrive
// together, so no two frames share the service's sample key.
class FrameLineSource : public LineSource {
 public:
  explicit FrameLineSource(FrameFormat format, std::string name);

  const FrameStats& frame_stats() const { return stats_; }
  std::string name() const override { return name_; }
  std::vector<std::string> TakeNotices() override;

 protected:
  // Appends bytes received at `receive_time_s` (Unix s); complete lines
  // become items.
  void Append(const char* data, std::size_t n, double receive_time_s);
  // Ends the current line (a datagram's end): a partial line becomes an item.
  void EndLine(double receive_time_s);
  // Drops a partial line (the stream broke); true if there was one.
  bool DropPartial();
  // Moves the next item to `out`; false if there is none.
  bool Pop(SourceItem& out);
  bool has_items() const { return !ready_.empty(); }
  void Notice(std::string text) { notices_.push_back(std::move(text)); }

  FrameStats stats_;

 private:
  void TakeLine(std::string_view line, double receive_time_s);

  FrameFormat format_;
  std::string name_;
  std::string partial_;
  bool discarding_ = false;  // inside an over-long line: drop until LF
  std::int64_t line_no_ = 0;
  std::deque<SourceItem> ready_;
  std::vector<std::string> notices_;
  std::int64_t last_wall_us_ = 0;
  std::int64_t newest_us_ = INT64_MIN;
  std::deque<std::int64_t> recent_;  // the last keys taken, oldest first
  std::unordered_set<std::int64_t> recent_set_;
};

// Frames from a file or stdin ("-"): reads to the end (no follow), then
// kEnd. Error "io" when the file cannot be opened or read.
class FileFrameSource : public FrameLineSource {
 public:
  static core::Result<std::unique_ptr<FileFrameSource>> Open(const std::string& path,
                                                             FrameFormat format);
  FileFrameSource(int fd, bool owned, std::string name, FrameFormat format);
  ~FileFrameSource() override;
  FileFrameSource(const FileFrameSource&) = delete;
  FileFrameSource& operator=(const FileFrameSource&) = delete;

  core::Result<Status> TryNext(SourceItem& out) override;
  int wait_fd() const override { return fd_; }
  std::string stats() const override;

 private:
  int fd_;
  bool owned_;
  bool eof_ = false;
};

// ---- Serial

// Character framing of a serial line: data bits, parity, stop bits.
struct SerialFraming {
  int data_bits = 8;  // 5..8
  char parity = 'N';  // 'N', 'E', 'O'
  int stop_bits = 1;  // 1 or 2
};

// "8N1", "7E1", "8O2", ... (data bits 5-8, parity N/E/O either case, stop 1-2).
// Error "usage" naming the form.
core::Result<SerialFraming> ParseSerialFraming(std::string_view text);

// The termios speed constant of a standard baud rate (50 … 4000000). Error
// "usage" listing the valid rates.
core::Result<speed_t> BaudConstant(long baud);

struct SerialOptions {
  std::string device;  // e.g. /dev/ttyUSB0, /dev/serial/by-id/...
  long baud = 9600;
  SerialFraming framing;
  bool rtscts = false;  // hardware flow control
  std::chrono::milliseconds reopen_initial{100};
  std::chrono::milliseconds reopen_max{5000};
};

// Frames from a serial device in raw mode (termios: cfmakeraw, CLOCAL |
// CREAD, the framing and speed of SerialOptions, VMIN 0 / VTIME 0,
// non-blocking reads; partial reads are joined into lines). The first open
// must succeed (Open's error "io" names the device and the errno). Later,
// when the device fails (EIO, ENXIO, ENODEV, a hangup: a USB adapter
// unplugged, a pty's other side closed), the source closes it, says so in a
// notice, drops the partial line and reopens the same path with backoff
// (reopen_initial doubling to reopen_max) until it comes back — another
// notice — counting FrameStats::reopens. It never ends by itself (SIGINT
// drains the feed).
class SerialLineSource : public FrameLineSource {
 public:
  static core::Result<std::unique_ptr<SerialLineSource>> Open(SerialOptions options,
                                                              FrameFormat format);
  ~SerialLineSource() override;
  SerialLineSource(const SerialLineSource&) = delete;
  SerialLineSource& operator=(const SerialLineSource&) = delete;

  core::Result<Status> TryNext(SourceItem& out) override;
  int wait_fd() const override { return fd_; }
  std::chrono::milliseconds retry_after() const override;
  std::string stats() const override;

 private:
  SerialLineSource(SerialOptions options, FrameFormat format, int fd);
  void Lost(const std::string& why);

  SerialOptions options_;
  int fd_;
  std::chrono::milliseconds backoff_;
  std::chrono::steady_clock::time_point reopen_at_{};
  std::string last_open_error_;
};

// Opens and configures `device` (see SerialLineSource); returns the fd.
core::Result<int> OpenSerialDevice(const SerialOptions& options);

// ---- UDP

struct UdpOptions {
  std::string host;              // address to bind: 0.0.0.0, ::, 127.0.0.1, a name
  std::uint16_t port = 0;        // 0: any free port (bound_port())
  int receive_buffer = 4 << 20;  // SO_RCVBUF asked for (the kernel may cap it)
};

// Frames from UDP datagrams on a bound socket. Each datagram holds one or
// more lines; its end ends a line. Any sender is accepted (bind to the
// interface the table is on, firewall the port). Counts datagrams, the
// kernel's drops (SO_RXQ_OVFL), out-of-order and duplicate frames. Never
// ends by itself.
class UdpLineSource : public FrameLineSource {
 public:
  // Error "io" when the address does not resolve or cannot be bound.
  static core::Result<std::unique_ptr<UdpLineSource>> Open(const UdpOptions& options,
                                                           FrameFormat format);
  ~UdpLineSource() override;
  UdpLineSource(const UdpLineSource&) = delete;
  UdpLineSource& operator=(const UdpLineSource&) = delete;

  core::Result<Status> TryNext(SourceItem& out) override;
  int wait_fd() const override { return fd_; }
  std::string stats() const override;
  std::uint16_t bound_port() const { return port_; }

 private:
  UdpLineSource(int fd, std::uint16_t port, std::string name, FrameFormat format);

  int fd_;
  std::uint16_t port_;
  std::vector<char> buf_;
  std::uint32_t kernel_drops_ = 0;  // SO_RXQ_OVFL's running count
};

}  // namespace servodrift::server
