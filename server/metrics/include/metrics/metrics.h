// Process metrics of `servodrift serve`, rendered in the Prometheus text
// exposition format (version 0.0.4) by GET /metrics.
//
// All members are thread-safe: counters and gauges are atomics, the
// histogram's buckets are atomics, the labelled HTTP counter takes a mutex.
// A Metrics object is shared by the HTTP server, the router, the ingest
// writer and the fit pool; it must outlive all of them.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <initializer_list>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

namespace servodrift::server {

class Counter {
 public:
  void Inc(std::uint64_t n = 1) { v_.fetch_add(n, std::memory_order_relaxed); }
  std::uint64_t value() const { return v_.load(std::memory_order_relaxed); }

 private:
  std::atomic<std::uint64_t> v_{0};
};

class Gauge {
 public:
  void Set(std::int64_t v) { v_.store(v, std::memory_order_relaxed); }
  void Add(std::int64_t d) { v_.fetch_add(d, std::memory_order_relaxed); }
  std::int64_t value() const { return v_.load(std::memory_order_relaxed); }

 private:
  std::atomic<std::int64_t> v_{0};
};

// Latency histogram in seconds with fixed bucket bounds from 100 µs to 10 s
// (cumulative buckets rendered as Prometheus `_bucket{le=...}`).
class LatencyHistogram {
 public:
  static constexpr std::array<double, 12> kBoundsS = {1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3,
                                                      1e-2, 2.5e-2, 5e-2, 0.1,  1.0,    10.0};
  // Records one observation (negative values count as 0).
  void Observe(double seconds);
  std::uint64_t count() const { return count_.load(std::memory_order_relaxed); }
  // Appends the `# TYPE`, `_bucket`, `_sum` and `_count` lines for `name`.
  void Render(const std::string& name, const std::string& help, std::string& out) const;

 private:
  std::array<std::atomic<std::uint64_t>, kBoundsS.size() + 1> buckets_{};  // last: +Inf
  std::atomic<std::uint64_t> count_{0};
  std::atomic<std::uint64_t> sum_ns_{0};
};

// Fit durations in seconds, 10 ms to 10 min (rendered like LatencyHistogram).
class DurationHistogram {
 public:
  static constexpr std::array<double, 13> kBoundsS = {0.01, 0.05, 0.1, 0.25, 0.5, 1,  2.5,
                                                      5,    10,   30,  60,   120, 600};
  void Observe(double seconds);
  std::uint64_t count() const { return count_.load(std::memory_order_relaxed); }
  void Render(const std::string& name, const std::string& help, std::string& out) const;

 private:
  std::array<std::atomic<std::uint64_t>, kBoundsS.size() + 1> buckets_{};  // last: +Inf
  std::atomic<std::uint64_t> count_{0};
  std::atomic<std::uint64_t> sum_ns_{0};
};

// A counter with one label, `reason`, whose values are a fixed set chosen by
// the callers (string constants: the cardinality stays bounded). value() is
// the sum over reasons. Thread-safe (a mutex).
class ReasonCounter {
 public:
  ReasonCounter() = default;
  // Starts with these reasons at 0, so each is rendered (as 0) before the
  // first event: a rate over the series exists from the start.
  explicit ReasonCounter(std::initializer_list<std::string_view> seed);
  void Inc(std::string_view reason, std::uint64_t n = 1);
  std::uint64_t value() const;
  std::uint64_t value(std::string_view reason) const;
  // `# HELP`, `# TYPE counter` and one `servodrift_<name>{reason="…"}` line
  // per reason seen.
  void Render(const std::string& name, const std::string& help, std::string& out) const;

 private:
  mutable std::mutex mu_;
  std::map<std::string, std::uint64_t, std::less<>> by_reason_;
};

struct Metrics {
  // Ingest (HTTP and TCP alike).
  Counter samples_accepted;
  Counter samples_duplicate;
  // Lines or samples rejected, by reason: "parse" (a line that does not
  // parse, or is too long), "invalid" (a value out of range), "conflict"
  // (another value at a stored time).
  ReasonCounter samples_rejected;
  LatencyHistogram commit_latency;  // enqueue → COMMIT done, per batch
  Gauge queue_depth;                // batches waiting for the writer
  // HTTP.
  Gauge live_connections;
  // HTTP connections refused, by reason (net/listener.h, RefusalReason):
  // "max_connections_per_address" (the client's address holds its cap),
  // "max_connections" (the cap and the reserve are full), "reserved_only"
  // (a connection in the reserve whose request is not a reserved one: 503),
  // "shutdown" (accepted while the server drains).
  ReasonCounter connections_refused{
      {"max_connections_per_address", "max_connections", "reserved_only", "shutdown"}};
  // TCP ingest listener.
  Gauge ingest_connections;  // open, hello included
  // TCP ingest connections refused, by reason: "max_connections_per_address",
  // "max_connections" / "max_pending_hellos" (that cap is reached and no
  // connection waits for its hello to make room), "evicted" (a connection
  // still waiting for its hello, displaced to make room for a newcomer),
  // "shutdown".
  ReasonCounter ingest_connections_refused{{"max_connections_per_address", "max_connections",
                                            "max_pending_hellos", "evicted", "shutdown"}};
  // Refused hellos by reason: "malformed", "refused" (wrong token, unknown
  // or inactive run/table), "rate_limited", "timeout", "evicted",
  // "storage", "shutdown", "error".
  ReasonCounter ingest_hello_refused;
  // Failed authentications, HTTP and TCP: "bad_token" (a wrong bearer token
  // or hello token), "rate_limited" (refused before any check, 429).
  ReasonCounter auth_failures;
  // Fits.
  Counter fits_run;
  Counter fits_failed;
  DurationHistogram fit_duration;  // every fit, manual and scheduled
  // Campaign scheduler (campaigns/scheduler.h): stored window results by status,
  // and window jobs waiting in the job table.
  Counter scheduled_fits_run;
  Counter scheduled_fits_failed;
  Counter scheduled_insufficient_data;
  Gauge jobs_queued;
  // Storage (storage/ingest_writer.h): 1 while the writer is degraded.
  Gauge storage_degraded;

  // Counts one storage failure met by the writer, by kind ("full", "ioerr",
  // "busy", "corrupt", ...; StorageFailureKind).
  void CountStorageError(const std::string& kind);
  std::uint64_t StorageErrors(const std::string& kind) const;

  // Counts one HTTP request by route pattern (e.g. "GET /api/v1/runs/{id}",
  // "unmatched" for 404s) and status code.
  void CountHttpRequest(const std::string& route, int status);
  std::uint64_t HttpRequests(const std::string& route, int status) const;

  // The early verdict of a run in its evaluation stage (core/early_verdict.h):
  // rendered as servodrift_run_fail_probability{run,gyro,table}. Set by the
  // scheduler at each refresh, cleared when the run leaves evaluation.
  // Bounded by the runs in evaluation.
  void SetRunFailProbability(std::int64_t run, const std::string& gyro, const std::string& table,
                             double p);
  void ClearRunFailProbability(std::int64_t run);
  std::optional<double> RunFailProbability(std::int64_t run) const;

  // The whole registry in Prometheus text format, names prefixed
  // `servodrift_`.
  std::string RenderPrometheus() const;

 private:
  mutable std::mutex http_mu_;  // guards http_requests_ and storage_errors_
  std::map<std::pair<std::string, int>, std::uint64_t> http_requests_;  // bounded by routes
  std::map<std::string, std::uint64_t> storage_errors_;                 // bounded by SQLite's codes
  struct RunGauge {
    std::string gyro, table;
    double p = 0;
  };
  std::map<std::int64_t, RunGauge> run_fail_probability_;  // guarded by http_mu_
};

// The standard process metrics of the calling process from /proc/self
// (Linux): process_cpu_seconds_total, process_resident_memory_bytes,
// process_virtual_memory_bytes, process_open_fds, process_max_fds,
// process_start_time_seconds. Appends nothing for what cannot be read.
void RenderProcessMetrics(std::string& out);

// A Prometheus label value escaped (backslash, double quote, newline).
std::string EscapeLabelValue(std::string_view s);

}  // namespace servodrift::server
