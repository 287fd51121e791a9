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
#include <thread>

#include "storage/sqlite.h"
#include "storage/store.h"

namespace servodrift::server {

struct Metrics;

struct IngestWriterOptions {
  std::size_t max_queued_jobs = 4096;
  std::size_t max_queued_samples = 4'000'000;  // ≈ 100 MB of Sample structs
  std::size_t max_batch_jobs = 1024;           // jobs per group transaction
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

  // Advances after every group transaction (committed or rolled back), before
  // its completions fire. So if a reader reads generation() == g before a
  // database read and later still sees g, nothing was written in between:
  // what it built from that read is still current (the API's response cache).
  std::uint64_t generation() const { return generation_.load(std::memory_order_acquire); }
  const std::string& db_path() const { return path_; }

 private:
  struct Job {
    Apply apply;
    Done done;
    std::size_t samples = 0;
    std::chrono::steady_clock::time_point enqueued;
  };
  void Loop();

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
  std::mutex store_mu_;  // held while a group transaction is applied
  std::thread thread_;
};

}  // namespace servodrift::server
