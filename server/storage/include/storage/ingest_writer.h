// The one writer of the service: a thread that owns the
// Store (its writer connection) and applies every write — sample batches
// from HTTP and TCP, table/run creation, fits — in group transactions.
//
// Group commit: the thread takes everything queued (up to max_batch_jobs),
// applies it in one BEGIN IMMEDIATE … COMMIT, and only then fires each job's
// completion with the COMMIT's status. A job waits at most for the commit in
// progress plus its own, never an artificial delay (well under the 50 ms
// bound at the target load; see metrics commit_latency).
//
// The queue is bounded in jobs and in samples: TrySubmit refuses (returns
// false) when full, and the caller answers 503 + Retry-After (HTTP) or stops
// reading (TCP), so memory never grows without bound.
//
// Storage failures (a full disk, an I/O error, a busy or corrupt database:
// IsStorageFailure in storage/sqlite.h) are never final for the data. A
// failed BEGIN or COMMIT fails every job of the group with that error; a
// failure met inside a job (its own savepoint rolled back) is that job's
// result. Either way the callers answer "retry" — TCP: the batch is kept and
// retried with backoff, the client told {"busy":…} (wire/ingest_protocol.h);
// HTTP: 503 storage_unavailable with Retry-After — and nothing is acked. If
// SQLite rolls back the whole group transaction after such an error, the
// jobs still to run are not run in autocommit: they fail with the error too.
// The writer is then *degraded* (health(), /readyz, the storage_degraded
// gauge, storage_errors_total by kind) until a group that writes commits
// without any storage failure; while degraded and idle it commits a probe write
// (Store::Probe) every probe_interval, so it recovers by itself when space
// returns even when no client is writing.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "storage/run_activity.h"
#include "storage/sqlite.h"
#include "storage/store.h"

namespace servodrift::server {

struct Metrics;

struct IngestWriterOptions {
  std::size_t max_queued_jobs = 4096;
  std::size_t max_queued_samples = 4'000'000;  // ≈ 100 MB of Sample structs
  std::size_t max_batch_jobs = 1024;           // jobs per group transaction
  // While degraded and idle: how often to try a probe write.
  std::chrono::milliseconds probe_interval{1000};
};

// The writer's view of storage (IngestWriter::health).
struct StorageHealth {
  bool degraded = false;
  std::string kind;            // StorageFailureKind of the latest failure ("full", ...)
  std::string reason;          // its message
  double since_s = 0;          // Unix seconds when the writer became degraded
  std::uint64_t failures = 0;  // storage failures met since start
};

class IngestWriter {
 public:
  // Runs on the writer thread inside the open group transaction. Keep its
  // results in captured state; exceptions are caught and logged (the job's
  // completion then sees the commit status only, so record failure in the
  // captured state before throwing, or don't throw).
  using Apply = std::function<void(Store& store)>;
  // Runs on the writer thread after COMMIT (or after the commit failed and
  // was rolled back: `commit` holds the error). Must not block.
  using Done = std::function<void(const Status& commit)>;

  // Takes ownership of `store` and starts the writer thread. `metrics`
  // (optional) must outlive the writer.
  explicit IngestWriter(std::unique_ptr<Store> store, Metrics* metrics = nullptr,
                        IngestWriterOptions options = {});
  // Stop().
  ~IngestWriter();
  IngestWriter(const IngestWriter&) = delete;
  IngestWriter& operator=(const IngestWriter&) = delete;

  // Queues a job carrying `samples` samples (for the sample bound). Returns
  // false, without queuing, when the queue is full or the writer is
  // stopping. Thread-safe.
  bool TrySubmit(Apply apply, Done done, std::size_t samples = 0);

  // Runs `fn` on the calling thread with exclusive use of the Store, between
  // group transactions (blocks while one is being applied). For reads of an
  // in-memory database, which has no second connection. Thread-safe; must
  // not be called from the writer thread (a Done or Apply).
  void WithStore(const std::function<void(Store&)>& fn);

  // Stops accepting jobs, applies and commits everything already queued,
  // fires its completions, joins the thread. Idempotent.
  void Stop();

  std::size_t queued_jobs() const;

  // Thread-safe snapshot; degraded() is the cheap check for a request path.
  StorageHealth health() const;
  bool degraded() const { return degraded_.load(std::memory_order_acquire); }

  // Advances after every group transaction (committed or rolled back), before
  // its completions fire. So if a reader reads generation() == g before a
  // database read and later still sees g, nothing was written in between:
  // what it built from that read is still current (the API's response cache).
  std::uint64_t generation() const { return generation_.load(std::memory_order_acquire); }
  const std::string& db_path() const { return path_; }

  // The recent committed sample batches per run (storage/run_activity.h),
  // recorded after each COMMIT. Thread-safe.
  const RunActivity& activity() const { return activity_; }

 private:
  struct Job {
    Apply apply;
    Done done;
    std::size_t samples = 0;
    std::chrono::steady_clock::time_point enqueued;
  };
  void Loop();
  // Runs one group transaction over `batch`; returns the status every job's
  // Done gets.
  Status ApplyGroup(std::vector<Job>& batch);
  // The degraded writer's recovery probe (Store::Probe in a transaction).
  void Probe();
  // Records the outcome of a group or probe (writer thread): degraded when
  // it met a storage failure, healthy again when it committed a write.
  void NoteOutcome(const Status& commit, std::uint64_t failures_before, bool probe, bool wrote);

  std::unique_ptr<Store> store_;
  std::string path_;
  Metrics* metrics_;
  IngestWriterOptions options_;
  mutable std::mutex mu_;  // guards queue_, queued_samples_, stopping_
  std::condition_variable cv_;
  std::deque<Job> queue_;
  std::size_t queued_samples_ = 0;
  bool stopping_ = false;
  std::atomic<std::uint64_t> generation_{0};
  std::atomic<bool> degraded_{false};
  mutable std::mutex health_mu_;  // guards health_
  StorageHealth health_;
  std::mutex store_mu_;  // held while a group transaction is applied
  RunActivity activity_;
  std::thread thread_;
};

}  // namespace servodrift::server
