// The TCP ingest client (see client/feed.h).
#include "client/feed.h"

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/ssl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <deque>
#include <random>
#include <utility>
#include <vector>

#include "tls/tls.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

constexpr std::size_t kReadChunk = 65536;
constexpr std::size_t kMaxSourceLine = 65536;
constexpr milliseconds kStopPoll{100};
// Paced sending wakes at most this often and sends every sample due by then:
// one wakeup per sample would cost a core at thousands of samples a second.
constexpr milliseconds kPaceTick{10};
constexpr milliseconds kConnectAttemptMax{5000};
// The longest wait a server's retry_ms may ask for.
constexpr std::int64_t kMaxServerRetryMs = 60'000;

std::string Errno(const char* what) { return std::string(what) + ": " + std::strerror(errno); }

bool IsBlank(std::string_view line) {
  return line.find_first_not_of(" \t\r") == std::string_view::npos;
}

// Shortest round-trip decimal.
void AppendNumber(std::string& out, double v) {
  char buf[64];
  auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}

void AppendFixed(std::string& out, double v, int decimals) {
  char buf[128];
  auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, decimals);
  out.append(buf, r.ptr);
}

}  // namespace

// ------------------------------------------------------------ sources ---

FdLineSource::FdLineSource(int fd, bool owned, std::string name, bool follow,
                           std::chrono::milliseconds follow_poll)
    : fd_(fd), owned_(owned), name_(std::move(name)), follow_(follow), follow_poll_(follow_poll) {
  struct stat st {};
  regular_ = fstat(fd_, &st) == 0 && S_ISREG(st.st_mode);
}

FdLineSource::~FdLineSource() {
  if (owned_ && fd_ >= 0) ::close(fd_);
}

core::Result<std::unique_ptr<FdLineSource>> FdLineSource::Open(const std::string& path,
                                                               bool follow) {
  if (path == "-") return std::make_unique<FdLineSource>(STDIN_FILENO, false, "<stdin>", follow);
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0)
    return core::Error{core::ErrorCode::kIo, "cannot open '" + path + "': " + std::strerror(errno)};
  return std::make_unique<FdLineSource>(fd, true, path, follow);
}

std::chrono::milliseconds FdLineSource::retry_after() const {
  return waiting_on_fd_ ? kStopPoll : follow_poll_;
}

bool FdLineSource::Take(std::string_view line, SourceItem& out) {
  ++line_no_;
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  if (IsBlank(line)) return false;
  const std::size_t first = line.find_first_not_of(" \t");
  const char c = line[first];
  const bool looks_like_header = !(c == '-' || c == '+' || c == '.' || (c >= '0' && c <= '9'));
  if (!cols_ || looks_like_header) {
    auto header = ParseCsvHeader(line);
    if (header) {
      cols_ = *header;
      in_wire_order_ =
          cols_->t == 0 && cols_->theta_x == 1 && cols_->theta_y == 2 && cols_->count == 3;
      return false;
    }
    if (!cols_) {
      cols_ = CsvColumns{0, 1, 2, 3};  // no header: wire order assumed
      in_wire_order_ = true;
      if (looks_like_header) {
        out = SourceItem{SourceItem::Kind::kBad, line_no_, 0, {}, header.error().message};
        return true;
      }
    }
  }
  Sample s;
  if (auto err = ParseCsvSample(line, *cols_, s)) {
    out = SourceItem{SourceItem::Kind::kBad, line_no_, 0, {}, *err};
    return true;
  }
  out.kind = SourceItem::Kind::kSample;
  out.line = line_no_;
  out.t_s = s.t_s;
  out.error.clear();
  out.wire.clear();
  if (in_wire_order_ && line.size() <= kMaxSampleLineBytes) {
    out.wire.assign(line);
  } else {
    AppendNumber(out.wire, s.t_s);
    out.wire += ',';
    AppendNumber(out.wire, s.theta_x_deg);
    out.wire += ',';
    AppendNumber(out.wire, s.theta_y_deg);
  }
  return true;
}

core::Result<LineSource::Status> FdLineSource::TryNext(SourceItem& out) {
  waiting_on_fd_ = false;
  while (true) {
    // A complete line in the buffer?
    const std::string_view pending(buf_.data() + pos_, buf_.size() - pos_);
    const std::size_t nl = pending.find('\n', scanned_);
    if (nl != std::string_view::npos) {
      const std::string_view line = pending.substr(0, nl);
      pos_ += nl + 1;
      scanned_ = 0;
      if (discarding_) {
        discarding_ = false;
        continue;
      }
      if (Take(line, out)) return Status::kItem;
      continue;
    }
    scanned_ = pending.size();
    if (!discarding_ && pending.size() > kMaxSourceLine) {
      // Report the over-long line once and drop it up to its newline.
      ++line_no_;
      out = SourceItem{SourceItem::Kind::kBad, line_no_, 0, {}, "line longer than 65536 bytes"};
      discarding_ = true;
      buf_.clear();
      pos_ = scanned_ = 0;
      return Status::kItem;
    }
    if (discarding_) {
      buf_.clear();
      pos_ = scanned_ = 0;
    }
    if (eof_) {
      if (pos_ < buf_.size()) {  // a last line without newline
        const std::string line = buf_.substr(pos_);
        buf_.clear();
        pos_ = scanned_ = 0;
        if (!discarding_ && Take(line, out)) return Status::kItem;
      }
      return Status::kEnd;
    }
    // Compact, then read more.
    if (pos_ > 0) {
      buf_.erase(0, pos_);
      pos_ = 0;
    }
    if (!regular_) {
      pollfd p{fd_, POLLIN, 0};
      const int r = ::poll(&p, 1, 0);
      if (r < 0 && errno != EINTR)
        return core::Error{core::ErrorCode::kIo, Errno(("poll " + name_).c_str())};
      if (r <= 0) {
        waiting_on_fd_ = true;
        return Status::kWait;
      }
    }
    const std::size_t old = buf_.size();
    buf_.resize(old + kReadChunk);
    const ssize_t n = ::read(fd_, buf_.data() + old, kReadChunk);
    buf_.resize(old + (n > 0 ? static_cast<std::size_t>(n) : 0));
    if (n < 0) {
      if (errno == EINTR || errno == EAGAIN) {
        waiting_on_fd_ = !regular_;
        return Status::kWait;
      }
      return core::Error{core::ErrorCode::kIo,
                         "cannot read '" + name_ + "': " + std::strerror(errno)};
    }
    if (n == 0) {
      if (follow_ && regular_) return Status::kWait;  // like tail -f: poll for appends
      eof_ = true;
    }
  }
}

SeriesLineSource::SeriesLineSource(core::Series series, std::string name)
    : series_(std::move(series)), name_(std::move(name)) {}

core::Result<LineSource::Status> SeriesLineSource::TryNext(SourceItem& out) {
  if (next_ >= series_.size()) return Status::kEnd;
  out.kind = SourceItem::Kind::kSample;
  out.line = static_cast<std::int64_t>(next_) + 1;
  out.t_s = series_.t_s[next_];
  out.error.clear();
  out.wire.clear();
  AppendFixed(out.wire, series_.t_s[next_], 6);
  out.wire += ',';
  AppendFixed(out.wire, series_.theta_x_deg[next_], 9);
  out.wire += ',';
  AppendFixed(out.wire, series_.theta_y_deg[next_], 9);
  ++next_;
  return Status::kItem;
}

// -------------------------------------------------------------- client ---

namespace {

// A non-blocking TCP connection; closes on destruction.
class Socket {
 public:
  Socket() = default;
  explicit Socket(int fd) : fd_(fd) {}
  ~Socket() { Close(); }
  Socket(Socket&& o) noexcept : fd_(std::exchange(o.fd_, -1)) {}
  Socket& operator=(Socket&& o) noexcept {
    if (this != &o) {
      Close();
      fd_ = std::exchange(o.fd_, -1);
    }
    return *this;
  }
  int fd() const { return fd_; }
  int Release() { return std::exchange(fd_, -1); }
  bool open() const { return fd_ >= 0; }
  void Close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

 private:
  int fd_ = -1;
};

// Connects to host:port within `timeout`, trying each resolved address.
// Returns the connected non-blocking socket or the last failure.
core::Result<int> Connect(const std::string& host, std::uint16_t port, milliseconds timeout) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  const std::string service = std::to_string(port);
  const int gai = ::getaddrinfo(host.c_str(), service.c_str(), &hints, &res);
  if (gai != 0) {
    return core::Error{core::ErrorCode::kUnreachable,
                       "cannot resolve '" + host + "': " + gai_strerror(gai)};
  }
  std::string last = "no address";
  const auto deadline = Clock::now() + timeout;
  for (addrinfo* ai = res; ai != nullptr; ai = ai->ai_next) {
    Socket s(
        ::socket(ai->ai_family, ai->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, ai->ai_protocol));
    if (!s.open()) {
      last = Errno("socket");
      continue;
    }
    int r = ::connect(s.fd(), ai->ai_addr, ai->ai_addrlen);
    if (r != 0 && errno != EINPROGRESS) {
      last = Errno("connect");
      continue;
    }
    if (r != 0) {
      pollfd p{s.fd(), POLLOUT, 0};
      const auto left = std::chrono::duration_cast<milliseconds>(deadline - Clock::now());
      r = ::poll(&p, 1, static_cast<int>(std::max<std::int64_t>(0, left.count())));
      if (r <= 0) {
        last = r == 0 ? "connect: timed out" : Errno("poll");
        continue;
      }
      int err = 0;
      socklen_t len = sizeof err;
      ::getsockopt(s.fd(), SOL_SOCKET, SO_ERROR, &err, &len);
      if (err != 0) {
        last = std::string("connect: ") + std::strerror(err);
        continue;
      }
    }
    int one = 1;
    ::setsockopt(s.fd(), IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    ::freeaddrinfo(res);
    return s.Release();
  }
  ::freeaddrinfo(res);
  return core::Error{core::ErrorCode::kUnreachable, host + ":" + service + ": " + last};
}

// ---- TLS over the non-blocking socket ----
//
// OpenSSL's own socket BIO writes with write(2), which raises SIGPIPE on a
// connection the server closed; this one uses send(MSG_NOSIGNAL) as the
// plain path does. EOF reads as 0 without retry (SSL_ERROR_SYSCALL).

int FdOf(BIO* b) { return static_cast<int>(reinterpret_cast<std::intptr_t>(BIO_get_data(b))); }

int BioWrite(BIO* b, const char* data, int len) {
  BIO_clear_retry_flags(b);
  const ssize_t n =
      ::send(FdOf(b), data, static_cast<std::size_t>(len), MSG_NOSIGNAL | MSG_DONTWAIT);
  if (n < 0) {
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) BIO_set_retry_write(b);
    return -1;
  }
  return static_cast<int>(n);
}

int BioRead(BIO* b, char* data, int len) {
  BIO_clear_retry_flags(b);
  const ssize_t n = ::recv(FdOf(b), data, static_cast<std::size_t>(len), MSG_DONTWAIT);
  if (n < 0) {
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) BIO_set_retry_read(b);
    return -1;
  }
  return static_cast<int>(n);
}

long BioCtrl(BIO*, int cmd, long, void*) { return cmd == BIO_CTRL_FLUSH ? 1 : 0; }

int BioCreate(BIO*) { return 1; }

BIO* NewSocketBio(int fd) {
  static BIO_METHOD* const kMethod = [] {
    BIO_METHOD* m = BIO_meth_new(BIO_get_new_index() | BIO_TYPE_SOURCE_SINK, "servodrift-feed");
    if (m != nullptr) {
      BIO_meth_set_write(m, BioWrite);
      BIO_meth_set_read(m, BioRead);
      BIO_meth_set_ctrl(m, BioCtrl);
      BIO_meth_set_create(m, BioCreate);
    }
    return m;
  }();
  if (kMethod == nullptr) return nullptr;
  BIO* b = BIO_new(kMethod);
  if (b == nullptr) return nullptr;
  BIO_set_data(b, reinterpret_cast<void*>(static_cast<std::intptr_t>(fd)));
  BIO_set_init(b, 1);
  return b;
}

struct SslFree {
  void operator()(SSL* ssl) const { SSL_free(ssl); }
};
using SslPtr = std::unique_ptr<SSL, SslFree>;

// Why an SSL_read/SSL_write/SSL_connect failed with `err` (SSL_get_error).
std::string TlsIoFailure(const SSL* ssl, int err) {
  if (err == SSL_ERROR_ZERO_RETURN) return "the server closed the connection";
  if (err == SSL_ERROR_SYSCALL) {
    const int e = errno;
    ERR_clear_error();
    return e != 0 ? std::strerror(e) : "the server closed the connection";
  }
  return DescribeTlsFailure(ssl, "TLS error " + std::to_string(err));
}

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

class Feeder {
 public:
  Feeder(const FeedOptions& o, LineSource& source, FeedObserver* observer)
      : o_(o),
        source_(source),
        observer_(observer != nullptr ? observer : &null_observer_),
        rng_(std::random_device{}()) {}

  FeedSummary Run();

 private:
  struct Entry {
    std::int64_t source_line;
    double t_s;
    std::string wire;
    std::int64_t conn_line = 0;  // its number on the current connection
    bool rejected = false;
  };

  bool Stopping() const { return stopping_; }
  bool Ended() const {
    // Ends the feed: a refused hello, a TLS failure, or a peer that does not
    // speak the ingest protocol (kBadServer, wrong_protocol_).
    return s_.error && (s_.error->code == core::ErrorCode::kHelloRefused ||
                        s_.error->code == core::ErrorCode::kTls ||
                        s_.error->code == core::ErrorCode::kBadServer);
  }
  void Fail(core::ErrorCode code, std::string message) {
    if (!s_.error) s_.error = core::Error{code, std::move(message)};
  }
  void TryConnect();
  // A refused hello the server means as "not now" (retry_ms, or the words of
  // servers that predate it).
  static bool TemporaryRefusal(const ServerMessage& reply);
  // The next connection attempt: after the jittered backoff (which doubles),
  // and no sooner than `at_least`.
  void ScheduleRetry(milliseconds at_least);
  bool Handshake(std::string& why);
  void CloseConnection();
  bool AwaitHello(ServerMessage& reply, std::string& why);
  // Set by AwaitHello when the peer does not speak the ingest protocol (an
  // HTTP port, say): the feed stops at once with this message, no retries.
  std::string wrong_protocol_;
  bool WrongProtocol();
  void Disconnect(const std::string& why);
  void Fill();
  void Queue(Entry& e) {
    e.conn_line = ++conn_line_;
    out_ += e.wire;
    out_ += '\n';
  }
  bool Flush();  // false: the connection failed
  bool Receive();
  void Handle(std::string_view line);
  void Progress(bool force);
  std::size_t OutPending() const { return out_.size() - out_off_; }

  const FeedOptions& o_;
  LineSource& source_;
  FeedObserver null_observer_;
  FeedObserver* observer_;
  std::mt19937_64 rng_;
  FeedSummary s_;

  Clock::time_point start_ = Clock::now();
  std::shared_ptr<TlsContext> tls_;  // null: plain TCP
  Socket sock_;
  SslPtr ssl_;  // the TLS session on sock_ (tls_ set)
  bool connected_ = false;
  Clock::time_point outage_start_ = start_;
  Clock::time_point next_attempt_ = start_;
  milliseconds backoff_ = o_.backoff_initial;
  std::string last_failure_;
  bool first_hello_ = true;
  bool acked_on_connection_ = false;
  bool refusal_noticed_ = false;  // a temporary refusal was reported
  bool busy_noticed_ = false;     // a {"busy"} since the last ack was reported

  std::deque<Entry> window_;
  std::int64_t conn_line_ = 0;
  std::string out_;
  std::size_t out_off_ = 0;
  std::string in_;
  Clock::time_point last_write_ = start_;
  Clock::time_point last_read_ = start_;

  // Source state.
  bool source_done_ = false;
  bool source_waiting_ = false;
  Clock::time_point source_retry_ = start_;
  std::optional<SourceItem> held_;  // paced: not yet due
  Clock::time_point held_due_ = start_;
  std::optional<double> skip_through_;
  bool skipping_ = true;
  // What the server held at the first accepted hello, when it listed its
  // holes (µs keys): [first_us, end_us] outside the open intervals `holes`
  // (sorted). Unset: a server without "gaps" (skip_through_ applies).
  struct Held {
    std::int64_t first_us = 0, end_us = 0;
    std::int64_t last_us = 0;  // the server's last_t
    std::vector<std::pair<std::int64_t, std::int64_t>> holes;
  };
  std::optional<Held> held_keys_;
  void LearnHeld(const ServerMessage& reply);
  bool IsHeld(std::int64_t key) const;
  bool paced_origin_set_ = false;
  Clock::time_point pace_origin_;
  double pace_t0_ = 0;

  bool stopping_ = false;
  Clock::time_point drain_deadline_;

  Clock::time_point next_progress_ = start_ + o_.progress_interval;
  Clock::time_point last_progress_ = start_;
  std::int64_t last_progress_acked_ = 0;
};

void Feeder::TryConnect() {
  const auto now = Clock::now();
  const auto left =
      std::chrono::duration_cast<milliseconds>(outage_start_ + o_.connect_timeout - now);
  core::Result<int> fd = Connect(o_.host, o_.port, std::min(left, kConnectAttemptMax));
  std::string why;
  if (fd) {
    sock_ = Socket(*fd);
    // Only the first hello asks for the holes: finding them reads the whole
    // run on the server; later hellos resend the window instead.
    Hello hello = o_.hello;
    hello.gaps = first_hello_;
    out_ = FormatHello(hello) + "\n";
    out_off_ = 0;
    in_.clear();
    ServerMessage reply;
    const bool secured = !tls_ || Handshake(why);
    if (Ended()) {  // the TLS handshake failed for good
      CloseConnection();
      return;
    }
    if (secured && AwaitHello(reply, why)) {
      if (reply.kind == ServerMessage::Kind::kHelloRefused) {
        CloseConnection();
        if (!TemporaryRefusal(reply)) {
          Fail(core::ErrorCode::kHelloRefused, "the server refused the hello: " + reply.error);
          return;
        }
        // Refused for now (connection cap, storage failing, shutting down):
        // wait as the server says, at least the backoff, then try again.
        last_failure_ = "hello refused for now: " + reply.error;
        if (!refusal_noticed_) {
          observer_->OnNotice(last_failure_ + "; retrying");
          refusal_noticed_ = true;
        }
        // Bounded: the value comes from the network.
        ScheduleRetry(milliseconds(
            std::clamp<std::int64_t>(reply.retry_ms.value_or(0), 0, kMaxServerRetryMs)));
        return;
      }
      // Accepted.
      refusal_noticed_ = false;
      connected_ = true;
      acked_on_connection_ = false;
      conn_line_ = 1;
      out_.clear();
      out_off_ = 0;
      last_write_ = last_read_ = Clock::now();
      ++s_.connections;
      s_.run = reply.run;
      if (first_hello_) {
        first_hello_ = false;
        if (reply.hello_gaps) {
          LearnHeld(reply);
        } else {
          skip_through_ = reply.t;
        }
      } else {
        ++s_.reconnects;
        observer_->OnNotice("reconnected (run " + std::to_string(reply.run) + "), resending " +
                            std::to_string(window_.size()) + " unacknowledged lines");
      }
      // Resend the unsettled window; rejected lines are settled already.
      std::deque<Entry> keep;
      for (Entry& e : window_) {
        if (e.rejected) continue;
        Queue(e);
        ++s_.resent;
        keep.push_back(std::move(e));
      }
      window_ = std::move(keep);
      return;
    }
    CloseConnection();
    if (!wrong_protocol_.empty()) {
      Fail(core::ErrorCode::kBadServer, wrong_protocol_);
      return;
    }
  } else {
    why = fd.error().message;
  }
  last_failure_ = why;
  ScheduleRetry(milliseconds(0));
}

namespace {
std::int64_t KeyUs(double t_s) { return std::llround(t_s * 1e6); }
}  // namespace

void Feeder::LearnHeld(const ServerMessage& reply) {
  const HelloGaps& g = *reply.hello_gaps;
  s_.gaps_known = true;
  if (!g.first_t || !reply.t) return;  // the run holds nothing
  Held h;
  h.first_us = KeyUs(*g.first_t);
  h.last_us = h.end_us = KeyUs(*reply.t);
  for (auto [a, b] : g.gaps) h.holes.emplace_back(KeyUs(a), KeyUs(b));
  std::sort(h.holes.begin(), h.holes.end());
  if (!g.complete) {
    // Exact only up to gaps_through (or the last listed hole's end).
    std::int64_t through = h.first_us;
    if (g.through_t) {
      through = KeyUs(*g.through_t);
    } else if (!h.holes.empty()) {
      through = h.holes.back().second;
    }
    h.end_us = std::min(h.end_us, through);
  }
  held_keys_ = std::move(h);
}

bool Feeder::IsHeld(std::int64_t key) const {
  const Held& h = *held_keys_;
  if (key < h.first_us || key > h.end_us) return false;
  // The last hole starting before `key`: held unless key lies inside it.
  auto it = std::upper_bound(h.holes.begin(), h.holes.end(), key,
                             [](std::int64_t k, const auto& hole) { return k <= hole.first; });
  if (it == h.holes.begin()) return true;
  --it;
  return !(key > it->first && key < it->second);
}

bool Feeder::TemporaryRefusal(const ServerMessage& reply) {
  if (reply.retry_ms) return true;
  // Servers that predate retry_ms said so only in words.
  for (std::string_view temporary :
       {"too many connections", "internal error", "server shutting down", "storage unavailable"}) {
    if (reply.error.starts_with(temporary)) return true;
  }
  return false;
}

void Feeder::ScheduleRetry(milliseconds at_least) {
  const double b = static_cast<double>(backoff_.count());
  const auto wait =
      std::max(at_least, milliseconds(static_cast<std::int64_t>(
                             std::uniform_real_distribution<double>(b / 2, b)(rng_))));
  next_attempt_ = Clock::now() + wait;
  backoff_ = std::min(backoff_ * 2, o_.backoff_max);
}

// The TLS client handshake on the connected sock_, within hello_timeout.
// False with `why` on a failure that deserves a retry (timeout, reset, EOF:
// the server may be restarting); a verification failure or another TLS
// protocol error ends the feed (error "tls") — retrying would not fix it.
bool Feeder::Handshake(std::string& why) {
  ERR_clear_error();
  ssl_.reset(SSL_new(tls_->native().native_handle()));
  BIO* bio = ssl_ ? NewSocketBio(sock_.fd()) : nullptr;
  if (bio == nullptr) {
    Fail(core::ErrorCode::kTls,
         "cannot set up TLS: " + DescribeTlsFailure(ssl_.get(), "out of memory"));
    return false;
  }
  SSL_set_bio(ssl_.get(), bio, bio);
  SSL_set_mode(ssl_.get(), SSL_MODE_ENABLE_PARTIAL_WRITE | SSL_MODE_ACCEPT_MOVING_WRITE_BUFFER);
  if (auto e = SetTlsPeerName(ssl_.get(), o_.host)) {
    Fail(core::ErrorCode::kTls, e->message);
    return false;
  }
  const std::string server = o_.host + ":" + std::to_string(o_.port);
  const auto deadline = Clock::now() + o_.hello_timeout;
  while (true) {
    ERR_clear_error();
    errno = 0;
    const int r = SSL_connect(ssl_.get());
    if (r == 1) return true;
    const int err = SSL_get_error(ssl_.get(), r);
    if (err != SSL_ERROR_WANT_READ && err != SSL_ERROR_WANT_WRITE) {
      const std::string reason = TlsIoFailure(ssl_.get(), err);
      if (err == SSL_ERROR_SSL) {
        Fail(core::ErrorCode::kTls, "TLS handshake with " + server + " failed: " + reason);
      } else {
        why = "TLS handshake: " + reason;
      }
      return false;
    }
    const auto now = Clock::now();
    if (now >= deadline) {
      why = "no TLS handshake within " + std::to_string(o_.hello_timeout.count()) + " ms";
      return false;
    }
    if (o_.stop != nullptr && o_.stop->load()) {
      why = "stopped";
      return false;
    }
    pollfd p{sock_.fd(), static_cast<short>(err == SSL_ERROR_WANT_READ ? POLLIN : POLLOUT), 0};
    const auto wait = std::min(std::chrono::duration_cast<milliseconds>(deadline - now), kStopPoll);
    if (::poll(&p, 1, static_cast<int>(wait.count()) + 1) < 0 && errno != EINTR) {
      why = Errno("poll");
      return false;
    }
  }
}

void Feeder::CloseConnection() {
  ssl_.reset();
  sock_.Close();
}

// True (with wrong_protocol_ set) when what the server sent so far is an
// HTTP response: the address is the HTTP port, not the ingest port.
bool Feeder::WrongProtocol() {
  constexpr std::string_view kHttp = "HTTP/";
  if (in_.size() < kHttp.size() || in_.compare(0, kHttp.size(), kHttp) != 0) return false;
  std::string status = in_.substr(0, std::min(in_.find_first_of("\r\n"), std::size_t{60}));
  wrong_protocol_ = o_.host + ":" + std::to_string(o_.port) +
                    " is an HTTP port (it answered the hello with \"" + status +
                    "\"); feed speaks the TCP ingest protocol: the ingest port is serve's "
                    "ingest_listen (default 7411; the server logs it as ingest=HOST:PORT)";
  return true;
}

// Sends the hello (in out_) and reads the reply line. False with `why` on a
// failure that deserves a retry, or with wrong_protocol_ set when the peer
// does not speak the ingest protocol.
bool Feeder::AwaitHello(ServerMessage& reply, std::string& why) {
  const auto deadline = Clock::now() + o_.hello_timeout;
  while (true) {
    if (WrongProtocol()) {
      why = wrong_protocol_;
      return false;
    }
    const std::size_t nl = in_.find('\n');
    if (nl != std::string::npos) {
      std::string_view line(in_.data(), nl);
      if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
      auto m = ParseServerMessage(line);
      if (!m || (m->kind != ServerMessage::Kind::kHelloOk &&
                 m->kind != ServerMessage::Kind::kHelloRefused)) {
        why = "unexpected answer to the hello: " + std::string(line.substr(0, 200));
        wrong_protocol_ = o_.host + ":" + std::to_string(o_.port) +
                          " does not speak the servodrift ingest protocol (" + why +
                          "); the ingest port is serve's ingest_listen (default 7411)";
        return false;
      }
      reply = *m;
      in_.erase(0, nl + 1);
      return true;
    }
    const auto now = Clock::now();
    if (now >= deadline) {
      why = "no answer to the hello within " + std::to_string(o_.hello_timeout.count()) + " ms";
      return false;
    }
    if (o_.stop != nullptr && o_.stop->load()) {
      why = "stopped";
      return false;
    }
    // Bytes OpenSSL has decrypted already are not seen by poll().
    if (ssl_ && SSL_pending(ssl_.get()) > 0) {
      if (!Receive()) {
        why = last_failure_;
        return false;
      }
      continue;
    }
    pollfd p{sock_.fd(), static_cast<short>(POLLIN | (OutPending() > 0 ? POLLOUT : 0)), 0};
    const auto wait = std::min(std::chrono::duration_cast<milliseconds>(deadline - now), kStopPoll);
    if (::poll(&p, 1, static_cast<int>(wait.count()) + 1) < 0 && errno != EINTR) {
      why = Errno("poll");
      return false;
    }
    if ((p.revents & POLLOUT) != 0 && !Flush()) {
      why = last_failure_;
      return false;
    }
    if ((p.revents & (POLLIN | POLLHUP | POLLERR)) != 0 && !Receive()) {
      why = WrongProtocol() ? wrong_protocol_ : last_failure_;
      return false;
    }
  }
}

void Feeder::Disconnect(const std::string& why) {
  if (connected_) {
    observer_->OnNotice("connection lost: " + why + "; reconnecting");
    outage_start_ = Clock::now();
  }
  connected_ = false;
  CloseConnection();
  out_.clear();
  out_off_ = 0;
  in_.clear();
  last_failure_ = why;
  if (!acked_on_connection_) {
    // A connection that never got an ack does not reset the backoff.
    const double b = static_cast<double>(backoff_.count());
    next_attempt_ = Clock::now() + milliseconds(static_cast<std::int64_t>(
                                       std::uniform_real_distribution<double>(b / 2, b)(rng_)));
    backoff_ = std::min(backoff_ * 2, o_.backoff_max);
  } else {
    backoff_ = o_.backoff_initial;
    next_attempt_ = Clock::now();
  }
}

void Feeder::Fill() {
  if (stopping_ || source_done_) return;
  const auto now = Clock::now();
  if (source_waiting_ && now < source_retry_ && source_.wait_fd() < 0) return;
  source_waiting_ = false;
  SourceItem item;
  while (window_.size() < o_.window_lines && OutPending() < o_.batch_bytes) {
    if (held_) {
      if (held_due_ > Clock::now()) return;
      item = std::move(*held_);
      held_.reset();
    } else {
      core::Result<LineSource::Status> r = source_.TryNext(item);
      for (const std::string& n : source_.TakeNotices()) observer_->OnNotice(n);
      if (!r) {
        Fail(r.error().code, r.error().message);
        stopping_ = true;
        drain_deadline_ = Clock::now() + o_.drain_timeout;
        return;
      }
      if (*r == LineSource::Status::kEnd) {
        source_done_ = true;
        return;
      }
      if (*r == LineSource::Status::kWait) {
        source_waiting_ = true;
        source_retry_ = Clock::now() + source_.retry_after();
        return;
      }
      if (item.kind == SourceItem::Kind::kBad) {
        ++s_.rejected_local;
        observer_->OnReject(source_.name(), item.line, item.error, true);
        continue;
      }
      bool catch_up = false;  // older than the server's last_t: not paced
      if (held_keys_) {
        // Anywhere in the source: what the server holds is skipped, the rest
        // sent (the server dedupes, so sending too much is harmless).
        const std::int64_t key = KeyUs(item.t_s);
        if (IsHeld(key)) {
          ++s_.skipped;
          continue;
        }
        if (key >= held_keys_->first_us && key <= held_keys_->last_us) ++s_.filled;
        catch_up = key <= held_keys_->last_us;
      } else if (skipping_) {
        if (skip_through_ && item.t_s <= *skip_through_) {
          ++s_.skipped;
          continue;
        }
        skipping_ = false;
      }
      if (o_.speed > 0 && !catch_up) {
        if (!paced_origin_set_) {
          paced_origin_set_ = true;
          pace_origin_ = Clock::now();
          pace_t0_ = item.t_s;
        }
        const double lead_s = (item.t_s - pace_t0_) / o_.speed;
        const auto due = pace_origin_ + std::chrono::duration_cast<Clock::duration>(
                                            std::chrono::duration<double>(std::max(0.0, lead_s)));
        if (due > Clock::now()) {
          held_ = std::move(item);
          held_due_ = due;
          return;
        }
      }
    }
    // The ack timeout counts from when lines start waiting, not from an idle past.
    if (window_.empty()) last_read_ = Clock::now();
    Entry e{item.line, item.t_s, std::move(item.wire)};
    Queue(e);
    ++s_.sent;
    window_.push_back(std::move(e));
  }
}

bool Feeder::Flush() {
  while (OutPending() > 0) {
    if (ssl_) {
      ERR_clear_error();
      errno = 0;
      const int len = static_cast<int>(std::min<std::size_t>(OutPending(), INT_MAX));
      const int r = SSL_write(ssl_.get(), out_.data() + out_off_, len);
      if (r <= 0) {
        const int err = SSL_get_error(ssl_.get(), r);
        // WANT_READ: the socket is always polled for input; retried after.
        if (err == SSL_ERROR_WANT_WRITE || err == SSL_ERROR_WANT_READ) break;
        last_failure_ = "send: " + TlsIoFailure(ssl_.get(), err);
        return false;
      }
      out_off_ += static_cast<std::size_t>(r);
      last_write_ = Clock::now();
      continue;
    }
    const ssize_t n =
        ::send(sock_.fd(), out_.data() + out_off_, OutPending(), MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n < 0) {
      if (errno == EINTR) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) break;
      last_failure_ = Errno("send");
      return false;
    }
    out_off_ += static_cast<std::size_t>(n);
    last_write_ = Clock::now();
  }
  if (out_off_ == out_.size()) {
    out_.clear();
    out_off_ = 0;
  } else if (out_off_ > o_.batch_bytes) {
    out_.erase(0, out_off_);
    out_off_ = 0;
  }
  return true;
}

bool Feeder::Receive() {
  char buf[16384];
  while (true) {
    ssize_t n;
    if (ssl_) {
      ERR_clear_error();
      errno = 0;
      const int r = SSL_read(ssl_.get(), buf, static_cast<int>(sizeof buf));
      if (r <= 0) {
        const int err = SSL_get_error(ssl_.get(), r);
        if (err == SSL_ERROR_WANT_READ || err == SSL_ERROR_WANT_WRITE) return true;
        last_failure_ = TlsIoFailure(ssl_.get(), err);
        if (err != SSL_ERROR_ZERO_RETURN) last_failure_ = "receive: " + last_failure_;
        return false;
      }
      n = r;
    } else {
      n = ::recv(sock_.fd(), buf, sizeof buf, MSG_DONTWAIT);
    }
    if (n < 0) {
      if (errno == EINTR) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) return true;
      last_failure_ = Errno("recv");
      return false;
    }
    if (n == 0) {
      last_failure_ = "the server closed the connection";
      return false;
    }
    last_read_ = Clock::now();
    in_.append(buf, static_cast<std::size_t>(n));
    if (!connected_) return true;  // the hello reply: AwaitHello parses it
    std::size_t start = 0;
    for (std::size_t nl; (nl = in_.find('\n', start)) != std::string::npos; start = nl + 1) {
      std::string_view line(in_.data() + start, nl - start);
      if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
      if (!line.empty()) Handle(line);
    }
    in_.erase(0, start);
    if (in_.size() > 1 << 20) {
      last_failure_ = "server line longer than 1 MiB";
      return false;
    }
  }
}

void Feeder::Handle(std::string_view line) {
  auto m = ParseServerMessage(line);
  if (!m) {
    observer_->OnNotice("ignoring a server message: " + m.error().message);
    return;
  }
  switch (m->kind) {
    case ServerMessage::Kind::kAck: {
      acked_on_connection_ = true;
      busy_noticed_ = false;
      if (m->t) s_.last_acked_t = m->t;
      while (!window_.empty() && window_.front().conn_line <= m->lines) {
        if (!window_.front().rejected) ++s_.acked;
        window_.pop_front();
      }
      break;
    }
    case ServerMessage::Kind::kLineError: {
      // conn_line increases along the window: binary search.
      auto it = std::lower_bound(window_.begin(), window_.end(), m->line,
                                 [](const Entry& e, std::int64_t k) { return e.conn_line < k; });
      if (it == window_.end() || it->conn_line != m->line) {
        observer_->OnNotice("server error for connection line " + std::to_string(m->line) +
                            " (not a pending sample): " + m->error);
      } else if (!it->rejected) {
        it->rejected = true;
        ++s_.rejected_server;
        observer_->OnReject(source_.name(), it->source_line, m->error, false);
      }
      break;
    }
    case ServerMessage::Kind::kBusy:
      // The server keeps the lines and retries storing them: keep waiting
      // (Receive reset the ack timeout), say so once per episode.
      ++s_.busy;
      if (!busy_noticed_) {
        observer_->OnNotice("server: " + m->error + "; it keeps the " +
                            std::to_string(window_.size()) +
                            " unacknowledged lines and retries storing them");
        busy_noticed_ = true;
      }
      break;
    case ServerMessage::Kind::kHelloOk:
    case ServerMessage::Kind::kHelloRefused:
      observer_->OnNotice("ignoring an unexpected hello answer: " + std::string(line));
      break;
  }
}

void Feeder::Progress(bool force) {
  const auto now = Clock::now();
  if (!force && now < next_progress_) return;
  const double dt = Seconds(now - last_progress_);
  const double rate = dt > 0 ? static_cast<double>(s_.acked - last_progress_acked_) / dt : 0;
  last_progress_ = now;
  last_progress_acked_ = s_.acked;
  next_progress_ = now + o_.progress_interval;
  s_.unsettled = static_cast<std::int64_t>(window_.size());
  s_.elapsed_s = Seconds(now - start_);
  s_.source_stats = source_.stats();
  observer_->OnProgress(s_, rate);
}

FeedSummary Feeder::Run() {
  if (o_.tls || !o_.ca_file.empty()) {
    auto ctx = MakeClientTlsContext(o_.ca_file);
    if (ctx) {
      tls_ = std::move(ctx).value();
    } else {
      Fail(core::ErrorCode::kTls, ctx.error().message);
    }
  }
  while (!Ended()) {
    const auto now = Clock::now();
    if (!stopping_ && o_.stop != nullptr && o_.stop->load()) {
      stopping_ = true;
      s_.stopped = true;
      drain_deadline_ = now + o_.drain_timeout;
      held_.reset();
    }
    if (Ended()) break;
    const bool no_more = source_done_ || stopping_;
    if (no_more && !held_ && window_.empty()) break;
    if (stopping_ && now >= drain_deadline_) break;
    Progress(false);

    if (!connected_) {
      if (now - outage_start_ >= o_.connect_timeout) {
        char secs[32];
        std::snprintf(secs, sizeof secs, "%g",
                      static_cast<double>(o_.connect_timeout.count()) / 1000);
        Fail(core::ErrorCode::kUnreachable,
             std::string("no accepted hello for ") + secs + " s; last failure: " + last_failure_);
        break;
      }
      if (now >= next_attempt_) {
        TryConnect();
        continue;
      }
      auto wake = std::min(
          {next_attempt_, now + kStopPoll, next_progress_, outage_start_ + o_.connect_timeout});
      ::poll(nullptr, 0,
             static_cast<int>(std::chrono::duration_cast<milliseconds>(wake - now).count()) + 1);
      continue;
    }

    Fill();
    if (OutPending() == 0 && Clock::now() - last_write_ >= o_.keepalive) {
      out_ += '\n';  // keepalive: the server numbers it as a line
      ++conn_line_;
    }
    if (OutPending() > 0 && !Flush()) {
      Disconnect(last_failure_);
      continue;
    }
    if (!window_.empty() && Clock::now() - last_read_ >= o_.ack_timeout) {
      Disconnect("no answer from the server for " + std::to_string(o_.ack_timeout.count()) + " ms");
      continue;
    }

    // Wait for the socket, the source or a timer.
    const auto t = Clock::now();
    auto wake = std::min({t + kStopPoll, next_progress_, last_write_ + o_.keepalive});
    if (held_) wake = std::min(wake, std::max(held_due_, t + kPaceTick));
    if (source_waiting_) wake = std::min(wake, source_retry_);
    if (stopping_) wake = std::min(wake, drain_deadline_);
    const bool can_fill = !stopping_ && !source_done_ && window_.size() < o_.window_lines &&
                          OutPending() < o_.batch_bytes;
    if (can_fill && !held_ && !source_waiting_) wake = t;  // more to read now
    pollfd fds[2];
    fds[0] = {sock_.fd(), static_cast<short>(POLLIN | (OutPending() > 0 ? POLLOUT : 0)), 0};
    nfds_t nfds = 1;
    if (can_fill && source_waiting_ && source_.wait_fd() >= 0) {
      fds[nfds++] = {source_.wait_fd(), POLLIN, 0};
    }
    const auto ms = std::chrono::duration_cast<milliseconds>(wake - t).count();
    const int r = ::poll(fds, nfds, ms <= 0 ? 0 : static_cast<int>(ms) + 1);
    if (r < 0 && errno != EINTR) {
      Disconnect(Errno("poll"));
      continue;
    }
    if (nfds > 1 && (fds[1].revents & (POLLIN | POLLHUP | POLLERR)) != 0) source_waiting_ = false;
    if ((fds[0].revents & (POLLIN | POLLHUP | POLLERR)) != 0 && !Receive()) {
      Disconnect(last_failure_);
      continue;
    }
    if ((fds[0].revents & POLLOUT) != 0 && !Flush()) {
      Disconnect(last_failure_);
      continue;
    }
  }
  if (sock_.open()) {
    if (ssl_) {
      ERR_clear_error();
      SSL_shutdown(ssl_.get());  // close_notify, not waiting for the server's
      ERR_clear_error();
    }
    ::shutdown(sock_.fd(), SHUT_WR);
    CloseConnection();
  }
  s_.unsettled = 0;
  for (const Entry& e : window_) s_.unsettled += e.rejected ? 0 : 1;
  s_.elapsed_s = Seconds(Clock::now() - start_);
  Progress(true);
  return s_;
}

class StderrObserver final : public FeedObserver {
 public:
  explicit StderrObserver(bool quiet) : quiet_(quiet), tty_(::isatty(STDERR_FILENO) == 1) {}
  ~StderrObserver() override { ClearLine(); }

  void OnProgress(const FeedSummary& s, double rate) override {
    if (quiet_ || !tty_) return;
    std::string line = "sent " + std::to_string(s.sent) + "  acked " + std::to_string(s.acked) +
                       "  rejected " + std::to_string(s.rejected());
    char buf[64];
    std::snprintf(buf, sizeof buf, "  %.0f samples/s", rate);
    line += buf;
    if (s.last_acked_t) line += "  (last t " + UtcIso8601(*s.last_acked_t) + ")";
    if (!s.source_stats.empty()) line += "  " + s.source_stats;
    std::fprintf(stderr, "\r%s\x1b[K", line.c_str());
    std::fflush(stderr);
    shown_ = true;
  }
  void OnReject(const std::string& source, std::int64_t line, const std::string& error,
                bool local) override {
    ClearLine();
    std::fprintf(stderr, "%s:%lld: %s: %s\n", source.c_str(), static_cast<long long>(line),
                 local ? "bad line" : "server rejected", error.c_str());
  }
  void OnNotice(const std::string& text) override {
    ClearLine();
    std::fprintf(stderr, "servodrift: %s\n", text.c_str());
  }

 private:
  void ClearLine() {
    if (!shown_) return;
    std::fprintf(stderr, "\r\x1b[K");
    std::fflush(stderr);
    shown_ = false;
  }
  bool quiet_, tty_;
  bool shown_ = false;
};

}  // namespace

int FeedExitCode(const FeedSummary& s) {
  if (s.error || s.unsettled > 0) return kFeedExitFailed;
  return s.rejected() > 0 ? kFeedExitRejected : kFeedExitOk;
}

FeedSummary RunFeed(const FeedOptions& options, LineSource& source, FeedObserver* observer) {
  Feeder f(options, source, observer);
  return f.Run();
}

core::Result<std::pair<std::string, std::uint16_t>> ParseServerAddress(std::string_view text) {
  const auto bad = [&](const char* why) {
    return core::Error{core::ErrorCode::kBadServer,
                       "bad server address '" + std::string(text) + "': " + why};
  };
  std::string host;
  std::string_view port;
  if (!text.empty() && text.front() == '[') {
    const std::size_t close = text.find(']');
    if (close == std::string_view::npos || close + 1 >= text.size() || text[close + 1] != ':') {
      return bad("expected [IPV6]:PORT");
    }
    host = std::string(text.substr(1, close - 1));
    port = text.substr(close + 2);
  } else {
    const std::size_t colon = text.rfind(':');
    if (colon == std::string_view::npos) return bad("expected HOST:PORT");
    host = std::string(text.substr(0, colon));
    port = text.substr(colon + 1);
    if (host.find(':') != std::string::npos) return bad("IPv6 addresses go in brackets");
  }
  if (host.empty()) return bad("empty host");
  unsigned value = 0;
  auto [p, ec] = std::from_chars(port.data(), port.data() + port.size(), value);
  if (port.empty() || ec != std::errc() || p != port.data() + port.size() || value == 0 ||
      value > 65535) {
    return bad("port must be 1..65535");
  }
  return std::make_pair(host, static_cast<std::uint16_t>(value));
}

std::unique_ptr<FeedObserver> MakeStderrObserver(bool quiet) {
  return std::make_unique<StderrObserver>(quiet);
}

std::string FormatFeedSummary(const FeedSummary& s) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "%.1f s", s.elapsed_s);
  std::string out = "servodrift feed: sent " + std::to_string(s.sent) + ", acked " +
                    std::to_string(s.acked) + ", rejected " + std::to_string(s.rejected_server) +
                    " by the server and " + std::to_string(s.rejected_local) + " locally";
  if (s.gaps_known && (s.skipped > 0 || s.filled > 0)) {
    out += ", skipped " + std::to_string(s.skipped) + " held by the server, " +
           std::to_string(s.filled) + " sent to fill its holes";
  } else if (s.skipped > 0) {
    out += ", skipped " + std::to_string(s.skipped) + " (t <= server's last_t)";
  }
  if (s.unsettled > 0) out += ", " + std::to_string(s.unsettled) + " NOT acknowledged";
  if (s.reconnects > 0) out += ", " + std::to_string(s.reconnects) + " reconnects";
  if (s.run > 0) out += ", run " + std::to_string(s.run);
  out += ", " + std::string(buf);
  if (s.elapsed_s > 0 && s.acked > 0) {
    std::snprintf(buf, sizeof buf, " (%.0f samples/s)", static_cast<double>(s.acked) / s.elapsed_s);
    out += buf;
  }
  if (s.error) out += "; error " + std::string(s.error->name()) + ": " + s.error->message;
  if (!s.source_stats.empty()) out += "; " + s.source_stats;
  return out;
}

}  // namespace servodrift::server
