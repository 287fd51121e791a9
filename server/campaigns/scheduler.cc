// The campaign scheduler engine (see campaigns/scheduler.h).
#include "campaigns/scheduler.h"

#include <spdlog/spdlog.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <limits>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "campaigns/campaign_schedule.h"
#include "campaigns/stored_window_fit.h"
#include "campaigns/window_fit.h"
#include "metrics/metrics.h"
#include "reports/fit_format.h"
#include "storage/audit_log.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "storage/store_access.h"
#include "wire/error_json.h"

namespace servodrift::server {
namespace {

// An audit entry (storage/audit_log.h) of the scheduler's own change of run
// `run_id`, in the writer job that makes it.
Status AuditBySystem(Store& s, double at, const char* action, std::int64_t run_id,
                     const char* before_json, const char* after_json) {
  auto r = AppendAudit(s, {.at = at,
                           .actor = "scheduler",
                           .role = "system",
                           .action = action,
                           .target = "run:" + std::to_string(run_id),
                           .before_json = before_json,
                           .after_json = after_json});
  if (!r) return r.error();
  return OkStatus();
}

using nlohmann::json;
using Clock = std::chrono::steady_clock;

// How long a write waits for room in a full writer queue before giving up.
constexpr auto kMaxSubmitWait = std::chrono::seconds(10);
constexpr auto kSubmitRetry = std::chrono::milliseconds(20);
// Data-rate observations kept per run (DataRate).
constexpr double kRateWindowS = 120;
constexpr std::size_t kMaxRateObservations = 64;

// Lowers the calling thread's CPU priority: on Linux setpriority(PRIO_PROCESS)
// on a TID changes that thread only.
void LowerThreadPriority(int nice_value) {
  if (nice_value <= 0) return;
  const auto tid = static_cast<id_t>(gettid());
  if (setpriority(PRIO_PROCESS, tid, std::min(nice_value, 19)) != 0) {
    spdlog::warn("scheduler: setpriority({}) failed: {}", nice_value, std::strerror(errno));
  }
}

double WallSeconds() {
  return std::chrono::duration<double>(Clock::now().time_since_epoch()).count();
}

std::string Dump(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

json ErrorJson(const core::Error& e) { return ErrorObject(e); }

}  // namespace

struct Scheduler::Impl {
  SchedulerOptions options;
  IngestWriter* writer;
  Metrics own_metrics;
  Metrics* metrics;

  mutable std::mutex mu;  // guards everything below up to the threads
  std::condition_variable plan_cv;
  std::condition_variable work_cv;
  std::condition_variable idle_cv;
  std::set<std::int64_t> dirty;
  bool started = false;
  bool stopping = false;
  bool planning = false;
  bool scanned = false;                 // the first full scan is done
  std::uint64_t gen = 1;                // bumped whenever a planning pass queued jobs
  std::vector<bool> busy;               // per worker: claiming or running a job
  std::vector<std::uint64_t> seen_gen;  // per worker: gen at its last empty claim

  struct RateObservation {
    double wall_s;
    double last_t;
  };
  mutable std::mutex rate_mu;
  std::map<std::int64_t, std::deque<RateObservation>> rates;

  std::thread planner;
  std::vector<std::thread> workers;
  EarlyVerdicts early;
  std::thread early_thread;

  Impl(SchedulerOptions o, IngestWriter* w, Metrics* m)
      : options(std::move(o)),
        writer(w),
        metrics(m != nullptr ? m : &own_metrics),
        early(options.early, metrics) {
    options.worker_threads = std::max(1, options.worker_threads);
    options.max_attempts = std::max(1, options.max_attempts);
  }

  bool Stopping() const {
    std::lock_guard lock(mu);
    return stopping;
  }

  // --- store access ----------------------------------------------------------

  // Runs fn(StoreReader&) on `own` (opened on first use) or, for ":memory:",
  // on the writer's connection between group commits (ReadStore).
  template <typename F>
  auto Read(std::unique_ptr<StoreReader>& own, F&& fn)
      -> decltype(fn(std::declval<StoreReader&>())) {
    return ReadStore(*writer, own, std::forward<F>(fn));
  }

  // Runs op(Store&) as a writer job and waits for its COMMIT (WriteAndWait).
  // Errors: op's, the commit's, "queue_full" when the writer refuses jobs
  // for kMaxSubmitWait, "stopped" when the scheduler is stopping meanwhile.
  template <typename T, typename Op>
  core::Result<T> Write(Op op) {
    WriteWait wait;
    wait.max_wait = kMaxSubmitWait;
    wait.retry = kSubmitRetry;
    wait.pause = [this](std::chrono::milliseconds d) {
      if (Stopping()) return true;
      std::this_thread::sleep_for(d);
      return false;
    };
    return WriteAndWait<T>(*writer, std::move(op), wait);
  }

  // --- data rate -------------------------------------------------------------

  void ObserveRate(const RunInfo& run) {
    std::lock_guard lock(rate_mu);
    if (run.status != RunStatus::kActive || !run.last_t) {
      rates.erase(run.id);
      return;
    }
    const double now = WallSeconds();
    auto& d = rates[run.id];
    d.push_back(RateObservation{now, *run.last_t});
    while (d.size() > 2 && now - d.front().wall_s > kRateWindowS) d.pop_front();
    while (d.size() > kMaxRateObservations) d.pop_front();
  }

  std::optional<double> DataRate(std::int64_t run_id) const {
    std::lock_guard lock(rate_mu);
    auto it = rates.find(run_id);
    if (it == rates.end() || it->second.size() < 2) return std::nullopt;
    const RateObservation &a = it->second.front(), &b = it->second.back();
    if (b.wall_s - a.wall_s < 1.0) return std::nullopt;
    return (b.last_t - a.last_t) / (b.wall_s - a.wall_s);
  }

  // --- planner ---------------------------------------------------------------

  // Queues the jobs run `run_id` needs. Returns how many were queued.
  int PlanRun(std::unique_ptr<StoreReader>& reader, std::int64_t run_id) {
    struct State {
      RunInfo run;
      std::vector<WindowResult> results;
    };
    auto state = Read(reader, [&](StoreReader& r) -> core::Result<State> {
      auto run = r.GetRun(run_id);
      if (!run) return run.error();
      auto results = r.ListWindowResults(run_id);
      if (!results) return results.error();
      return State{std::move(run).value(), std::move(results).value()};
    });
    if (!state) {
      if (state.error().code != core::ErrorCode::kNotFound) {
        spdlog::warn("scheduler: cannot read run {}: {}", run_id, state.error().message);
      }
      return 0;
    }
    ObserveRate(state->run);
    early.Observe(state->run, state->results);
    std::vector<PlannedWindow> todo = WindowsToRun(state->run, state->results);
    if (todo.empty()) return 0;
    const std::string method = core::MethodName(options.method);
    auto queued =
        Write<int>([run_id, todo = std::move(todo), method](Store& s) -> core::Result<int> {
          int n = 0;
          for (const PlannedWindow& w : todo) {
            const json payload = {{"fit_to", w.window.fit_to}, {"method", method}};
            auto id =
                s.EnqueueWindowJob(run_id, w.key, w.window.fit_from, w.load_to, payload.dump());
            if (!id) return id.error();
            if (*id) ++n;
          }
          return n;
        });
    if (!queued) {
      spdlog::warn("scheduler: cannot queue jobs of run {}: {}", run_id, queued.error().message);
      return 0;
    }
    return *queued;
  }

  double Now() const { return options.now ? options.now() : NowUnixSeconds(); }

  // The idle timeout and the purge of deleted runs (SchedulerOptions); the
  // runs it finishes are added to `plan`.
  void Housekeep(std::set<std::int64_t>& plan) {
    const double now = Now();
    if (options.idle_timeout_h > 0) {
      const double idle_s = options.idle_timeout_h * 3600.0;
      auto finished = Write<std::vector<std::int64_t>>(
          [now, idle_s](Store& s) -> core::Result<std::vector<std::int64_t>> {
            auto ids = s.FinishIdleRuns(now, idle_s);
            if (!ids) return ids;
            for (std::int64_t id : *ids) {  // audited in the same write
              if (auto a = AuditBySystem(s, now, "run.finish", id, R"({"status":"active"})",
                                         R"({"status":"finished","reason":"idle_timeout"})");
                  !a) {
                return a.error();
              }
            }
            return ids;
          });
      if (!finished) {
        spdlog::warn("scheduler: idle timeout: {}", finished.error().message);
      } else {
        for (std::int64_t id : *finished) {
          spdlog::info("scheduler: run {} idle for {} h: finished (idle_timeout)", id,
                       options.idle_timeout_h);
          plan.insert(id);
        }
      }
    }
    if (options.deleted_retention_days >= 0) {
      const double before = now - options.deleted_retention_days * 86400.0;
      constexpr int kBatch = 16, kMaxBatches = 8;  // bounded writer jobs per pass
      for (int i = 0; i < kMaxBatches && !Stopping(); ++i) {
        auto purged = Write<std::vector<std::int64_t>>(
            [before, now](Store& s) -> core::Result<std::vector<std::int64_t>> {
              auto ids = s.PurgeDeletedRuns(before, kBatch);
              if (!ids) return ids;
              for (std::int64_t id : *ids) {  // audited in the same write
                if (auto a = AuditBySystem(s, now, "run.purge", id, R"({"deleted":true})", "null");
                    !a) {
                  return a.error();
                }
              }
              return ids;
            });
        if (!purged) {
          spdlog::warn("scheduler: purge: {}", purged.error().message);
          break;
        }
        for (std::int64_t id : *purged) {
          spdlog::info("scheduler: run {} purged (deleted over {} days ago)", id,
                       options.deleted_retention_days);
          std::lock_guard lock(rate_mu);
          rates.erase(id);
        }
        if (static_cast<int>(purged->size()) < kBatch) break;
      }
    }
  }

  void PlannerLoop() {
    LowerThreadPriority(options.worker_nice);
    std::unique_ptr<StoreReader> reader;
    auto next_full = Clock::now();  // a full scan first
    auto next_tick = Clock::now();
    for (;;) {
      std::set<std::int64_t> runs;
      bool full = false;
      {
        std::unique_lock lock(mu);
        plan_cv.wait_until(lock, next_tick, [this] { return stopping; });
        if (stopping) return;
        next_tick = Clock::now() + options.tick;
        runs.swap(dirty);
        full = Clock::now() >= next_full;
        planning = true;
      }
      if (full) {
        Housekeep(runs);
        auto ids = Read(reader, [](StoreReader& r) { return r.ListRunsToSchedule(); });
        if (ids) {
          runs.insert(ids->begin(), ids->end());
        } else {
          spdlog::warn("scheduler: cannot list runs: {}", ids.error().message);
        }
        next_full = Clock::now() + options.full_scan_interval;
      }
      int queued = 0;
      for (std::int64_t id : runs) {
        if (Stopping()) break;
        queued += PlanRun(reader, id);
      }
      auto waiting = Read(reader, [](StoreReader& r) { return r.CountJobs(JobState::kQueued); });
      if (waiting) metrics->jobs_queued.Set(*waiting);
      {
        std::lock_guard lock(mu);
        planning = false;
        if (full) scanned = true;
        if (queued > 0) ++gen;
      }
      if (queued > 0) work_cv.notify_all();
      idle_cv.notify_all();
    }
  }

  // --- workers ---------------------------------------------------------------

  // Stores a window result and completes its job in one write scope
  // (Store::BeginWrite) of one writer job: either both happen or neither.
  void Save(const JobRecord& job, WindowResultSpec spec) {
    const bool ok = spec.status != "failed";
    const std::string status = spec.status;
    const bool campaign = spec.window_key == kCampaignWindowKey;
    auto saved = Write<SavedWindowResult>(
        [spec = std::move(spec), job_id = job.id, ok](Store& s) -> core::Result<SavedWindowResult> {
          auto scope = s.BeginWrite();  // undone on every early return
          if (!scope) return scope.error();
          auto r = s.SaveWindowResult(spec);
          if (!r) return r.error();
          const json summary = {{"fit_id", r->fit_id}, {"status", spec.status}};
          if (auto c = s.CompleteJob(job_id, ok, summary.dump()); !c) return c.error();
          if (auto c = scope.value().Commit(); !c) return c.error();
          return r;
        });
    if (!saved) {
      spdlog::error("scheduler: cannot store the result of job {} (run {}): {}", job.id, job.run_id,
                    saved.error().message);
      // Let it be claimed again (attempts count); if even that fails it stays
      // running and Start() requeues it.
      (void)Write<std::monostate>([id = job.id](Store& s) { return s.ReleaseJob(id); });
      return;
    }
    if (status == "ok") {
      metrics->scheduled_fits_run.Inc();
    } else if (status == "failed") {
      metrics->scheduled_fits_failed.Inc();
    } else {
      metrics->scheduled_insufficient_data.Inc();
    }
    // Late samples arrived while the job ran: the result is stale already.
    // A "campaign" result places the days of a rolling warmup_h "auto" plan
    // (campaigns/campaign_schedule.h): plan the run again.
    if (saved->stale || campaign) Poke(job.run_id);
  }

  void Process(std::unique_ptr<StoreReader>& reader, const JobRecord& job) {
    const json payload = json::parse(job.payload_json, nullptr, false);
    WindowSpec w;
    w.fit_from = job.window_from;
    w.eval_to = job.window_to;
    w.fit_to = std::numeric_limits<double>::quiet_NaN();
    core::Method method = options.method;
    if (payload.is_object()) {
      if (auto it = payload.find("fit_to"); it != payload.end() && it->is_number()) {
        w.fit_to = it->get<double>();
      }
      if (auto it = payload.find("method"); it != payload.end() && it->is_string()) {
        if (auto m = core::ParseMethod(it->get<std::string>())) method = *m;
      }
    }
    WindowResultSpec spec;
    spec.window_key = job.window_key.value_or("");
    spec.fit.run_id = job.run_id;
    spec.fit.method = core::MethodName(method);
    spec.fit.trigger = "schedule";
    spec.fit.fit_from = w.fit_from;
    spec.fit.fit_to = w.fit_to;
    spec.fit.eval_from = w.fit_to;
    spec.fit.eval_to = w.eval_to;
    const auto fail = [&](const core::Error& e, json extra = json::object()) {
      spec.status = "failed";
      extra["status"] = "failed";
      extra["window_key"] = spec.window_key;
      extra["error"] = ErrorJson(e);
      spec.fit.result_json = Dump(extra);
      Save(job, std::move(spec));
    };
    if (!std::isfinite(w.fit_to)) {
      spec.fit.fit_to = spec.fit.eval_from = w.fit_from;
      return fail(core::Error{core::ErrorCode::kBadJob, "job payload has no fit_to"});
    }
    if (job.attempts > options.max_attempts) {
      return fail(core::Error{core::ErrorCode::kAttemptsExhausted,
                              "the window's job was claimed " + std::to_string(job.attempts) +
                                  " times without storing a result"});
    }

    // The window fit of a stored run, as the manual fit route does it
    // (campaigns/stored_window_fit.h); the job fixes the window.
    auto loaded = Read(reader, [&](StoreReader& r) {
      return LoadStoredWindow(r, job.run_id,
                              [&w](const RunInfo&) -> core::Result<WindowSpec> { return w; });
    });
    if (!loaded) {
      if (loaded.error().code == core::ErrorCode::kNotFound) {  // the run is gone
        (void)Write<std::monostate>([id = job.id, e = loaded.error()](Store& s) {
          return s.CompleteJob(id, false, json{{"error", ErrorJson(e)}}.dump());
        });
        return;
      }
      spdlog::warn("scheduler: job {} cannot load its window: {}", job.id, loaded.error().message);
      if (job.attempts >= options.max_attempts) return fail(loaded.error());
      (void)Write<std::monostate>([id = job.id](Store& s) { return s.ReleaseJob(id); });
      std::this_thread::sleep_for(options.tick);
      return;
    }
    StoredWindowFitOptions fit_options;
    fit_options.method = method;
    fit_options.residual_points = options.stored_residual_points;
    fit_options.min_coverage = loaded->run.plan.min_coverage;
    // warmup_h "auto": the job loaded the search range; the fit window starts
    // where the record shows the transient settled (campaigns/warmup_auto.h).
    fit_options.warmup_auto = loaded->run.plan.warmup_auto && spec.window_key == kCampaignWindowKey;
    const auto fit_started = Clock::now();
    StoredWindowFit fit = FitStoredWindow(*loaded, fit_options);
    if (fit.status != "insufficient_data") {  // a fit ran
      metrics->fit_duration.Observe(
          std::chrono::duration<double>(Clock::now() - fit_started).count());
    }
    w = fit.window;
    spec.fit.fit_from = w.fit_from;
    spec.fit.fit_to = spec.fit.eval_from = w.fit_to;
    spec.fit.eval_to = w.eval_to;
    spec.loaded_samples = fit.samples;
    if (!fit.coverage) return fail(*fit.error);  // failed before the windows were known
    const CoverageCheck& coverage = *fit.coverage;
    if (fit.status == "insufficient_data") {
      spec.status = "insufficient_data";
      json j = InsufficientDataJson(coverage);
      j["window_key"] = spec.window_key;
      spec.fit.result_json = Dump(j);
      return Save(job, std::move(spec));
    }
    const json windows = {{"fit_window", WindowToJson(coverage.fit)},
                          {"eval_window", WindowToJson(coverage.eval)}};
    if (fit.status != "ok") return fail(*fit.error, windows);
    spec.fit.series_json = Dump(fit.outcome->series);
    json stored = std::move(fit.outcome->stored);
    stored["status"] = "ok";
    stored["window_key"] = spec.window_key;
    stored["limits_source"] = fit.limits_source;
    spec.status = "ok";
    spec.fit.result_json = Dump(stored);
    Save(job, std::move(spec));
  }

  void WorkerLoop(std::size_t index) {
    LowerThreadPriority(options.worker_nice);
    std::unique_ptr<StoreReader> reader;
    for (;;) {
      std::uint64_t my_gen = 0;
      {
        std::lock_guard lock(mu);
        if (stopping) break;
        my_gen = gen;
        busy[index] = true;
      }
      auto job = Write<std::optional<JobRecord>>([](Store& s) { return s.ClaimWindowJob(); });
      if (job && job->has_value()) {
        Process(reader, **job);
        continue;
      }
      if (!job) spdlog::warn("scheduler: cannot claim a job: {}", job.error().message);
      std::unique_lock lock(mu);
      busy[index] = false;
      if (job) seen_gen[index] = my_gen;  // the queue was empty at my_gen
      idle_cv.notify_all();
      if (job) {
        work_cv.wait(lock, [&] { return stopping || gen != my_gen; });
      } else {
        work_cv.wait_for(lock, options.tick, [&] { return stopping; });
      }
    }
    std::lock_guard lock(mu);
    busy[index] = false;
  }

  // --- early verdict --------------------------------------------------------

  void EarlyLoop() {
    LowerThreadPriority(options.worker_nice);
    std::unique_ptr<StoreReader> reader;
    for (;;) {
      {
        std::unique_lock lock(mu);
        plan_cv.wait_for(lock, options.tick, [this] { return stopping; });
        if (stopping) return;
      }
      for (std::int64_t id : early.Due(Clock::now())) {
        if (Stopping()) return;
        // The load on a reader (for ":memory:" between group commits), the
        // fit and the verdict outside it.
        auto loaded = Read(reader, [&](StoreReader& r) { return early.Load(r, id); });
        if (!loaded) {
          if (loaded.error().code != core::ErrorCode::kNotFound) {
            spdlog::warn("scheduler: early verdict of run {}: {}", id, loaded.error().message);
          }
          continue;
        }
        early.Compute(id, std::move(loaded).value());
      }
    }
  }

  void Poke(std::int64_t run_id) {
    {
      std::lock_guard lock(mu);
      if (stopping) return;
      dirty.insert(run_id);
    }
    idle_cv.notify_all();
  }

  bool Idle() const {
    if (!scanned || planning || !dirty.empty()) return false;
    for (std::size_t i = 0; i < busy.size(); ++i) {
      if (busy[i] || seen_gen[i] != gen) return false;
    }
    return true;
  }
};

Scheduler::Scheduler(SchedulerOptions options, IngestWriter* writer, Metrics* metrics)
    : impl_(std::make_unique<Impl>(std::move(options), writer, metrics)) {}

Scheduler::~Scheduler() { Stop(); }

Status Scheduler::Start() {
  {
    std::lock_guard lock(impl_->mu);
    if (impl_->started)
      return core::Error{core::ErrorCode::kAlreadyStarted, "the scheduler is running"};
  }
  auto requeued = impl_->Write<std::int64_t>([](Store& s) { return s.RequeueRunningJobs(); });
  if (!requeued) return requeued.error();
  if (*requeued > 0) spdlog::info("scheduler: re-running {} interrupted job(s)", *requeued);
  std::lock_guard lock(impl_->mu);
  impl_->started = true;
  const auto n = static_cast<std::size_t>(impl_->options.worker_threads);
  impl_->busy.assign(n, false);
  impl_->seen_gen.assign(n, 0);
  impl_->planner = std::thread([this] { impl_->PlannerLoop(); });
  if (impl_->early.enabled()) impl_->early_thread = std::thread([this] { impl_->EarlyLoop(); });
  for (std::size_t i = 0; i < n; ++i) {
    impl_->workers.emplace_back([this, i] { impl_->WorkerLoop(i); });
  }
  return OkStatus();
}

void Scheduler::Poke(std::int64_t run_id) { impl_->Poke(run_id); }

void Scheduler::Stop() {
  {
    std::lock_guard lock(impl_->mu);
    if (!impl_->started || impl_->stopping) return;
    impl_->stopping = true;
  }
  impl_->plan_cv.notify_all();
  impl_->work_cv.notify_all();
  impl_->idle_cv.notify_all();
  if (impl_->planner.joinable()) impl_->planner.join();
  if (impl_->early_thread.joinable()) impl_->early_thread.join();
  for (std::thread& t : impl_->workers) {
    if (t.joinable()) t.join();
  }
}

std::optional<double> Scheduler::DataRate(std::int64_t run_id) const {
  return impl_->DataRate(run_id);
}

std::optional<nlohmann::json> Scheduler::EarlyVerdict(std::int64_t run_id) const {
  return impl_->early.Json(run_id);
}

bool Scheduler::WaitIdle(std::chrono::milliseconds timeout) {
  std::unique_lock lock(impl_->mu);
  return impl_->idle_cv.wait_for(lock, timeout, [this] { return impl_->Idle(); });
}

}  // namespace servodrift::server
