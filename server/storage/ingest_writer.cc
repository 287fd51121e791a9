// The single writer thread with group commit (see storage/ingest_writer.h).
#include "storage/ingest_writer.h"

#include <spdlog/spdlog.h>

#include <exception>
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

void IngestWriter::Loop() {
  std::vector<Job> batch;
  for (;;) {
    {
      std::unique_lock lock(mu_);
      cv_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping and drained
      while (!queue_.empty() && batch.size() < options_.max_batch_jobs) {
        queued_samples_ -= queue_.front().samples;
        batch.push_back(std::move(queue_.front()));
        queue_.pop_front();
      }
      if (metrics_ != nullptr) metrics_->queue_depth.Set(static_cast<std::int64_t>(queue_.size()));
    }
    Status commit = OkStatus();
    {
      std::lock_guard store_lock(store_mu_);
      core::Result<Transaction> tx = store_->Begin();
      if (!tx) {
        commit = tx.error();
        spdlog::error("writer: BEGIN failed: {}", tx.error().message);
      } else {
        for (Job& job : batch) {
          try {
            job.apply(*store_);
          } catch (const std::exception& e) {
            spdlog::error("writer: job failed: {}", e.what());
          } catch (...) {
            spdlog::error("writer: job failed with a non-standard exception");
          }
        }
        commit = tx.value().Commit();
        if (!commit) spdlog::error("writer: COMMIT failed: {}", commit.error().message);
      }
    }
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

}  // namespace servodrift::server
