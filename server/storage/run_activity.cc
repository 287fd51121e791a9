// Recent commits per run and the stream rule (see storage/run_activity.h).
#include "storage/run_activity.h"

#include <algorithm>
#include <vector>

namespace servodrift::server {

void RunActivity::Record(std::int64_t run_id, std::int64_t samples, double wall_s) {
  if (samples <= 0) return;
  std::lock_guard lock(mu_);
  auto it = runs_.find(run_id);
  if (it == runs_.end()) {
    if (runs_.size() >= kMaxRuns) {
      // Forget the run heard from least recently.
      auto oldest = runs_.begin();
      for (auto i = runs_.begin(); i != runs_.end(); ++i) {
        if (i->second.back().wall_s < oldest->second.back().wall_s) oldest = i;
      }
      runs_.erase(oldest);
    }
    it = runs_.emplace(run_id, std::deque<RunCommit>()).first;
  }
  auto& d = it->second;
  if (!d.empty() && d.back().wall_s == wall_s) {
    d.back().samples += samples;  // the same group commit
  } else {
    d.push_back(RunCommit{wall_s, samples});
  }
  while (d.size() > kMaxCommits) d.pop_front();
}

RunActivitySnapshot RunActivity::Get(std::int64_t run_id) const {
  std::lock_guard lock(mu_);
  auto it = runs_.find(run_id);
  if (it == runs_.end()) return {};
  return RunActivitySnapshot{it->second};
}

void RunActivity::Forget(std::int64_t run_id) {
  std::lock_guard lock(mu_);
  runs_.erase(run_id);
}

std::size_t RunActivity::runs() const {
  std::lock_guard lock(mu_);
  return runs_.size();
}

std::string_view StreamStateName(StreamState s) {
  switch (s) {
    case StreamState::kLive:
      return "live";
    case StreamState::kStalled:
      return "stalled";
    case StreamState::kIdle:
      return "idle";
    case StreamState::kFinished:
      return "finished";
  }
  return "idle";
}

namespace {

// Samples per wall second over the last kStreamRateWindowS (see RunStream::rate_hz).
std::optional<double> RecentRate(const std::deque<RunCommit>& commits, double now_s,
                                 std::optional<double> age_s) {
  const double from = now_s - kStreamRateWindowS;
  if (age_s && *age_s >= kStreamRateWindowS) return 0.0;  // nothing arrived in the window
  if (commits.empty()) return std::nullopt;
  const bool watched_whole_window = commits.front().wall_s < from;
  double samples = 0;
  const RunCommit* oldest_in = nullptr;
  for (const RunCommit& c : commits) {
    if (c.wall_s < from) continue;
    if (oldest_in == nullptr) {
      oldest_in = &c;
      if (!watched_whole_window) continue;  // the span starts at this commit
    }
    samples += static_cast<double>(c.samples);
  }
  if (oldest_in == nullptr) return 0.0;
  if (watched_whole_window) return samples / kStreamRateWindowS;
  const double span = now_s - oldest_in->wall_s;
  if (span < 1.0) return std::nullopt;  // too short to tell
  return samples / span;
}

// The median wall interval between consecutive commits (nullopt with fewer
// than three commits).
std::optional<double> MedianCommitInterval(const std::deque<RunCommit>& commits) {
  if (commits.size() < 3) return std::nullopt;
  std::vector<double> gaps;
  gaps.reserve(commits.size() - 1);
  for (std::size_t i = 1; i < commits.size(); ++i) {
    gaps.push_back(commits[i].wall_s - commits[i - 1].wall_s);
  }
  const auto mid = gaps.begin() + static_cast<std::ptrdiff_t>(gaps.size() / 2);
  std::nth_element(gaps.begin(), mid, gaps.end());
  return *mid;
}

}  // namespace

RunStream ComputeRunStream(const RunInfo& run, const RunActivitySnapshot& recent, double now_s,
                           const StreamSettings& settings) {
  RunStream s;
  s.last_sample_t_s = run.last_t;
  if (run.samples > 0) {
    // Stored with every batch since migration 0007; a row without it (not
    // written since) falls back to the newest of its creation and its data.
    s.last_sample_wall =
        run.last_ingest_at ? *run.last_ingest_at : std::max(run.created_at, run.last_t.value_or(0));
    if (!recent.commits.empty()) {
      s.last_sample_wall = std::max(*s.last_sample_wall, recent.commits.back().wall_s);
    }
    s.last_sample_age_s = std::max(0.0, now_s - *s.last_sample_wall);
  }
  s.rate_hz = RecentRate(recent.commits, now_s, s.last_sample_age_s);
  std::optional<double> expected;
  if (run.sample_interval_s > 0) expected = run.sample_interval_s;
  if (auto wall = MedianCommitInterval(recent.commits); wall && *wall > 0) {
    expected = std::max(expected.value_or(0.0), *wall);
  }
  s.expected_interval_s = expected;
  const double factor = settings.stall_factor > 0 ? settings.stall_factor : 10;
  s.stall_after_s = std::max(settings.stall_min_s, expected.value_or(0.0) * factor);

  if (run.status != RunStatus::kActive) {
    s.state = StreamState::kFinished;
    return s;
  }
  if (!s.last_sample_age_s) {
    s.state = StreamState::kIdle;
    return s;
  }
  if (*s.last_sample_age_s > s.stall_after_s) {
    s.state = StreamState::kStalled;
    s.stalled_since = s.last_sample_wall;
  } else {
    s.state = StreamState::kLive;
    s.stalls_at = *s.last_sample_wall + s.stall_after_s;
  }
  return s;
}

}  // namespace servodrift::server
