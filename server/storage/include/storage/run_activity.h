// What the writer saw committed per run, and what it means for the run's
// stream: its last-sample age, recent data rate and live / stalled state.
//
// RunActivity is an in-memory record, per open run, of the recent group
// commits that stored new samples in it (wall time, how many): the writer
// (storage/ingest_writer.h) records them after each successful COMMIT, so a
// rolled-back group never shows. It is bounded: kMaxCommits commits per run,
// kMaxRuns runs (the run whose newest commit is oldest is forgotten first).
// The stored runs.last_ingest_at (RunInfo::last_ingest_at) is the durable
// counterpart that survives a restart; RunActivity only refines the rate and
// the expected interval between arrivals.
//
// ComputeRunStream is the one rule (pure; `now_s` passed in) the API's run
// JSON ("stream"), the live stream and the per-run Prometheus gauges share.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <string_view>
#include <unordered_map>

#include "storage/store.h"

namespace servodrift::server {

// One group commit's contribution to a run.
struct RunCommit {
  double wall_s = 0;         // Unix seconds of the COMMIT
  std::int64_t samples = 0;  // new samples stored (> 0)
};

// A copy of one run's recent commits, oldest first.
struct RunActivitySnapshot {
  std::deque<RunCommit> commits;
};

class RunActivity {
 public:
  static constexpr std::size_t kMaxCommits = 64;
  static constexpr std::size_t kMaxRuns = 4096;

  // Records `samples` (> 0; others are ignored) new samples of `run_id`
  // committed at `wall_s`. Thread-safe.
  void Record(std::int64_t run_id, std::int64_t samples, double wall_s);
  // The run's recent commits (empty when none were seen since start).
  // Thread-safe.
  RunActivitySnapshot Get(std::int64_t run_id) const;
  // Drops what is known of a run (finished, aborted). Thread-safe.
  void Forget(std::int64_t run_id);
  std::size_t runs() const;

 private:
  mutable std::mutex mu_;
  std::unordered_map<std::int64_t, std::deque<RunCommit>> runs_;
};

// The stall rule: an open run with samples is stalled when nothing was
// committed for max(stall_factor × expected interval, stall_min_s).
struct StreamSettings {
  double stall_factor = 10;
  double stall_min_s = 30;
};

// The state of a run's stream:
//   live      an open run whose last commit is within the stall threshold
//   stalled   an open run with samples and no commit for longer than that
//   idle      an open run that has no sample yet
//   finished  a finished or aborted run
enum class StreamState { kLive, kStalled, kIdle, kFinished };
std::string_view StreamStateName(StreamState s);

struct RunStream {
  StreamState state = StreamState::kIdle;
  std::optional<double> last_sample_t_s;    // newest stored sample time (data time)
  std::optional<double> last_sample_wall;   // Unix s of the newest commit with new samples
  std::optional<double> last_sample_age_s;  // now − last_sample_wall, ≥ 0
  // Samples per wall second over the last kStreamRateWindowS: 0 when nothing
  // arrived in it, null when not known (fewer than two commits seen since
  // the server started).
  std::optional<double> rate_hz;
  // The interval at which commits are expected: the larger of the run's
  // typical sample spacing (RunInfo::sample_interval_s) and the median wall
  // interval between its recent commits (batched uploads); null without
  // either.
  std::optional<double> expected_interval_s;
  double stall_after_s = 0;  // the threshold: max(factor × expected, min)
  // When stalled: the wall time data stopped arriving (= last_sample_wall).
  std::optional<double> stalled_since;
  // When live: the wall time it turns stalled if nothing is committed
  // meanwhile (last_sample_wall + stall_after_s).
  std::optional<double> stalls_at;
};

inline constexpr double kStreamRateWindowS = 60;

// The stream of `run` at wall time `now_s` from its stored last_ingest_at
// and `recent` (RunActivity::Get; may be empty, e.g. after a restart).
RunStream ComputeRunStream(const RunInfo& run, const RunActivitySnapshot& recent, double now_s,
                           const StreamSettings& settings);

}  // namespace servodrift::server
