// The single writer thread with group commit (see storage/ingest_writer.h).
#include "storage/ingest_writer.h"

#include <spdlog/spdlog.h>

#include <exception>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "metrics/metrics.h"

namespace servodrift::server {

IngestWriter::IngestWriter(std::unique_ptr<Store> store, Metrics* metrics,
                           IngestWriterOptions options)
    : store_(std::move(store)),
      path_(store_->path()),
      metrics_(metrics),
      options_(options),
      thread_([this] { Loop(); }) {}

IngestWriter::~IngestWriter() { Stop(); }

bool IngestWriter::TrySubmit(Apply apply, Done done, std::size_t samples) {
  {
    std::lock_guard lock(mu_);
    if (stopping_ || queue_.size() >= options_.max_queued_jobs) return false;
    // One oversized job is let through on an empty queue so that it cannot
    // starve; otherwise the sample bound holds.
    if (!queue_.empty() && queued_samples_ + samples > options_.max_queued_samples) return false;
    queue_.push_back(
        Job{std::move(apply), std::move(done), samples, std::chrono::steady_clock::now()});
    queued_samples_ += samples;
    if (metrics_ != nullptr) metrics_->queue_depth.Set(static_cast<std::int64_t>(queue_.size()));
  }
  cv_.notify_one();
  return true;
}

void IngestWriter::WithStore(const std::function<void(Store&)>& fn) {
  std::lock_guard lock(store_mu_);
  fn(*store_);
}

void IngestWriter::Stop() {
  {
    std::lock_guard lock(mu_);
    if (stopping_ && !thread_.joinable()) return;
    stopping_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable() && thread_.get_id() != std::this_thread::get_id()) thread_.join();
}

std::size_t IngestWriter::queued_jobs() const {
  std::lock_guard lock(mu_);
  return queue_.size();
}

StorageHealth IngestWriter::health() const {
  std::lock_guard lock(health_mu_);
  return health_;
}

void IngestWriter::Loop() {
  std::vector<Job> batch;
  for (;;) {
    {
      std::unique_lock lock(mu_);
      const auto ready = [this] { return stopping_ || !queue_.empty(); };
      if (degraded()) {
        cv_.wait_for(lock, options_.probe_interval, ready);
      } else {
        cv_.wait(lock, ready);
      }
      if (queue_.empty()) {
        if (stopping_) return;  // stopping and drained
        lock.unlock();
        Probe();  // degraded and idle
        continue;
      }
      while (!queue_.empty() && batch.size() < options_.max_batch_jobs) {
        queued_samples_ -= queue_.front().samples;
        batch.push_back(std::move(queue_.front()));
        queue_.pop_front();
      }
      if (metrics_ != nullptr) metrics_->queue_depth.Set(static_cast<std::int64_t>(queue_.size()));
    }
    const Status commit = ApplyGroup(batch);
    generation_.fetch_add(1, std::memory_order_acq_rel);
    const auto now = std::chrono::steady_clock::now();
    if (metrics_ != nullptr) {
      metrics_->commit_latency.Observe(
          std::chrono::duration<double>(now - batch.front().enqueued).count());
    }
    for (Job& job : batch) {
      try {
        if (job.done) job.done(commit);
      } catch (const std::exception& e) {
        spdlog::error("writer: completion failed: {}", e.what());
      } catch (...) {
        spdlog::error("writer: completion failed with a non-standard exception");
      }
    }
    batch.clear();
  }
}

Status IngestWriter::ApplyGroup(std::vector<Job>& batch) {
  const StorageFailureTally& tally = ThreadStorageFailures();
  const std::uint64_t before = tally.count;
  const std::int64_t changes_before = store_->db().TotalChanges();
  Status commit = OkStatus();
  bool wrote = false;
  {
    std::lock_guard store_lock(store_mu_);
    core::Result<Transaction> tx = store_->Begin();
    // After a storage failure SQLite may roll back the whole transaction; the
    // jobs after it must not then run in autocommit, one commit each.
    const auto lost = [&]() -> std::optional<core::Error> {
      if (store_->db().InTransaction()) return std::nullopt;
      return tally.count > before ? tally.last
                                  : core::Error{core::ErrorCode::kSqliteBusy,
                                                "the group transaction was rolled back; retry"};
    };
    if (!tx) {
      commit = tx.error();
      spdlog::error("writer: BEGIN failed: {}", tx.error().message);
    } else {
      for (Job& job : batch) {
        if (auto e = lost()) {
          commit = *e;
          break;
        }
        try {
          job.apply(*store_);
        } catch (const std::exception& e) {
          spdlog::error("writer: job failed: {}", e.what());
        } catch (...) {
          spdlog::error("writer: job failed with a non-standard exception");
        }
      }
      if (commit) {
        if (auto e = lost()) commit = *e;
      }
      if (commit) {
        wrote = store_->db().TotalChanges() != changes_before;
        commit = tx.value().Commit();
        if (!commit) spdlog::error("writer: COMMIT failed: {}", commit.error().message);
      } else {
        spdlog::error("writer: group of {} jobs rolled back: {}", batch.size(),
                      commit.error().message);
      }
    }
    // What the group stored per run counts only once committed.
    std::vector<Store::StoredSamples> stored = store_->TakeStoredSamples();
    if (commit) {
      const double now_s = NowUnixSeconds();
      for (const Store::StoredSamples& x : stored) activity_.Record(x.run_id, x.samples, now_s);
    }
  }
  NoteOutcome(commit, before, /*probe=*/false, wrote);
  return commit;
}

void IngestWriter::Probe() {
  const std::uint64_t before = ThreadStorageFailures().count;
  Status s = OkStatus();
  {
    std::lock_guard store_lock(store_mu_);
    core::Result<Transaction> tx = store_->Begin();
    if (!tx) {
      s = tx.error();
    } else {
      s = store_->Probe();
      if (s) s = tx.value().Commit();
    }
  }
  NoteOutcome(s, before, /*probe=*/true, /*wrote=*/true);
}

void IngestWriter::NoteOutcome(const Status& commit, std::uint64_t failures_before, bool probe,
                               bool wrote) {
  const StorageFailureTally& tally = ThreadStorageFailures();
  const bool failed =
      (!commit && IsStorageFailure(commit.error())) || tally.count != failures_before;
  if (!failed) {
    // Only a commit that wrote shows that storage takes writes again.
    if (!degraded() || !commit || !wrote) return;
    std::lock_guard lock(health_mu_);
    spdlog::warn("writer: storage recovered after {:.1f} s ({})",
                 NowUnixSeconds() - health_.since_s, health_.reason);
    health_.degraded = false;
    degraded_.store(false, std::memory_order_release);
    if (metrics_ != nullptr) metrics_->storage_degraded.Set(0);
    return;
  }
  const core::Error& e = !commit && IsStorageFailure(commit.error()) ? commit.error() : tally.last;
  const std::string kind(StorageFailureKind(e));
  std::lock_guard lock(health_mu_);
  if (!health_.degraded) {
    spdlog::error("writer: storage failing ({}): {}; writes are retried, not acknowledged", kind,
                  e.message);
    health_.since_s = NowUnixSeconds();
  }
  health_.degraded = true;
  health_.kind = kind;
  health_.reason = e.message;
  if (!probe) ++health_.failures;
  degraded_.store(true, std::memory_order_release);
  if (metrics_ != nullptr) {
    metrics_->storage_degraded.Set(1);
    if (!probe) metrics_->CountStorageError(kind);
  }
}

}  // namespace servodrift::server
