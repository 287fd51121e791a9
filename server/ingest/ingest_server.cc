// TCP line-protocol ingest listener (see ingest/ingest_server.h). Structure
// as server/net/http_server.cc: a listener owning the acceptor, a Connection
// per socket on its own strand, kept alive by its pending operations
// (shared_from_this) and by its in-flight writer job.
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
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/write.hpp>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <future>
#include <map>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#include "metrics/metrics.h"
#include "net/auth_limiter.h"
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
// Retry period when the writer queue is full.
constexpr auto kSubmitRetry = std::chrono::milliseconds(5);
// Retry of a batch that met a storage failure: exponential backoff.
constexpr auto kStorageRetryInitial = std::chrono::milliseconds(100);
constexpr auto kStorageRetryMax = std::chrono::milliseconds(5000);
// What a temporarily refused hello tells the client to wait.
constexpr std::int64_t kHelloRetryMs = 1000;
// How long a closing connection discards input before the socket is closed.
constexpr auto kLinger = std::chrono::seconds(1);

const std::string& RefusedLine() {
  static const std::string kLine = FormatHelloRefused("too many connections", kHelloRetryMs) + "\n";
  return kLine;
}

std::string OverlongLineError() {
  return "line longer than " + std::to_string(kMaxSampleLineBytes) + " bytes";
}

std::string_view StripCr(std::string_view line) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return line;
}

struct LineError {
  std::int64_t line = 0;
  std::string error;
};

// Lines (submitted_lines, last_line] of a connection, parsed: the samples and
// the bad lines. Skipped lines (blank, header) only advance last_line.
struct Batch {
  std::vector<Sample> samples;
  std::vector<std::int64_t> lines;  // line number of each sample
  std::vector<LineError> errors;    // syntax errors, in line order
  std::int64_t last_line = 0;

  std::size_t size() const { return samples.size() + errors.size(); }
};

// What the hello job found. Exactly one of run / refused / failed is set.
struct HelloOutcome {
  std::optional<std::int64_t> run;
  std::optional<double> last_t;
  std::optional<HelloGaps> gaps;  // asked for by the hello ("gaps": true)
  bool created = false;
  std::optional<std::string> refused;  // reason sent to the client
  std::optional<core::Error> failed;   // storage or internal error (logged; client told to retry)
  bool bad_token = false;              // refused for its token (or an unknown run/table)
};

}  // namespace

class Connection;

// Shared by the server and its connections. Declared before the io_context in
// Impl so that it outlives the handlers the context destroys.
struct IngestState {
  IngestServerOptions options;
  IngestWriter* writer = nullptr;
  Metrics* metrics = nullptr;
  std::atomic<bool> stopping{false};
  mutable std::mutex mu;
  std::condition_variable changed;                                      // sessions or jobs
  std::unordered_map<Connection*, std::weak_ptr<Connection>> sessions;  // guarded by mu
  std::size_t jobs_in_flight = 0;                                       // guarded by mu
  std::unordered_map<std::string, std::size_t> per_address;             // guarded by mu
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

class Connection : public std::enable_shared_from_this<Connection> {
 public:
  Connection(tcp::socket&& socket, IngestState& state, std::string address)
      : address_(std::move(address)),
        stream_(std::move(socket), state.options.tls.get()),
        strand_(stream_.get_executor()),
        read_timer_(strand_),
        write_timer_(strand_),
        retry_timer_(strand_),
        state_(state) {
    error_code ec;
    const tcp::endpoint peer = stream_.next_layer().remote_endpoint(ec);
    peer_ = ec ? std::string("?") : peer.address().to_string() + ":" + std::to_string(peer.port());
    stream_.next_layer().set_option(tcp::no_delay(true), ec);
  }

  ~Connection() {
    std::lock_guard lock(state_.mu);
    state_.sessions.erase(this);
    if (awaiting_) state_.awaiting_hello.erase(seq_);
    if (auto it = state_.per_address.find(address_); it != state_.per_address.end()) {
      if (--it->second == 0) state_.per_address.erase(it);
    }
    if (state_.metrics != nullptr) state_.metrics->ingest_connections.Add(-1);
    state_.changed.notify_all();
  }

  // Registers the connection and starts the hello on its strand.
  void Start() {
    {
      std::lock_guard lock(state_.mu);
      state_.sessions.emplace(this, weak_from_this());
      ++state_.per_address[address_];
      seq_ = ++state_.accepted;
      state_.awaiting_hello.emplace(seq_, weak_from_this());
      awaiting_ = true;
      if (state_.metrics != nullptr) state_.metrics->ingest_connections.Add(1);
    }
    net::dispatch(strand_, [self = shared_from_this()] {
      // The whole-hello deadline (the TLS handshake included).
      self->ArmReadTimer(self->HelloTimeout());
      // Accepted while Shutdown was taking its list of connections.
      if (self->state_.stopping.load()) self->StopReading();
      if (self->stream_.is_tls() && !self->stop_reading_) return self->StartHandshake();
      self->Pump();
    });
  }

  // Server shutdown: stop reading, finish what was received, close. Any thread.
  void NotifyShutdown() {
    net::post(strand_, [self = shared_from_this()] {
      self->StopReading();
      self->Pump();
    });
  }

  // Made room for a newer connection while still waiting for the hello.
  // Any thread.
  void Evict() {
    net::post(strand_, [self = shared_from_this()] {
      if (self->phase_ != Phase::kHello || self->closing_ || self->closed_) return;
      // Mid-handshake nothing can be said over TLS: the connection just closes.
      if (self->handshaking_) return self->HardClose();
      self->RefuseHello("too many connections", kHelloRetryMs);
    });
  }

  const std::string& address() const { return address_; }

  // Drain period over: drop the connection. Any thread.
  void Abort() {
    net::post(strand_, [self = shared_from_this()] { self->HardClose(); });
  }

 private:
  enum class Phase { kHello, kHelloPending, kData };

  // ------------------------------------------------------------ state ---

  // Decides what to do next; called after every event.
  void Pump() {
    if (closed_ || closing_ || handshaking_) return;
    const bool finishing = eof_ || stop_reading_;
    switch (phase_) {
      case Phase::kHello:
        if (finishing) return BeginClose();
        if (!reading_) StartRead();
        return;
      case Phase::kHelloPending:
        return;
      case Phase::kData:
        break;
    }
    if (!fatal_ && !in_flight_ && !retry_armed_) {
      if (!pending_.samples.empty()) {
        SubmitPending();
      } else if (!pending_.errors.empty() || (finishing && processed_lines_ > submitted_lines_)) {
        FlushUncommitted();
      }
    }
    // While storage fails, nothing more is read until the kept batch commits:
    // what a connection holds stays bounded by max_pending_samples.
    if (!finishing && !reading_ && !retry_armed_ && storage_backoff_.count() == 0 &&
        pending_.size() < state_.options.max_pending_samples &&
        queued_bytes_ < kMaxQueuedOutputBytes) {
      StartRead();
    }
    const bool pending_empty = pending_.size() == 0;
    if (finishing && !reading_ && !in_flight_ && !retry_armed_ && (fatal_ || pending_empty)) {
      BeginClose();
    }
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
    if (phase_ == Phase::kData) ArmReadTimer(state_.options.idle_timeout);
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
    if (phase_ == Phase::kData) DisarmReadTimer();
    if (closing_) {  // the read was cancelled for the close
      if (!writing_) FinishClose();
      return;
    }
    if (n > 0) Consume(std::string_view(rbuf_.data(), n));
    if (ec && ec != net::error::operation_aborted) {
      // EOF or a read error: no more input; a partial last line is dropped.
      // (operation_aborted: we stopped reading, stop_reading_ is set.)
      if (ec != net::error::eof) spdlog::debug("ingest {}: read failed: {}", peer_, ec.message());
      eof_ = true;
      partial_.clear();
    }
    if (closing_ && !reading_ && !writing_) return FinishClose();
    Pump();
  }

  void Consume(std::string_view data) {
    if (phase_ == Phase::kData) return ConsumeData(data);
    if (phase_ == Phase::kHelloPending) {  // cannot happen: no reads then
      carry_.append(data);
      return;
    }
    const std::size_t nl = data.find('\n');
    if (nl == std::string_view::npos) {
      partial_.append(data);
      if (partial_.size() > kMaxHelloBytes + 1) {
        RefuseHello("hello longer than " + std::to_string(kMaxHelloBytes) + " bytes");
      }
      return;
    }
    partial_.append(data.substr(0, nl));
    carry_.assign(data.substr(nl + 1));
    std::string line = std::move(partial_);
    partial_.clear();
    processed_lines_ = submitted_lines_ = 1;
    DisarmReadTimer();
    LeaveAwaitingHello();
    HandleHello(StripCr(line));
  }

  void ConsumeData(std::string_view data) {
    while (!data.empty()) {
      const std::size_t nl = data.find('\n');
      if (nl == std::string_view::npos) {
        if (!discarding_) {
          partial_.append(data);
          // +1: a CR before the newline does not count.
          if (partial_.size() > kMaxSampleLineBytes + 1) {
            discarding_ = true;
            partial_.clear();
          }
        }
        return;
      }
      const std::int64_t line_no = ++processed_lines_;
      if (discarding_) {
        discarding_ = false;
        pending_.errors.push_back({line_no, OverlongLineError()});
      } else if (partial_.empty()) {
        HandleLine(line_no, StripCr(data.substr(0, nl)));
      } else {
        partial_.append(data.substr(0, nl));
        HandleLine(line_no, StripCr(partial_));
        partial_.clear();
      }
      data.remove_prefix(nl + 1);
    }
  }

  void HandleLine(std::int64_t line_no, std::string_view line) {
    Sample s;
    ParsedLine p = ParseSampleLine(line, s);
    switch (p.kind) {
      case LineKind::kSample:
        pending_.samples.push_back(s);
        pending_.lines.push_back(line_no);
        break;
      case LineKind::kSkip:
        break;
      case LineKind::kError:
        pending_.errors.push_back({line_no, std::move(p.error)});
        break;
    }
  }

  // ------------------------------------------------------------ hello ---

  // The hello deadline: hello_timeout, or read_timeout if shorter.
  std::chrono::milliseconds HelloTimeout() const {
    return std::min(state_.options.hello_timeout, state_.options.limits.read_timeout);
  }

  // The hello line arrived: no longer counted against max_pending_hellos.
  void LeaveAwaitingHello() {
    std::lock_guard lock(state_.mu);
    if (awaiting_) state_.awaiting_hello.erase(seq_);
    awaiting_ = false;
  }

  void HandleHello(std::string_view line) {
    core::Result<Hello> hello = ParseHello(line);
    if (!hello) return RefuseHello(hello.error().message);
    if (AuthFailureLimiter* limiter = state_.options.auth_limiter.get()) {
      if (auto wait = limiter->Blocked(address_)) {
        return RefuseHello("too many failed authentications from this address", wait->count());
      }
    }
    phase_ = Phase::kHelloPending;
    auto outcome = std::make_shared<HelloOutcome>();
    IngestWriter::Apply apply = [h = std::move(hello).value(), outcome](Store& store) {
      CheckHello(store, h, *outcome);
    };
    IngestWriter::Done done = [self = shared_from_this(), outcome](const Status& commit) {
      net::post(self->strand_, [self, outcome, commit] { self->OnHelloDone(*outcome, commit); });
    };
    SubmitHello(std::move(apply), std::move(done));
  }

  void SubmitHello(IngestWriter::Apply apply, IngestWriter::Done done) {
    if (closed_) return;
    if (state_.Submit(apply, done, 0)) return;
    // Writer queue full (or stopping): retry unless the server is going down.
    if (state_.stopping.load()) return RefuseHello("server shutting down", kHelloRetryMs);
    retry_timer_.expires_after(kSubmitRetry);
    retry_timer_.async_wait([self = shared_from_this(), apply = std::move(apply),
                             done = std::move(done)](const error_code& ec) mutable {
      if (ec) return;
      self->SubmitHello(std::move(apply), std::move(done));
    });
  }

  // On the writer thread, inside the group transaction.
  static void CheckHello(Store& store, const Hello& h, HelloOutcome& out) {
    StoreReader& reader = store.reader();
    std::int64_t run_id = 0;
    if (h.run) {
      auto ok = reader.CheckRunToken(*h.run, h.token);
      if (!ok) return void(out.failed = ok.error());
      // One message for a wrong token and an unknown run: ids cannot be probed.
      if (!*ok) {
        out.bad_token = true;
        return void(out.refused = "unknown run or wrong token");
      }
      auto run = reader.GetRun(*h.run);
      if (!run) return void(out.failed = run.error());
      if (run->status != RunStatus::kActive) {
        out.refused = "run " + std::to_string(*h.run) + " is " +
                      std::string(RunStatusName(run->status)) + ", not active";
        return;
      }
      run_id = *h.run;
    } else {
      auto ok = reader.CheckTableToken(h.table, h.token);
      if (!ok) return void(out.failed = ok.error());
      if (!*ok) {
        out.bad_token = true;
        return void(out.refused = "unknown table or wrong token");
      }
      auto id = store.OpenOrResumeRun(h.table, h.gyro, &out.created);
      if (!id) return void(out.failed = id.error());
      run_id = *id;
    }
    auto last = reader.LastSampleTime(run_id);
    if (!last) return void(out.failed = last.error());
    out.last_t = *last;
    if (h.gaps) {
      auto g = reader.ListGaps(run_id, kMaxHelloGaps);
      if (!g) return void(out.failed = g.error());
      HelloGaps hg;
      hg.first_t = g->first_t;
      for (const Gap& x : g->gaps) hg.gaps.emplace_back(x.from_s, x.to_s);
      hg.complete = !g->truncated;
      if (g->truncated) hg.through_t = g->complete_through_t;
      out.gaps = std::move(hg);
    }
    out.run = run_id;
  }

  void OnHelloDone(const HelloOutcome& outcome, const Status& commit) {
    if (closed_) return;
    // A failure of the store is temporary for the client: it is told to come
    // back, never that its hello is wrong. Anything else (an invalid gyro
    // serial, say) is final, with the reason.
    if (!commit || outcome.failed) {
      const core::Error& e = !commit ? commit.error() : *outcome.failed;
      spdlog::error("ingest {}: hello failed: {}", peer_, e.message);
      if (IsStorageFailure(e))
        return RefuseHello("storage unavailable: " + e.message, kHelloRetryMs);
      return RefuseHello(e.message);
    }
    if (outcome.bad_token && state_.options.auth_limiter) {
      state_.options.auth_limiter->Failure(address_);
    }
    if (outcome.refused || !outcome.run) return RefuseHello(outcome.refused.value_or("refused"));
    run_id_ = *outcome.run;
    spdlog::info("ingest {}: streaming into run {}{}", peer_, run_id_,
                 outcome.created ? " (created)" : "");
    Send(FormatHelloOk(run_id_, outcome.last_t, outcome.gaps ? &*outcome.gaps : nullptr));
    phase_ = Phase::kData;
    std::string rest = std::move(carry_);
    carry_.clear();
    ConsumeData(rest);
    Pump();
  }

  void RefuseHello(const std::string& reason, std::optional<std::int64_t> retry_ms = std::nullopt) {
    if (state_.metrics != nullptr) state_.metrics->ingest_hello_refused.Inc();
    spdlog::info("ingest {}: hello refused: {}", peer_, reason);
    Send(FormatHelloRefused(reason, retry_ms));
    stop_reading_ = true;
    fatal_ = true;
    if (reading_) StopReading();
    BeginClose();
  }

  // ------------------------------------------------------------ batches ---

  void SubmitPending() {
    auto job = std::make_shared<InsertJob>();
    job->submitted_before = submitted_lines_;
    job->batch = std::move(pending_);
    pending_ = Batch{};
    job->batch.last_line = processed_lines_;
    const std::size_t n = job->batch.samples.size();
    const std::int64_t run_id = run_id_;
    const bool queued = state_.Submit(
        [job, run_id](Store& store) {
          job->result.emplace(
              store.InsertSamples(run_id, std::span<const Sample>(job->batch.samples)));
        },
        [self = shared_from_this(), job, run_id](const Status& commit) {
          const auto& on_committed = self->state_.options.on_committed;
          if (commit && on_committed && job->result && *job->result &&
              (*job->result)->accepted > 0) {
            on_committed(run_id);
          }
          net::post(self->strand_, [self, job, commit] { self->OnBatchDone(*job, commit); });
        },
        n);
    if (!queued) {
      // Writer queue full: keep the batch, stop reading, retry shortly.
      pending_ = std::move(job->batch);
      retry_armed_ = true;
      retry_timer_.expires_after(kSubmitRetry);
      retry_timer_.async_wait([self = shared_from_this()](const error_code& ec) {
        self->retry_armed_ = false;
        if (!ec) self->Pump();
      });
      return;
    }
    in_flight_ = true;
    submitted_lines_ = processed_lines_;
  }

  struct InsertJob {
    Batch batch;
    std::int64_t submitted_before = 0;  // submitted_lines_ before this batch
    std::optional<core::Result<InsertResult>> result;
  };

  void OnBatchDone(InsertJob& job, const Status& commit) {
    in_flight_ = false;
    if (closed_) return;
    Batch& b = job.batch;
    std::optional<core::Error> failure;
    if (!commit) {
      failure = commit.error();
    } else if (!job.result) {
      failure = core::Error{core::ErrorCode::kInternal, "write did not run"};
    } else if (!*job.result) {
      failure = job.result->error();
    }
    if (failure) {
      // A failure of the store is retried, never rejected per line; anything
      // else (the run finished or gone, a corrupt block) is final.
      if (IsStorageFailure(*failure)) return RetryBatch(job, *failure);
      return FailBatch(b, failure->message);
    }
    storage_backoff_ = std::chrono::milliseconds(0);
    const InsertResult& res = job.result->value();
    std::vector<LineError> errors = std::move(b.errors);
    for (const auto* list : {&res.invalid, &res.conflicts}) {
      for (const RejectedSample& x : *list) errors.push_back({b.lines.at(x.index), x.reason});
    }
    std::sort(errors.begin(), errors.end(),
              [](const LineError& x, const LineError& y) { return x.line < y.line; });
    if (state_.metrics != nullptr) {
      state_.metrics->samples_accepted.Inc(static_cast<std::uint64_t>(res.accepted));
      state_.metrics->samples_duplicate.Inc(static_cast<std::uint64_t>(res.duplicates));
      state_.metrics->samples_rejected.Inc(errors.size());
    }
    count_ += res.accepted + res.duplicates;
    if (res.newest_t_s && (!newest_t_ || *res.newest_t_s > *newest_t_)) newest_t_ = res.newest_t_s;
    SendErrorsAndAck(errors, b.last_line);
    Pump();
  }

  // Syntax errors with no samples to commit: reported at once, with an ack
  // that only advances `lines`.
  void FlushUncommitted() {
    std::vector<LineError> errors = std::move(pending_.errors);
    pending_ = Batch{};
    if (state_.metrics != nullptr) state_.metrics->samples_rejected.Inc(errors.size());
    submitted_lines_ = processed_lines_;
    SendErrorsAndAck(errors, processed_lines_);
  }

  void SendErrorsAndAck(const std::vector<LineError>& errors, std::int64_t lines) {
    std::string out;
    for (const LineError& e : errors) out += FormatLineError(e.error, e.line) + "\n";
    out += FormatAck(newest_t_, count_, lines);
    Send(std::move(out));
  }

  // The batch met a storage failure: nothing of it was stored. It goes back
  // in front of the lines read while it was in flight, the client is told
  // {"busy":…}, reading stops until it commits (Pump), and it is submitted
  // again after a backoff — until it commits or the connection ends, its
  // lines unacked (the client resends them on its next connection).
  void RetryBatch(InsertJob& job, const core::Error& e) {
    Batch b = std::move(job.batch);
    const auto append = [](auto& to, auto& from) {
      to.insert(to.end(), std::make_move_iterator(from.begin()),
                std::make_move_iterator(from.end()));
    };
    append(b.samples, pending_.samples);
    append(b.lines, pending_.lines);
    append(b.errors, pending_.errors);
    pending_ = std::move(b);
    submitted_lines_ = job.submitted_before;
    storage_backoff_ = storage_backoff_.count() == 0
                           ? kStorageRetryInitial
                           : std::min(storage_backoff_ * 2, kStorageRetryMax);
    spdlog::warn("ingest {}: run {}: {} samples not stored yet ({}); retrying in {} ms", peer_,
                 run_id_, pending_.samples.size(), e.message, storage_backoff_.count());
    Send(
        FormatBusy((IsStorageFailure(e) ? "storage unavailable: " : "not stored yet: ") + e.message,
                   storage_backoff_.count()));
    retry_armed_ = true;
    retry_timer_.expires_after(storage_backoff_);
    retry_timer_.async_wait([self = shared_from_this()](const error_code& ec) {
      self->retry_armed_ = false;
      if (!ec) self->Pump();
    });
  }

  // The batch cannot be stored (the run is not active any more, or gone):
  // every one of its lines gets an error line, then the connection closes.
  void FailBatch(const Batch& b, const std::string& why) {
    spdlog::warn("ingest {}: run {}: batch of {} samples not stored: {}", peer_, run_id_,
                 b.samples.size(), why);
    const std::string error = "not stored: " + why;
    std::vector<LineError> all = b.errors;
    for (std::int64_t line : b.lines) all.push_back({line, error});
    std::sort(all.begin(), all.end(),
              [](const LineError& x, const LineError& y) { return x.line < y.line; });
    std::string out;
    for (const LineError& e : all) out += FormatLineError(e.error, e.line) + "\n";
    if (!out.empty()) out.pop_back();
    if (!out.empty()) Send(std::move(out));
    fatal_ = true;
    pending_ = Batch{};
    StopReading();
    Pump();
  }

  // ------------------------------------------------------------ writing ---

  // Queues `text` plus a newline.
  void Send(std::string text) {
    text.push_back('\n');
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
    if (phase_ == Phase::kData) {
      spdlog::info("ingest {}: run {}: closing after {} samples, {} lines", peer_, run_id_, count_,
                   submitted_lines_);
    }
    if (stream_.is_tls()) return CloseTls();
    error_code ec;
    stream_.next_layer().shutdown(tcp::socket::shutdown_send, ec);
    if (eof_ || ec) return HardClose();
    // Discard input until the client closes too (or the linger time ends),
    // so that unread input does not turn the close into a reset.
    lingering_ = true;
    ArmReadTimer(kLinger);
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
    ArmReadTimer(kLinger);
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
    read_timer_.cancel();
    write_timer_.cancel();
    retry_timer_.cancel();
  }

  // ------------------------------------------------------------ timers ---

  void ArmReadTimer(std::chrono::milliseconds after) {
    const std::uint64_t gen = ++timer_gen_;
    read_timer_.expires_after(after);
    read_timer_.async_wait([self = shared_from_this(), gen](const error_code& ec) {
      if (ec || gen != self->timer_gen_ || self->closed_) return;
      self->OnReadTimeout();
    });
  }

  void DisarmReadTimer() {
    ++timer_gen_;
    read_timer_.cancel();
  }

  void OnReadTimeout() {
    if (lingering_) return HardClose();
    if (handshaking_) {
      spdlog::info("ingest {}: no TLS handshake within {} ms; closing", peer_,
                   state_.options.limits.read_timeout.count());
      return HardClose();
    }
    if (phase_ == Phase::kHello) {
      spdlog::info("ingest {}: no hello within {} ms; closing", peer_, HelloTimeout().count());
      return RefuseHello("timeout waiting for the hello");
    }
    if (phase_ == Phase::kData && reading_) {
      spdlog::info("ingest {}: run {}: idle for {} ms; closing", peer_, run_id_,
                   state_.options.idle_timeout.count());
      StopReading();
    }
  }

  const std::string address_;  // client IP address ("" unknown)
  std::uint64_t seq_ = 0;      // accept order (key in awaiting_hello)
  bool awaiting_ = false;      // in state_.awaiting_hello (guarded by state_.mu)
  MaybeTlsStream<tcp::socket> stream_;
  net::any_io_executor strand_;
  net::steady_timer read_timer_;                  // hello deadline, idle timeout, linger
  net::steady_timer write_timer_;                 // per-write timeout
  net::steady_timer retry_timer_;                 // writer queue full, storage failing
  std::chrono::milliseconds storage_backoff_{0};  // 0 while storage works
  IngestState& state_;
  std::string peer_;

  std::array<char, kReadChunkBytes> rbuf_{};
  std::string partial_;      // current incomplete line (≤ limit + 1 bytes)
  std::string carry_;        // bytes after the hello, read before it was answered
  bool discarding_ = false;  // skipping an overlong line up to its newline

  Phase phase_ = Phase::kHello;
  bool reading_ = false;
  bool writing_ = false;
  bool eof_ = false;           // no more input (client EOF or read error)
  bool stop_reading_ = false;  // shutdown, idle timeout or fatal error
  bool fatal_ = false;         // close without committing more
  bool closing_ = false;       // writing the last messages
  bool lingering_ = false;     // send side shut down, discarding input
  bool closed_ = false;
  bool handshaking_ = false;      // TLS handshake in progress
  bool tls_established_ = false;  // handshake done, no TLS shutdown begun
  bool in_flight_ = false;        // an InsertSamples job is queued or running
  bool retry_armed_ = false;
  std::uint64_t timer_gen_ = 0;
  std::uint64_t write_gen_ = 0;

  std::int64_t run_id_ = 0;
  Batch pending_;
  std::int64_t processed_lines_ = 0;  // complete lines read
  std::int64_t submitted_lines_ = 0;  // lines handed to a job or answered
  std::int64_t count_ = 0;            // accepted + duplicates, committed
  std::optional<double> newest_t_;    // newest committed t

  std::deque<std::string> outq_;
  std::string wbuf_;  // the write in progress
  std::size_t queued_bytes_ = 0;
};

struct IngestServer::Impl {
  IngestState state;
  std::mutex stop_mu;  // serialises Shutdown
  bool started = false;
  bool stopped = false;
  // Destroyed before `state` (reverse declaration order).
  net::io_context ioc;
  std::optional<net::executor_work_guard<net::io_context::executor_type>> work;
  tcp::acceptor acceptor{net::make_strand(ioc)};
  std::vector<std::thread> threads;

  explicit Impl(int threads_hint) : ioc(std::max(1, threads_hint)) {}

  void DoAccept() {
    acceptor.async_accept(net::make_strand(ioc), [this](const error_code& ec, tcp::socket s) {
      OnAccept(ec, std::move(s));
    });
  }

  void OnAccept(const error_code& ec, tcp::socket socket) {
    if (ec == net::error::operation_aborted || !acceptor.is_open()) return;
    if (!ec) {
      if (state.stopping.load()) return;  // socket closes here
      // Admission (see ingest/ingest_server.h): the per-address cap, then
      // the total and the awaiting-hello caps, which a newcomer may meet by
      // displacing the oldest connection still waiting for its hello.
      std::string remote;
      {
        error_code rec;
        const tcp::endpoint peer = socket.remote_endpoint(rec);
        if (!rec) {
          auto a = peer.address();
          if (a.is_v6() && a.to_v6().is_v4_mapped()) {
            a = net::ip::make_address_v4(net::ip::v4_mapped, a.to_v6());
          }
          remote = a.to_string();
        }
      }
      const IngestServerOptions& o = state.options;
      bool refuse = false;
      std::shared_ptr<Connection> evict;
      {
        std::lock_guard lock(state.mu);
        auto it = state.per_address.find(remote);
        const std::size_t from_address = it == state.per_address.end() ? 0 : it->second;
        if (o.limits.max_connections_per_address > 0 &&
            from_address >= o.limits.max_connections_per_address) {
          refuse = true;
        } else if (state.sessions.size() >= o.limits.max_connections ||
                   state.awaiting_hello.size() >= o.max_pending_hellos) {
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
        if (state.metrics != nullptr) state.metrics->ingest_connections_refused.Inc();
        evict->Evict();
      }
      if (refuse) {
        if (state.metrics != nullptr) state.metrics->ingest_connections_refused.Inc();
        error_code wec;
        socket.non_blocking(true, wec);
        // Over TLS the plain refusal would be noise: the connection just closes.
        if (!state.options.tls) socket.write_some(net::buffer(RefusedLine()), wec);
        socket.shutdown(tcp::socket::shutdown_send, wec);
        socket.close(wec);
      } else {
        std::make_shared<Connection>(std::move(socket), state, std::move(remote))->Start();
      }
    } else {
      spdlog::warn("ingest: accept failed: {}", ec.message());
    }
    DoAccept();
  }

  std::vector<std::shared_ptr<Connection>> Live() {
    std::vector<std::shared_ptr<Connection>> live;
    std::lock_guard lock(state.mu);
    for (auto& [ptr, weak] : state.sessions) {
      if (auto c = weak.lock()) live.push_back(std::move(c));
    }
    return live;
  }
};

IngestServer::IngestServer(IngestServerOptions options, IngestWriter* writer, Metrics* metrics)
    : impl_(std::make_unique<Impl>(options.io_threads)) {
  impl_->state.options = std::move(options);
  impl_->state.writer = writer;
  impl_->state.metrics = metrics;
}

IngestServer::~IngestServer() {
  Shutdown(std::chrono::milliseconds(0));
  // Completions of jobs still queued at the writer post to `ioc`: wait for
  // them before it goes away.
  std::unique_lock lock(impl_->state.mu);
  impl_->state.changed.wait(lock, [this] { return impl_->state.jobs_in_flight == 0; });
}

core::Result<ListenAddress> IngestServer::Start() {
  Impl& m = *impl_;
  const ListenAddress& listen = m.state.options.listen;
  error_code ec;
  const auto address =
      net::ip::make_address(listen.host == "localhost" ? "127.0.0.1" : listen.host, ec);
  const auto fail = [&](const char* what) {
    return core::Error{core::ErrorCode::kListenFailed,
                       std::string(what) + " " + FormatListenAddress(listen) + ": " + ec.message()};
  };
  if (ec) return fail("bad address");
  const tcp::endpoint endpoint(address, listen.port);
  m.acceptor.open(endpoint.protocol(), ec);
  if (ec) return fail("cannot open");
  m.acceptor.set_option(net::socket_base::reuse_address(true), ec);
  m.acceptor.bind(endpoint, ec);
  if (ec) return fail("cannot bind");
  m.acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec) return fail("cannot listen on");
  const tcp::endpoint bound = m.acceptor.local_endpoint(ec);
  if (ec) return fail("cannot read address of");
  m.work.emplace(m.ioc.get_executor());
  net::dispatch(m.acceptor.get_executor(), [&m] { m.DoAccept(); });
  const int n = std::max(1, m.state.options.io_threads);
  for (int i = 0; i < n; ++i) m.threads.emplace_back([&m] { m.ioc.run(); });
  m.started = true;
  return ListenAddress{bound.address().to_string(), bound.port()};
}

void IngestServer::Shutdown(std::chrono::milliseconds drain) {
  Impl& m = *impl_;
  std::lock_guard stop_lock(m.stop_mu);
  if (m.stopped) return;
  m.stopped = true;
  m.state.stopping.store(true);
  if (m.started) {
    std::promise<void> closed;
    net::post(m.acceptor.get_executor(), [&m, &closed] {
      error_code ec;
      m.acceptor.close(ec);
      closed.set_value();
    });
    closed.get_future().wait();
    for (auto& c : m.Live()) c->NotifyShutdown();
    bool drained;
    {
      std::unique_lock lock(m.state.mu);
      drained = m.state.changed.wait_for(lock, drain, [&m] { return m.state.sessions.empty(); });
      if (!drained) {
        spdlog::warn("ingest: {} connection(s) still open after the drain period; dropping",
                     m.state.sessions.size());
      }
    }
    if (!drained) {
      for (auto& c : m.Live()) c->Abort();
      // Let the aborts run (bounded: they do not wait for anything).
      std::unique_lock lock(m.state.mu);
      m.state.changed.wait_for(lock, std::chrono::milliseconds(200),
                               [&m] { return m.state.sessions.empty(); });
    }
  }
  m.work.reset();
  m.ioc.stop();
  for (std::thread& t : m.threads) t.join();
  m.threads.clear();
}

std::size_t IngestServer::live_connections() const {
  std::lock_guard lock(impl_->state.mu);
  return impl_->state.sessions.size();
}

}  // namespace servodrift::server
