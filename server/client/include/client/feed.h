// The TCP ingest client behind `servodrift feed` and `servodrift simulate
// --live`. It speaks the line protocol of wire/ingest_protocol.h
// (read its top comment: it is the contract) and promises: killing either side
// loses nothing and doubles nothing.
//
// How (RunFeed):
//  - Every line sent but not yet settled stays in an in-memory window
//    (FeedOptions::window_lines; the source is not read while it is full).
//    An ack {"lines":K} settles every line of this connection numbered ≤ K; an
//    error line {"error","line":K} marks line K rejected (reported, counted).
//  - On a disconnect, a protocol error or an ack timeout the client reconnects
//    with exponential backoff (backoff_initial doubling to backoff_max, each
//    wait drawn uniformly from [b/2, b]), sends the hello again and, once
//    accepted, resends the whole unsettled window (the server counts
//    duplicates and stores each sample once). Connection line numbers restart
//    at 1 (the hello) on every connection; each window entry remembers its
//    number on the current connection. Keepalive blank lines are counted as
//    lines too (the server numbers every line it reads).
//  - Resume: the first hello of the process asks for the run's holes
//    ("gaps": true). When the answer lists them, a source line — anywhere in
//    the source, in any order — is skipped only if its key llround(t × 1e6)
//    µs lies in [first_t, last_t] (or [first_t, gaps_through] when the
//    listing is incomplete) and not strictly inside a listed hole; every
//    other line is sent, so a re-run on the same file fills the holes a
//    storage outage left (the server dedupes, so over-sending is safe).
//    Lines sent with a key in [first_t, last_t] are counted as fills. A
//    server that does not list holes gets today's rule: lines are skipped
//    while t ≤ its last_t, up to the first line with a newer t; from then
//    on nothing is skipped (in an unsorted source, older lines within that
//    leading run are skipped too). Either way only at start-up: later
//    reconnects within the process resend the unsettled window.
//  - A refused hello ends the feed at once (no retry: a wrong token does not
//    become right) — unless the refusal is temporary (it carries retry_ms:
//    the connection cap, storage failing, a shutdown; or, from servers that
//    predate retry_ms, says "too many connections", "internal error",
//    "server shutting down" or "storage unavailable"), which is retried like
//    a lost connection, no sooner than retry_ms. No accepted hello for
//    connect_timeout in a row (from the start or from the last disconnect)
//    ends it too.
//  - {"busy":…} from the server (it could not store what it received and
//    retries by itself) keeps every line in the window and counts as an
//    answer for ack_timeout: the feed waits, it never drops those lines.
//  - stop (e.g. set by SIGINT/SIGTERM): stop reading the source, wait up to
//    drain_timeout for the acks of what was sent, then return.
//  - TLS (FeedOptions::tls or ca_file): every connection does a TLS
//    handshake (within hello_timeout) before the hello. The server
//    certificate must chain to ca_file (or the system trust store) and name
//    `host` (DNS name, sent as SNI; or IP address). A failed verification or
//    another TLS protocol failure ends the feed at once (error "tls"), like a
//    refused hello; a reset or EOF during the handshake is retried like any
//    lost connection.
//
// Threads: RunFeed runs on the calling thread (one non-blocking socket and
// poll(); no other threads). Sources and observers are called on it only.
#pragma once

#include <sys/types.h>

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"
#include "core/series.h"
#include "wire/csv.h"  // CsvColumns
#include "wire/ingest_protocol.h"

namespace servodrift::server {

// ---------------------------------------------------------------------------
// Sources

// One line of a source, already checked locally.
struct SourceItem {
  enum class Kind {
    kSample,  // wire holds `t,theta_x,theta_y` (no newline), t_s its time
    kBad,     // the line does not parse; error says why (counted as rejected)
  };
  Kind kind = Kind::kSample;
  std::int64_t line = 0;  // 1-based line of the source (file line number)
  double t_s = 0;
  std::string wire;
  std::string error;
};

// A stream of lines. TryNext never blocks for long (at most one read()).
class LineSource {
 public:
  enum class Status {
    kItem,  // `out` is filled
    kWait,  // nothing now: retry when wait_fd() is readable or after retry_after()
    kEnd,   // exhausted (never returned while following a regular file)
  };
  virtual ~LineSource() = default;

  // Error "io" when the underlying read fails; the feed then stops.
  virtual core::Result<Status> TryNext(SourceItem& out) = 0;
  // After kWait: a descriptor to poll for readability, or -1.
  virtual int wait_fd() const { return -1; }
  // After kWait: the longest the caller should wait before retrying.
  virtual std::chrono::milliseconds retry_after() const { return std::chrono::milliseconds(200); }
  // The name in messages (`NAME:LINE: ...`): a path, "<stdin>", "simulated".
  virtual std::string name() const = 0;
  // Events worth a line on stderr since the last call (e.g. a serial device
  // lost and reopened); RunFeed passes them to FeedObserver::OnNotice after
  // each TryNext. Default: none.
  virtual std::vector<std::string> TakeNotices() { return {}; }
  // The source's own counts for the progress line and the summary (e.g. a
  // table adapter's frames and bad frames by reason), or empty. Default: empty.
  virtual std::string stats() const { return {}; }
};

// CSV lines from a descriptor. The first non-blank line is the header
// (ParseCsvHeader: t, theta_x, theta_y in any order, extra columns ignored);
// if it is not a header but parses as `t,theta_x,theta_y` data, there is no
// header. Later header lines (concatenated files) replace the columns. Data
// lines already in wire order are sent as they are; others are re-formatted
// to `t,theta_x,theta_y` (shortest round-trip decimal, so values are exact).
// Blank lines are skipped; CRLF accepted; a line over 64 KiB is a bad line.
//
// follow (regular files only, like `tail -f`): at end of file keep polling
// every follow_poll for appended data; a partial last line waits for its
// newline. Without follow, or on a pipe/terminal at end of input, a final
// line without newline is taken as is and the source ends.
class FdLineSource : public LineSource {
 public:
  // Takes ownership of `fd` when `owned`. `name` is used in messages.
  FdLineSource(int fd, bool owned, std::string name, bool follow,
               std::chrono::milliseconds follow_poll = std::chrono::milliseconds(200));
  ~FdLineSource() override;
  FdLineSource(const FdLineSource&) = delete;
  FdLineSource& operator=(const FdLineSource&) = delete;

  // Opens `path` ("-": stdin). Error "io" (strerror) when it cannot be opened.
  static core::Result<std::unique_ptr<FdLineSource>> Open(const std::string& path, bool follow);

  core::Result<Status> TryNext(SourceItem& out) override;
  int wait_fd() const override { return waiting_on_fd_ ? fd_ : -1; }
  std::chrono::milliseconds retry_after() const override;
  std::string name() const override { return name_; }

 private:
  // Classifies one complete line; false when it yields nothing (blank, header).
  bool Take(std::string_view line, SourceItem& out);

  int fd_;
  bool owned_;
  std::string name_;
  bool follow_;
  bool regular_ = false;  // a regular file (follow applies)
  std::chrono::milliseconds follow_poll_;
  std::string buf_;
  std::size_t pos_ = 0;      // start of the unconsumed bytes in buf_
  std::size_t scanned_ = 0;  // bytes from pos_ already searched for '\n'
  bool eof_ = false;         // no more input (not following)
  bool discarding_ = false;  // inside an over-long line: drop until '\n'
  bool waiting_on_fd_ = false;
  std::int64_t line_no_ = 0;
  std::optional<CsvColumns> cols_;
  bool in_wire_order_ = false;
};

// The samples of a series, one item each (line = 1-based sample index), in
// the `simulate` CSV notation (t 6 decimals, angles 9).
class SeriesLineSource : public LineSource {
 public:
  explicit SeriesLineSource(core::Series series, std::string name = "simulated");
  core::Result<Status> TryNext(SourceItem& out) override;
  std::string name() const override { return name_; }

 private:
  core::Series series_;
  std::string name_;
  std::size_t next_ = 0;
};

// ---------------------------------------------------------------------------
// The client

struct FeedOptions {
  std::string host;  // name or numeric address (getaddrinfo)
  std::uint16_t port = 0;
  Hello hello;  // run, or table + gyro; and the token

  // TLS when `tls` is true or `ca_file` is set: the server is verified
  // against the PEM CA bundle ca_file, or the system trust store when empty.
  bool tls = false;
  std::string ca_file;

  // Pacing: > 0 sends sample i no earlier than wall = start + (t_i − t_0)/speed,
  // start and t_0 taken at the first sample sent, and at most ~10 ms later
  // (the samples due are sent together, every 10 ms at most); 0 sends as fast
  // as possible. Lines sent at start-up to fill the server's holes (t ≤ its
  // last_t, see Resume above) are not paced: they go out at once.
  double speed = 0;

  std::chrono::milliseconds connect_timeout{60000};  // no accepted hello this long: give up
  std::chrono::milliseconds hello_timeout{10000};    // per attempt: wait for the hello reply
  std::chrono::milliseconds backoff_initial{100};
  std::chrono::milliseconds backoff_max{5000};
  std::chrono::milliseconds keepalive{30000};    // blank line when nothing was written this long
  std::chrono::milliseconds ack_timeout{60000};  // lines unsettled and silence this long: reconnect
  std::chrono::milliseconds drain_timeout{5000};  // after stop: wait this long for acks
  std::chrono::milliseconds progress_interval{500};
  std::size_t window_lines = 65536;  // most lines sent but unsettled
  std::size_t batch_bytes = 65536;   // most bytes queued for one write

  // Polled about every 100 ms; when it becomes true the feed drains and
  // returns. May be set from another thread or a signal handler.
  const std::atomic<bool>* stop = nullptr;
};

struct FeedSummary {
  std::int64_t sent = 0;    // distinct source samples sent (at least once)
  std::int64_t resent = 0;  // extra sends after reconnects
  std::int64_t acked = 0;   // samples the server settled as stored
  std::int64_t rejected_server = 0;
  std::int64_t rejected_local = 0;     // bad lines of the source
  std::int64_t skipped = 0;            // start-up skip: held by the server (or t ≤ its last_t)
  std::int64_t filled = 0;             // sent with t in [first_t, last_t]: into a hole
  bool gaps_known = false;             // the first hello's answer listed the run's holes
  std::int64_t unsettled = 0;          // sent but not settled when the feed ended
  std::int64_t connections = 0;        // accepted hellos
  std::int64_t reconnects = 0;         // accepted hellos after the first
  std::int64_t busy = 0;               // {"busy"} messages: storage failing on the server
  std::optional<double> last_acked_t;  // the newest t of the last ack
  std::int64_t run = 0;                // run id from the last accepted hello
  double elapsed_s = 0;
  bool stopped = false;      // ended by `stop`
  std::string source_stats;  // LineSource::stats() at the last progress call
  // Set when the feed failed: "hello_refused" (the server's reason),
  // "unreachable" (connect_timeout passed; the last failure), "io" (source),
  // "tls" (CA file unusable, certificate not verified, TLS protocol failure).
  std::optional<core::Error> error;

  std::int64_t rejected() const { return rejected_server + rejected_local; }
};

// Exit codes of `servodrift feed` and `simulate --live` (also in --help).
inline constexpr int kFeedExitOk = 0;        // every line acked, none rejected
inline constexpr int kFeedExitUsage = 1;     // usage or configuration error
inline constexpr int kFeedExitFailed = 2;    // unreachable in time, hello refused, TLS
                                             // failure, I/O error, or stopped with lines
                                             // unacked
inline constexpr int kFeedExitRejected = 3;  // finished, but lines were rejected

// 2 for an error or unsettled lines, else 3 if anything was rejected, else 0.
int FeedExitCode(const FeedSummary& s);

// Receives what happens during a feed (on the feed's thread). Defaults: nothing.
class FeedObserver {
 public:
  virtual ~FeedObserver() = default;
  // About every progress_interval; samples_per_s is the ack rate since the last call.
  virtual void OnProgress(const FeedSummary& /*so_far*/, double /*samples_per_s*/) {}
  // A line rejected by the server (`local` false) or locally.
  virtual void OnReject(const std::string& /*source*/, std::int64_t /*line*/,
                        const std::string& /*error*/, bool /*local*/) {}
  // A connection event worth a line on stderr ("connection lost: ...").
  virtual void OnNotice(const std::string& /*text*/) {}
};

// Runs the feed until the source ends and every line is settled, until
// `stop`, or until it fails (summary.error). Never throws for network or
// source failures.
FeedSummary RunFeed(const FeedOptions& options, LineSource& source,
                    FeedObserver* observer = nullptr);

// HOST:PORT for a client ("[v6]:PORT" for IPv6 literals); port 1..65535.
// Error "bad_server".
core::Result<std::pair<std::string, std::uint16_t>> ParseServerAddress(std::string_view text);

// The observer of the command line: on a terminal (isatty(stderr)) one
// updating progress line `sent N  acked M  rejected R  X samples/s  (last t
// …)` and the source's stats; rejects as `NAME:LINE: server rejected: ERROR` (or `NAME:LINE: bad
// line: ERROR`) and notices on stderr. quiet: only rejects and notices.
std::unique_ptr<FeedObserver> MakeStderrObserver(bool quiet);

// The one-line final summary printed to stderr (without newline), ending
// with "; " and the source's stats when it has any. When the
// server listed its holes and lines were skipped or filled: "skipped N held
// by the server, M sent to fill its holes"; otherwise, with lines skipped,
// "skipped N (t <= server's last_t)".
std::string FormatFeedSummary(const FeedSummary& s);

}  // namespace servodrift::server
