// TCP line-protocol ingest listener (see ingest/ingest_server.h). The
// listener (net/listener.h) accepts; admission beyond its per-address cap is
// here (the total cap and the connections still in their hello). A
// Connection per socket on its own strand, kept alive by its pending
// operations (shared_from_this) and by its in-flight writer job, is a thin
// adapter around the transport-free IngestSession (ingest/ingest_session.h):
// it reads, writes, runs timers and writer jobs, and feeds their events to
// the session.
//
// Every member of a Connection is touched on its strand only. Writer
// completions (Done, on the writer thread) never block: they post to the
// strand.
#include "ingest/ingest_server.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <boost/asio/dispatch.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/write.hpp>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "ingest/ingest_session.h"
#include "metrics/metrics.h"
#include "net/auth_limiter.h"
#include "net/listener.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "tls/tls.h"
#include "wire/ingest_protocol.h"

namespace servodrift::server {
namespace {

namespace net = boost::asio;
using tcp = net::ip::tcp;
using error_code = boost::system::error_code;

constexpr std::size_t kReadChunkBytes = 64 * 1024;
// Reading stops while more than this many bytes of answers wait to be sent
// (a client that sends bad lines but does not read the error lines).
constexpr std::size_t kMaxQueuedOutputBytes = 1024 * 1024;
// How long a closing connection discards input before the socket is closed.
constexpr auto kLinger = std::chrono::seconds(1);

}  // namespace

class Connection;

// Shared by the server and its connections. Declared before the listener
// (and its io_context) in Impl so that it outlives the handlers the context
// destroys.
struct IngestState {
  IngestServerOptions options;
  IngestWriter* writer = nullptr;
  Metrics* metrics = nullptr;
  std::atomic<bool> stopping{false};
  mutable std::mutex mu;
  std::condition_variable changed;  // jobs
  std::size_t jobs_in_flight = 0;   // guarded by mu
  // Connections without their hello line yet, by accept order.
  std::map<std::uint64_t, std::weak_ptr<Connection>> awaiting_hello;  // guarded by mu
  std::uint64_t accepted = 0;                                         // guarded by mu

  // Submits a job whose Done is counted in jobs_in_flight (so that the server
  // is not destroyed under a pending completion).
  bool Submit(IngestWriter::Apply apply, IngestWriter::Done done, std::size_t samples) {
    {
      std::lock_guard lock(mu);
      ++jobs_in_flight;
    }
    const bool queued = writer->TrySubmit(
        std::move(apply),
        [this, done = std::move(done)](const Status& commit) {
          done(commit);
          std::lock_guard lock(mu);
          --jobs_in_flight;
          changed.notify_all();
        },
        samples);
    if (!queued) {
      std::lock_guard lock(mu);
      --jobs_in_flight;
      changed.notify_all();
    }
    return queued;
  }
};

namespace {

IngestSessionOptions SessionOptions(const IngestState& state, const std::string& address,
                                    const std::string& peer) {
  IngestSessionOptions o;
  // The hello deadline: hello_timeout, or read_timeout if shorter.
  o.hello_timeout = std::min(state.options.hello_timeout, state.options.limits.read_timeout);
  o.idle_timeout = state.options.idle_timeout;
  o.max_pending_samples = state.options.max_pending_samples;
  o.auth_limiter = state.options.auth_limiter.get();
  o.address = address;
  o.peer = peer;
  return o;
}

std::string PeerName(const tcp::socket& socket) {
  error_code ec;
  const tcp::endpoint peer = socket.remote_endpoint(ec);
  return ec ? std::string("?") : peer.address().to_string() + ":" + std::to_string(peer.port());
}

}  // namespace

class Connection : public Listener::Connection, public std::enable_shared_from_this<Connection> {
 public:
  Connection(tcp::socket&& socket, IngestState& state, const std::string& address)
      : peer_(PeerName(socket)),
        stream_(std::move(socket), state.options.tls.get()),
        strand_(stream_.get_executor()),
        linger_timer_(strand_),
        write_timer_(strand_),
        timers_{net::steady_timer(strand_), net::steady_timer(strand_), net::steady_timer(strand_)},
        state_(state),
        session_(SessionOptions(state, address, peer_)) {
    error_code ec;
    stream_.next_layer().set_option(tcp::no_delay(true), ec);
  }

  ~Connection() override {
    std::lock_guard lock(state_.mu);
    if (awaiting_) state_.awaiting_hello.erase(seq_);
  }

  // Enters the awaiting-hello list and starts the session on its strand.
  // Register it with the listener first.
  void Start() {
    {
      std::lock_guard lock(state_.mu);
      seq_ = ++state_.accepted;
      state_.awaiting_hello.emplace(seq_, weak_from_this());
      awaiting_ = true;
    }
    net::dispatch(strand_, [self = shared_from_this()] {
      // The whole-hello deadline (the TLS handshake included).
      self->Apply(self->session_.Start());
      // Accepted while Shutdown was taking its list of connections.
      if (self->state_.stopping.load()) self->Apply(self->session_.OnShutdown());
      if (self->stream_.is_tls() && !self->session_.InputStopped()) return self->StartHandshake();
      self->Pump();
    });
  }

  // Server shutdown: stop reading, finish what was received, close. Any thread.
  void NotifyShutdown() override {
    net::post(strand_, [self = shared_from_this()] {
      if (self->closed_ || self->closing_) return;
      self->Apply(self->session_.OnShutdown());
      self->Pump();
    });
  }

  // Made room for a newer connection while still waiting for the hello.
  // Any thread.
  void Evict() {
    net::post(strand_, [self = shared_from_this()] {
      if (!self->session_.AwaitingHello() || self->closing_ || self->closed_) return;
      // Mid-handshake nothing can be said over TLS: the connection just closes.
      if (self->handshaking_) return self->HardClose();
      self->Apply(self->session_.OnEvict());
      self->Pump();
    });
  }

  // Drain period over: drop the connection. Any thread.
  void Abort() override {
    net::post(strand_, [self = shared_from_this()] { self->HardClose(); });
  }

 private:
  // ------------------------------------------------------ the session ---

  // Carries out what the session asked for (but not the reads and the close:
  // Pump decides those once the event is fully fed).
  void Apply(IngestActions a) {
    if (closed_) return;
    if (Metrics* m = state_.metrics) {
      if (a.hello_refused) {
        m->ingest_hello_refused.Inc(a.hello_refused_reason.empty() ? std::string_view("error")
                                                                   : a.hello_refused_reason);
      }
      if (a.auth_bad_token) m->auth_failures.Inc("bad_token");
      if (a.auth_rate_limited) m->auth_failures.Inc("rate_limited");
      if (a.samples_accepted > 0) m->samples_accepted.Inc(a.samples_accepted);
      if (a.samples_duplicate > 0) m->samples_duplicate.Inc(a.samples_duplicate);
      if (a.samples_rejected > 0) {
        const std::uint64_t parse = a.samples_rejected - a.samples_invalid - a.samples_conflict;
        if (parse > 0) m->samples_rejected.Inc("parse", parse);
        if (a.samples_invalid > 0) m->samples_rejected.Inc("invalid", a.samples_invalid);
        if (a.samples_conflict > 0) m->samples_rejected.Inc("conflict", a.samples_conflict);
      }
    }
    if (!a.send.empty()) Send(std::move(a.send));
    for (std::size_t i = 0; i < kIngestTimers; ++i) {
      const auto& change = a.timers[i];
      if (change.kind == IngestActions::TimerChange::Kind::kArm) {
        ArmTimer(static_cast<IngestTimer>(i), change.after);
      } else if (change.kind == IngestActions::TimerChange::Kind::kCancel) {
        ++timer_gens_[i];
        timers_[i].cancel();
      }
    }
    if (a.check_hello) SubmitHello(std::move(*a.check_hello));
    if (a.submit) SubmitBatch(std::move(a.submit));
  }

  // Reads or closes as the session wants; called after every event.
  void Pump() {
    if (closed_ || closing_) return;
    // Also cancels a TLS handshake in progress (a shutdown, an idle client).
    if (session_.InputStopped() && !stop_reading_) StopReading();
    if (handshaking_) return;
    if (!session_.AwaitingHello() && awaiting_) LeaveAwaitingHello();
    switch (session_.close()) {
      case IngestSession::Close::kNow:
        return BeginClose();
      case IngestSession::Close::kAfterInput:
        if (!reading_) return BeginClose();
        return;
      case IngestSession::Close::kNo:
        break;
    }
    if (!reading_ && !stop_reading_ && session_.WantsInput() &&
        queued_bytes_ < kMaxQueuedOutputBytes) {
      StartRead();
    }
  }

  // The hello line arrived: no longer counted against max_pending_hellos.
  void LeaveAwaitingHello() {
    std::lock_guard lock(state_.mu);
    if (awaiting_) state_.awaiting_hello.erase(seq_);
    awaiting_ = false;
  }

  void SubmitHello(Hello hello) {
    auto check = std::make_shared<HelloCheck>();
    IngestWriter::Apply apply = [h = std::move(hello), check,
                                 auto_create = state_.options.auto_create_gyros](Store& store) {
      *check = CheckHello(store, h, auto_create);
    };
    IngestWriter::Done done = [self = shared_from_this(), check](const Status& commit) {
      net::post(self->strand_, [self, check, commit] {
        if (self->closed_) return;
        self->Apply(self->session_.OnHelloChecked(*check, commit));
        self->Pump();
      });
    };
    if (state_.Submit(std::move(apply), std::move(done), 0)) return;
    Apply(session_.OnSubmitRefused(state_.stopping.load()));
  }

  struct InsertJob {
    std::shared_ptr<const IngestBatch> batch;
    std::optional<core::Result<InsertResult>> result;
  };

  void SubmitBatch(std::shared_ptr<const IngestBatch> batch) {
    auto job = std::make_shared<InsertJob>();
    job->batch = std::move(batch);
    const std::size_t n = job->batch->samples.size();
    const std::int64_t run_id = session_.run_id();
    const bool queued = state_.Submit(
        [job, run_id](Store& store) {
          job->result.emplace(
              store.InsertSamples(run_id, std::span<const Sample>(job->batch->samples)));
        },
        [self = shared_from_this(), job, run_id](const Status& commit) {
          const auto& on_committed = self->state_.options.on_committed;
          if (commit && on_committed && job->result && *job->result &&
              (*job->result)->accepted > 0) {
            on_committed(run_id);
          }
          net::post(self->strand_, [self, job, commit] {
            if (self->closed_) return;
            self->Apply(self->session_.OnBatchDone(job->result, commit));
            self->Pump();
          });
        },
        n);
    if (!queued) Apply(session_.OnSubmitRefused(state_.stopping.load()));
  }

  // Stops reading for good: cancels the outstanding read unless a write is in
  // progress (socket cancel would abort it too; OnWrite cancels then).
  void StopReading() {
    stop_reading_ = true;
    if ((reading_ || handshaking_) && !writing_ && !lingering_) {
      error_code ec;
      stream_.next_layer().cancel(ec);
    }
  }

  // ---------------------------------------------------------------- TLS ---

  void StartHandshake() {
    handshaking_ = true;
    stream_.tls()->async_handshake(
        net::ssl::stream_base::server,
        [self = shared_from_this()](const error_code& ec) { self->OnHandshake(ec); });
  }

  void OnHandshake(const error_code& ec) {
    handshaking_ = false;
    if (closed_) return;
    if (ec) {
      // Also a plain-text client on the TLS port, or a shutdown (aborted).
      if (ec != net::error::operation_aborted) {
        spdlog::info("ingest {}: TLS handshake failed: {}", peer_, ec.message());
      }
      return HardClose();
    }
    tls_established_ = true;
    Pump();
  }

  // ------------------------------------------------------------ reading ---

  void StartRead() {
    reading_ = true;
    Apply(session_.OnReadStarted());
    stream_.async_read_some(
        net::buffer(rbuf_),
        [self = shared_from_this()](const error_code& ec, std::size_t n) { self->OnRead(ec, n); });
  }

  void OnRead(const error_code& ec, std::size_t n) {
    reading_ = false;
    if (closed_) return;
    if (lingering_) {
      if (ec) return HardClose();
      return Linger();
    }
    if (closing_) {  // the read was cancelled for the close
      if (!writing_) FinishClose();
      return;
    }
    Apply(session_.OnReceived(std::string_view(rbuf_.data(), n)));
    if (ec && ec != net::error::operation_aborted) {
      // EOF or a read error: no more input; a partial last line is dropped.
      // (operation_aborted: we stopped reading.)
      if (ec != net::error::eof) spdlog::debug("ingest {}: read failed: {}", peer_, ec.message());
      Apply(session_.OnEof());
    }
    Pump();
  }

  // ------------------------------------------------------------ writing ---

  // Queues `text` (whole lines with their newlines).
  void Send(std::string text) {
    queued_bytes_ += text.size();
    outq_.push_back(std::move(text));
    if (!writing_) StartWrite();
  }

  void StartWrite() {
    wbuf_.clear();
    for (std::string& s : outq_) wbuf_ += s;
    outq_.clear();
    writing_ = true;
    const std::uint64_t gen = ++write_gen_;
    write_timer_.expires_after(state_.options.limits.read_timeout);
    write_timer_.async_wait([self = shared_from_this(), gen](const error_code& ec) {
      if (ec || gen != self->write_gen_ || !self->writing_) return;
      spdlog::info("ingest {}: write timed out; closing", self->peer_);
      self->HardClose();
    });
    net::async_write(
        stream_, net::buffer(wbuf_),
        [self = shared_from_this()](const error_code& ec, std::size_t) { self->OnWrite(ec); });
  }

  void OnWrite(const error_code& ec) {
    writing_ = false;
    ++write_gen_;
    write_timer_.cancel();
    if (closed_) return;
    if (ec) {
      spdlog::debug("ingest {}: write failed: {}", peer_, ec.message());
      return HardClose();
    }
    queued_bytes_ -= std::min(queued_bytes_, wbuf_.size());
    if (stop_reading_ && reading_ && !lingering_) {
      error_code cec;
      stream_.next_layer().cancel(cec);
    }
    if (!outq_.empty()) return StartWrite();
    if (closing_) return FinishClose();
    Pump();
  }

  // ------------------------------------------------------------ closing ---

  // Closes once everything queued is written.
  void BeginClose() {
    if (closing_ || closed_) return;
    closing_ = true;
    CancelSessionTimers();
    if (reading_) StopReading();
    if (!writing_ && !reading_) FinishClose();
    // else OnWrite / OnRead finish it.
  }

  void FinishClose() {
    if (closed_ || lingering_) return;
    if (reading_) {  // a read still outstanding: wait for it (cancelled)
      StopReading();
      return;
    }
    if (session_.streaming()) {
      spdlog::info("ingest {}: run {}: closing after {} samples, {} lines", peer_,
                   session_.run_id(), session_.committed_count(), session_.answered_lines());
    }
    if (stream_.is_tls()) return CloseTls();
    error_code ec;
    stream_.next_layer().shutdown(tcp::socket::shutdown_send, ec);
    if (session_.InputEnded() || ec) return HardClose();
    // Discard input until the client closes too (or the linger time ends),
    // so that unread input does not turn the close into a reset.
    lingering_ = true;
    ArmLinger();
    Linger();
  }

  // TLS: close_notify, then the client's close_notify (or EOF, an error, the
  // linger time) ends it. Input that arrives meanwhile fails the TLS shutdown
  // and the socket closes at once: acks the client has not read may then be
  // lost to a reset, which costs a resend (they were committed), not data.
  void CloseTls() {
    if (!tls_established_ || !stream_.next_layer().is_open()) return HardClose();
    tls_established_ = false;
    lingering_ = true;
    ArmLinger();
    stream_.tls()->async_shutdown(
        [self = shared_from_this()](const error_code&) { self->HardClose(); });
  }

  void Linger() {
    reading_ = true;
    stream_.async_read_some(
        net::buffer(rbuf_),
        [self = shared_from_this()](const error_code& ec, std::size_t n) { self->OnRead(ec, n); });
  }

  void HardClose() {
    if (closed_) return;
    closed_ = true;
    error_code ec;
    stream_.next_layer().shutdown(tcp::socket::shutdown_both, ec);
    stream_.next_layer().close(ec);
    linger_timer_.cancel();
    write_timer_.cancel();
    CancelSessionTimers();
  }

  // ------------------------------------------------------------ timers ---

  void ArmTimer(IngestTimer t, std::chrono::milliseconds after) {
    const auto i = static_cast<std::size_t>(t);
    const std::uint64_t gen = ++timer_gens_[i];
    timers_[i].expires_after(after);
    timers_[i].async_wait([self = shared_from_this(), t, i, gen](const error_code& ec) {
      if (ec || gen != self->timer_gens_[i] || self->closed_) return;
      self->OnTimer(t);
    });
  }

  void CancelSessionTimers() {
    for (std::size_t i = 0; i < kIngestTimers; ++i) {
      ++timer_gens_[i];
      timers_[i].cancel();
    }
  }

  void OnTimer(IngestTimer t) {
    if (closing_) return;
    if (t == IngestTimer::kHello && handshaking_) {
      // The hello deadline covers the TLS handshake.
      spdlog::info("ingest {}: no TLS handshake within {} ms; closing", peer_,
                   state_.options.limits.read_timeout.count());
      return HardClose();
    }
    Apply(session_.OnTimer(t));
    Pump();
  }

  void ArmLinger() {
    linger_timer_.expires_after(kLinger);
    linger_timer_.async_wait([self = shared_from_this()](const error_code& ec) {
      if (ec || self->closed_) return;
      self->HardClose();
    });
  }

  std::uint64_t seq_ = 0;  // accept order (key in awaiting_hello)
  bool awaiting_ = false;  // in state_.awaiting_hello (guarded by state_.mu)
  std::string peer_;       // address:port, for log lines
  MaybeTlsStream<tcp::socket> stream_;
  net::any_io_executor strand_;
  net::steady_timer linger_timer_;                         // closing: discard input this long
  net::steady_timer write_timer_;                          // per-write timeout
  std::array<net::steady_timer, kIngestTimers> timers_;    // the session's (IngestTimer)
  std::array<std::uint64_t, kIngestTimers> timer_gens_{};  // a stale expiry is ignored
  IngestState& state_;
  IngestSession session_;

  std::array<char, kReadChunkBytes> rbuf_{};

  bool reading_ = false;
  bool writing_ = false;
  bool stop_reading_ = false;  // the session stopped input; a read outstanding is cancelled
  bool closing_ = false;       // writing the last messages
  bool lingering_ = false;     // send side shut down, discarding input
  bool closed_ = false;
  bool handshaking_ = false;      // TLS handshake in progress
  bool tls_established_ = false;  // handshake done, no TLS shutdown begun
  std::uint64_t write_gen_ = 0;

  std::deque<std::string> outq_;
  std::string wbuf_;  // the write in progress
  std::size_t queued_bytes_ = 0;
};

struct IngestServer::Impl {
  IngestState state;
  // Destroyed before `state` (reverse declaration order).
  std::optional<Listener> listener;

  // Admission beyond the listener's per-address cap (see
  // ingest/ingest_server.h): the total and the awaiting-hello caps, which a
  // newcomer may meet by displacing the oldest connection still waiting for
  // its hello.
  void OnAccept(tcp::socket socket, std::string remote) {
    const IngestServerOptions& o = state.options;
    const std::size_t live = listener->live();
    std::shared_ptr<Connection> evict;
    bool refuse = false;
    // The cap met, for the refusal's reason: the total one first.
    RefusalReason cap = RefusalReason::kMaxConnections;
    {
      std::lock_guard lock(state.mu);
      const bool total = live >= o.limits.max_connections;
      if (total || state.awaiting_hello.size() >= o.max_pending_hellos) {
        if (!total) cap = RefusalReason::kMaxPendingHellos;
        // The oldest still waiting for its hello (and not already gone).
        for (auto& [seq, weak] : state.awaiting_hello) {
          if ((evict = weak.lock())) {
            state.awaiting_hello.erase(seq);
            break;
          }
        }
        refuse = !evict;
      }
    }
    if (evict) {
      if (state.metrics != nullptr) {
        state.metrics->ingest_connections_refused.Inc(RefusalReasonName(RefusalReason::kEvicted));
      }
      evict->Evict();
    }
    if (refuse) return listener->Refuse(socket, cap);
    auto c = std::make_shared<Connection>(std::move(socket), state, remote);
    listener->Register(c, std::move(remote));
    c->Start();
  }
};

IngestServer::IngestServer(IngestServerOptions options, IngestWriter* writer, Metrics* metrics)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.state.options = std::move(options);
  m.state.writer = writer;
  m.state.metrics = metrics;
  const IngestServerOptions& o = m.state.options;
  ListenerOptions lo;
  lo.listen = o.listen;
  lo.io_threads = o.io_threads;
  lo.max_connections_per_address = o.limits.max_connections_per_address;
  lo.refusal = FormatHelloRefused("too many connections", kHelloRetryMs) + "\n";
  lo.tls = o.tls != nullptr;
  if (metrics != nullptr) {
    lo.connections = &metrics->ingest_connections;
    lo.refused = &metrics->ingest_connections_refused;
  }
  lo.name = "ingest";
  m.listener.emplace(std::move(lo), [&m](tcp::socket socket, std::string remote) {
    m.OnAccept(std::move(socket), std::move(remote));
  });
}

IngestServer::~IngestServer() {
  Shutdown(std::chrono::milliseconds(0));
  // Completions of jobs still queued at the writer post to the listener's
  // io_context: wait for them before it goes away.
  std::unique_lock lock(impl_->state.mu);
  impl_->state.changed.wait(lock, [this] { return impl_->state.jobs_in_flight == 0; });
}

core::Result<ListenAddress> IngestServer::Start() { return impl_->listener->Start(); }

void IngestServer::Shutdown(std::chrono::milliseconds drain) {
  impl_->state.stopping.store(true);
  impl_->listener->Shutdown(drain);
}

std::size_t IngestServer::live_connections() const { return impl_->listener->live(); }

}  // namespace servodrift::server
