// The TCP ingest protocol of one connection as a state machine without a
// socket (server/ARCHITECTURE.md, "The life of one sample"): hello, framing,
// line numbers, over-long lines, batching, acks after the commit, retries.
// The wire protocol is wire/ingest_protocol.h; the Asio connection of
// ingest/ingest_server.cc is a thin adapter that feeds it the bytes it reads
// and the events of its timers and writer jobs, and carries out what it asks.
//
// Every call is an event and returns the IngestActions it causes: bytes to
// send, a hello to check or a batch to store (each as one IngestWriter job
// whose completion comes back as OnHelloChecked / OnBatchDone), timers to arm
// or cancel, counts for the metrics. Between events the transport asks
// WantsInput() (read more, if its own output queue allows) and close() (end
// the connection once what was sent is written). Not thread-safe: the
// adapter calls it on its connection's strand only.
//
// The protocol, as the adapter's clients see it (ingest/ingest_server.h):
//  * Hello (line 1) within hello_timeout (kHello timer) and kMaxHelloBytes.
//    A parsed hello goes to the writer (check_hello); its answer
//    {"ok":true,...} is sent only after that job's COMMIT. Refusals (a bad
//    hello, a blocked address, a refused check, a timeout, an eviction) are
//    sent and the connection closes.
//  * Data: lines are numbered from the hello (line 1) and parsed
//    (ParseSampleLine) into the pending batch. One batch is in flight at a
//    time; while it is, input is wanted until the pending batch holds
//    max_pending_samples lines (samples + bad lines). After the batch's
//    COMMIT its error lines are sent in line order, then one ack
//    (count, lines). Bad lines with no samples to commit are answered at
//    once, with an ack that advances `lines` only.
//  * A sample line over kMaxSampleLineBytes becomes an error line and is
//    skipped up to its newline (never buffered beyond the limit).
//  * End of input, a shutdown or the idle timeout (kIdle, idle_timeout with
//    no input while a read waits): pending complete lines are committed and
//    acked, then close. A last line without its newline is not stored.
//  * A storage failure (IsStorageFailure) keeps the batch, sends {"busy"},
//    stops input and retries it after a backoff (kRetry) until it commits;
//    any other failure answers every line of the batch with an error, sends
//    no ack and closes. Nothing uncommitted is ever acked.
#pragma once

#include <array>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"
#include "storage/sqlite.h"
#include "storage/store.h"
#include "wire/ingest_protocol.h"
#include "wire/sample.h"

namespace servodrift::server {

class AuthFailureLimiter;

// What a temporarily refused hello tells the client to wait.
inline constexpr std::int64_t kHelloRetryMs = 1000;
// Retry period when the writer queue is full.
inline constexpr std::chrono::milliseconds kSubmitRetry{5};
// Retry of a batch that met a storage failure: exponential backoff.
inline constexpr std::chrono::milliseconds kStorageRetryInitial{100};
inline constexpr std::chrono::milliseconds kStorageRetryMax{5000};

struct IngestSessionOptions {
  std::chrono::milliseconds hello_timeout{5'000};   // from the start
  std::chrono::milliseconds idle_timeout{600'000};  // data phase, no input
  std::size_t max_pending_samples = 8192;           // lines (samples + bad lines)
  // Failed-hello limit (net/auth_limiter.h), optional, must outlive the
  // session; `address` is the client's IP address it counts against.
  AuthFailureLimiter* auth_limiter = nullptr;
  std::string address;
  std::string peer = "?";  // address:port in log lines
};

// A syntax or storage error of one line.
struct LineError {
  std::int64_t line = 0;
  std::string error;
};

// Lines (submitted, last_line] of a connection, parsed: the samples and the
// bad lines. Skipped lines (blank, header) only advance last_line.
struct IngestBatch {
  std::vector<Sample> samples;
  std::vector<std::int64_t> lines;  // line number of each sample
  std::vector<LineError> errors;    // syntax errors, in line order
  std::int64_t last_line = 0;

  std::size_t size() const { return samples.size() + errors.size(); }
};

// What the hello's writer job found (CheckHello). Exactly one of run /
// refused / failed is set.
struct HelloCheck {
  std::optional<std::int64_t> run;
  std::optional<double> last_t;
  std::optional<HelloGaps> gaps;  // asked for by the hello ("gaps": true)
  bool created = false;
  std::optional<std::string> refused;  // reason sent to the client
  std::optional<core::Error> failed;   // storage or internal error (logged; client told to retry)
  bool bad_token = false;              // refused for its token (or an unknown run/table)
};

// Checks a hello against the store: by run — the run's token, the run must
// exist and be active; by table — the table's token, then OpenOrResumeRun.
// A wrong token and an unknown run (or table) get the same refusal, so ids
// cannot be probed. With h.gaps, the run's holes (StoreReader::ListGaps, at
// most kMaxHelloGaps). Runs on the writer thread inside the job's transaction.
// By table, a gyro serial the store does not know is refused (naming the
// known serials within edit distance 2) unless h.new_gyro or
// `auto_create_gyros`.
HelloCheck CheckHello(Store& store, const Hello& h, bool auto_create_gyros = false);

// Levenshtein distance of two byte strings, stopping early: any value above
// `cap` is returned as cap + 1.
std::size_t EditDistance(std::string_view a, std::string_view b, std::size_t cap);

// The session's timers; the transport keeps one of each.
enum class IngestTimer { kHello, kIdle, kRetry };
inline constexpr std::size_t kIngestTimers = 3;

struct IngestActions {
  // Server messages, each with its newline, in order.
  std::string send;
  // Run CheckHello(store, *check_hello) as a writer job, then
  // OnHelloChecked (or OnSubmitRefused if the queue is full).
  std::optional<Hello> check_hello;
  // Run store.InsertSamples(run_id(), submit->samples) as a writer job, then
  // OnBatchDone (or OnSubmitRefused). The batch is not touched by the
  // session until then.
  std::shared_ptr<const IngestBatch> submit;
  // Per IngestTimer: arm (after), cancel, or leave alone.
  struct TimerChange {
    enum class Kind { kNone, kArm, kCancel } kind = Kind::kNone;
    std::chrono::milliseconds after{0};
  };
  std::array<TimerChange, kIngestTimers> timers{};
  // For the metrics: samples committed (new, duplicate), lines rejected, a
  // hello refused.
  std::uint64_t samples_accepted = 0;
  std::uint64_t samples_duplicate = 0;
  std::uint64_t samples_rejected = 0;  // all rejected lines; of them:
  std::uint64_t samples_invalid = 0;   //   a value out of range
  std::uint64_t samples_conflict = 0;  //   another value at a stored time
  bool hello_refused = false;
  // Why, for the metrics (Metrics::ingest_hello_refused): "malformed",
  // "refused", "rate_limited", "timeout", "evicted", "storage", "shutdown",
  // "error".
  std::string_view hello_refused_reason;
  // A hello with a wrong token (Metrics::auth_failures "bad_token"), or one
  // refused by the failed-authentication limit ("rate_limited").
  bool auth_bad_token = false;
  bool auth_rate_limited = false;

  const TimerChange& timer(IngestTimer t) const { return timers[static_cast<std::size_t>(t)]; }
};

class IngestSession {
 public:
  explicit IngestSession(IngestSessionOptions options);

  // ------------------------------------------------------------ events ---

  // The connection is open: arms the hello deadline.
  IngestActions Start();
  // Bytes read (possibly none: a read that ended without data).
  IngestActions OnReceived(std::string_view bytes);
  // A read began (the transport waits for input): in the data phase, arms
  // the idle timeout.
  IngestActions OnReadStarted();
  // No more input (client EOF or a read error); a partial last line is dropped.
  IngestActions OnEof();
  // A timer armed by the session expired (a stale one must not be reported).
  IngestActions OnTimer(IngestTimer timer);
  // Server shutdown: stop input, finish what was received, close.
  IngestActions OnShutdown();
  // Room is needed for a newer connection: refused if still waiting for its
  // hello line (AwaitingHello), else nothing.
  IngestActions OnEvict();
  // The writer queue was full for the last check_hello / submit.
  // `server_stopping`: the server is going down (a hello is then refused).
  IngestActions OnSubmitRefused(bool server_stopping);
  // The hello job completed: its result and its COMMIT's status.
  IngestActions OnHelloChecked(const HelloCheck& check, const Status& commit);
  // The batch job completed: InsertSamples' result (nullopt: it did not run)
  // and the COMMIT's status.
  IngestActions OnBatchDone(const std::optional<core::Result<InsertResult>>& result,
                            const Status& commit);

  // ----------------------------------------------------------- queries ---

  // Whether the transport should read (and keep a read outstanding).
  bool WantsInput() const;
  // Input must stop (cancel an outstanding read): shutdown, idle timeout,
  // refusal or a failed batch. Sticky.
  bool InputStopped() const { return stop_input_; }
  // The client's input ended (OnEof).
  bool InputEnded() const { return eof_; }
  enum class Close {
    kNo,
    kNow,         // close, ignoring input still arriving (hello phases)
    kAfterInput,  // close once no read is outstanding (its bytes come first)
  };
  // Whether the connection should end once what was sent is written.
  Close close() const;
  // Still waiting for the hello line (counts against max_pending_hellos).
  bool AwaitingHello() const { return phase_ == Phase::kHello; }
  // Past the hello: streaming into run_id().
  bool streaming() const { return phase_ == Phase::kData; }
  std::int64_t run_id() const { return run_id_; }
  // Samples committed (new + duplicate) and lines answered so far.
  std::int64_t committed_count() const { return count_; }
  std::int64_t answered_lines() const { return submitted_lines_; }
  const IngestSessionOptions& options() const { return options_; }

 private:
  enum class Phase { kHello, kHelloPending, kData };

  bool finishing() const { return eof_ || stop_input_; }
  void Pump(IngestActions& a);
  void Send(IngestActions& a, std::string_view text);
  void Arm(IngestActions& a, IngestTimer t, std::chrono::milliseconds after);
  void Cancel(IngestActions& a, IngestTimer t);
  void StopInput() { stop_input_ = true; }
  void ConsumeHello(IngestActions& a, std::string_view data);
  void ConsumeData(std::string_view data);
  void HandleLine(std::int64_t line_no, std::string_view line);
  void HandleHello(IngestActions& a, std::string_view line);
  // `kind` is IngestActions::hello_refused_reason (a string constant).
  void RefuseHello(IngestActions& a, std::string_view kind, const std::string& reason,
                   std::optional<std::int64_t> retry_ms = std::nullopt);
  void SubmitPending(IngestActions& a);
  void FlushUncommitted(IngestActions& a);
  void SendErrorsAndAck(IngestActions& a, const std::vector<LineError>& errors, std::int64_t lines);
  void RetryBatch(IngestActions& a, const core::Error& e);
  void RequeueInFlight();
  void FailBatch(IngestActions& a, const std::string& why);

  IngestSessionOptions options_;
  Phase phase_ = Phase::kHello;
  std::array<bool, kIngestTimers> armed_{};  // what the transport has armed

  std::string partial_;         // current incomplete line (≤ limit + 1 bytes)
  std::string carry_;           // bytes after the hello, received before it was answered
  bool discarding_ = false;     // skipping an overlong line up to its newline
  std::optional<Hello> hello_;  // the hello being checked (kept for a resubmit)

  bool eof_ = false;          // no more input
  bool stop_input_ = false;   // shutdown, idle timeout or fatal error
  bool fatal_ = false;        // close without committing more
  bool refused_ = false;      // the hello was refused: close now
  bool retry_armed_ = false;  // kRetry armed for a batch (queue full or storage failing)
  std::chrono::milliseconds storage_backoff_{0};  // 0 while storage works

  std::int64_t run_id_ = 0;
  IngestBatch pending_;
  std::shared_ptr<IngestBatch> in_flight_;  // the batch of the job in flight
  std::int64_t in_flight_submitted_before_ = 0;
  std::int64_t processed_lines_ = 0;  // complete lines received
  std::int64_t submitted_lines_ = 0;  // lines handed to a job or answered
  std::int64_t count_ = 0;            // accepted + duplicates, committed
  std::optional<double> newest_t_;    // newest committed t
};

}  // namespace servodrift::server
