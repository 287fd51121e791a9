// The campaign scheduler: runs the fit + evaluation of every
// plan window (campaigns/campaign_schedule.h) automatically once the window is complete
// in data time, stores the result with trigger "schedule" (visible through the
// fits API), and re-runs windows whose result went stale.
//
// Durability: work is a row of the job table (kind "window_fit", one per
// window at a time). Start() first puts jobs left "running" by a crash back to
// "queued", so a server killed mid-job re-runs it; each window keeps exactly
// one current result (Store::SaveWindowResult, enforced by a unique index).
//
// Threads:
//  * a planner: every `tick` it plans the runs Poke()d since the last pass
//    (coalesced: many pokes of a run cost one pass), and every
//    `full_scan_interval` (and at Start) every run of
//    StoreReader::ListRunsToSchedule. Planning a run reads it and its window
//    results and queues a job for each complete window without a fresh
//    current result (Store::EnqueueWindowJob, through the writer).
//    At each full scan it first applies the idle timeout and purges the
//    deleted runs past their grace period (SchedulerOptions).
//  * `worker_threads` workers: claim a job (through the writer), fit the
//    window as the manual fit route does (campaigns/stored_window_fit.h:
//    loaded on their own StoreReader, or under IngestWriter::WithStore for
//    ":memory:" — storage/store_access.h ReadStore; coverage checked; the
//    stored limits parsed, corrupt ones a "failed" result), and store the
//    result and complete the job in one write scope of one writer job.
// Both run at nice `worker_nice` (setpriority on the thread's TID; Linux
// threads have their own nice value): a fit is CPU-bound and seconds long, and
// at nice 10 it gets ~10 % of a core that the writer / I/O threads (nice 0)
// want, so scheduled fits cannot push ingest ack latency up. The
// writer jobs the scheduler submits are small (a claim, an insert of one
// result), so they do not delay the group commits either.
//
// Failures are results, not silent skips: a window below the plan's
// min_coverage is stored "insufficient_data" with its gaps; a fit error
// ("window_too_short", ...) is stored "failed" with the error. A job whose
// loading fails transiently is released and retried; after `max_attempts`
// claims (crash loops included) the window is stored "failed" with
// "attempts_exhausted".
//
// Wiring (serve.cc / api.cc, done by the caller):
//   Scheduler sched(SchedulerOptions{}, &writer, &metrics);
//   sched.Start();                      // after the writer, before serving
//   // after every sample batch committed for run r (HTTP or TCP Done
//   // callback, commit ok and accepted > 0), and after FinishRun(r):
//   sched.Poke(r);                      // non-blocking, any thread
//   // GET /api/v1/runs/{id}: on a reader,
//   //   run = r.GetRun(id); results = r.ListWindowResults(id);
//   //   body["schedule"] = RunScheduleJson(run, results, sched.DataRate(id));
//   sched.Stop();                       // before writer.Stop()
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>

#include "campaigns/early_verdicts.h"
#include "core/identification.h"
#include "storage/sqlite.h"

namespace servodrift::server {

class IngestWriter;
struct Metrics;

struct SchedulerOptions {
  int worker_threads = 1;
  std::chrono::milliseconds tick{1000};
  std::chrono::milliseconds full_scan_interval{30'000};
  // Claims of a job before its window is stored "failed" (attempts_exhausted).
  int max_attempts = 3;
  core::Method method = core::Method::kRefined;
  int stored_residual_points = 20'000;  // as ApiOptions::stored_residual_points
  // Nice value of the planner and worker threads (0..19; 0 leaves it).
  int worker_nice = 10;
  // Idle timeout, hours (0: off). At every full scan the planner finishes
  // each active run whose last commit of samples (else its creation) is at
  // least this old (Store::FinishIdleRuns: reason "idle_timeout"), and plans
  // it at once: its campaign window is then complete and evaluated with what
  // exists, below min_coverage stored insufficient_data with its gaps.
  double idle_timeout_h = 0;
  // Retention grace period of deleted runs, days: at every full scan the
  // planner purges (Store::PurgeDeletedRuns) runs deleted at least this long
  // ago. Negative: never purge.
  double deleted_retention_days = 30;
  // The wall clock, Unix seconds, of the idle timeout and the purge (tests
  // inject one); empty: NowUnixSeconds.
  std::function<double()> now;
  // The early verdict of runs in evaluation (campaigns/early_verdicts.h),
  // refreshed by its own thread at most every early.refresh (0: off).
  EarlyVerdictServiceOptions early;
};

class Scheduler {
 public:
  // Borrows `writer` and `metrics` (optional); both must outlive the
  // Scheduler. Starts nothing.
  Scheduler(SchedulerOptions options, IngestWriter* writer, Metrics* metrics = nullptr);
  // Stop().
  ~Scheduler();
  Scheduler(const Scheduler&) = delete;
  Scheduler& operator=(const Scheduler&) = delete;

  // Requeues jobs left running (crash recovery; waits for that commit), then
  // starts the planner and the workers. Error: the requeue failed (nothing
  // started). Call once.
  Status Start();

  // Marks run `run_id` for the next planning pass (new samples committed, run
  // finished). Cheap and non-blocking (a short mutex section); any thread,
  // including the writer's Done callbacks.
  void Poke(std::int64_t run_id);

  // Stops the planner and the workers and joins them. A worker in the middle
  // of a fit finishes it and stores the result if the writer still takes
  // jobs; otherwise its job stays "running" and is re-run after the next
  // Start(). Idempotent. Call before stopping the writer.
  void Stop();

  // The run's recent data-time rate: data seconds (sample timestamps) per
  // wall second, from the last_t the planner saw over the last two minutes;
  // nullopt without two observations ≥ 1 s apart. Thread-safe.
  std::optional<double> DataRate(std::int64_t run_id) const;

  // schedule.early_verdict of run `run_id` (campaigns/early_verdicts.h):
  // nullopt when it is not in evaluation or the early verdict is off.
  // Thread-safe.
  std::optional<nlohmann::json> EarlyVerdict(std::int64_t run_id) const;

  // Blocks until no poke is pending, no planning pass runs and every worker
  // has found the job queue empty since the last job was queued; false on
  // timeout. For tests and orderly shutdown.
  bool WaitIdle(std::chrono::milliseconds timeout);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace servodrift::server
