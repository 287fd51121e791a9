// Metrics registry and its Prometheus rendering (see metrics/metrics.h).
#include "metrics/metrics.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <vector>

namespace servodrift::server {
namespace {

std::string FormatDouble(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

void Scalar(std::string& out, const char* type, const std::string& name, const std::string& help,
            const std::string& value) {
  out += "# HELP servodrift_" + name + " " + help + "\n";
  out += "# TYPE servodrift_" + name + " " + type + "\n";
  out += "servodrift_" + name + " " + value + "\n";
}

// Cumulative buckets, _sum and _count of a fixed-bound histogram.
template <std::size_t N>
void RenderBuckets(const std::string& name, const std::string& help,
                   const std::array<double, N>& bounds,
                   const std::array<std::atomic<std::uint64_t>, N + 1>& buckets,
                   const std::atomic<std::uint64_t>& sum_ns, std::string& out) {
  const std::string full = "servodrift_" + name;
  out += "# HELP " + full + " " + help + "\n";
  out += "# TYPE " + full + " histogram\n";
  std::uint64_t cumulative = 0;
  for (std::size_t i = 0; i < N; ++i) {
    cumulative += buckets[i].load(std::memory_order_relaxed);
    out += full + "_bucket{le=\"" + FormatDouble(bounds[i]) + "\"} " + std::to_string(cumulative) +
           "\n";
  }
  cumulative += buckets.back().load(std::memory_order_relaxed);
  out += full + "_bucket{le=\"+Inf\"} " + std::to_string(cumulative) + "\n";
  out += full + "_sum " + FormatDouble(sum_ns.load(std::memory_order_relaxed) * 1e-9) + "\n";
  out += full + "_count " + std::to_string(cumulative) + "\n";
}

template <std::size_t N>
void ObserveBuckets(double seconds, const std::array<double, N>& bounds,
                    std::array<std::atomic<std::uint64_t>, N + 1>& buckets,
                    std::atomic<std::uint64_t>& count, std::atomic<std::uint64_t>& sum_ns) {
  if (!(seconds > 0)) seconds = 0;
  if (seconds > 1e9) seconds = 1e9;
  std::size_t i = 0;
  while (i < N && seconds > bounds[i]) ++i;
  buckets[i].fetch_add(1, std::memory_order_relaxed);
  count.fetch_add(1, std::memory_order_relaxed);
  sum_ns.fetch_add(static_cast<std::uint64_t>(std::llround(seconds * 1e9)),
                   std::memory_order_relaxed);
}

// Label values are route patterns from the route table; escape anyway.
std::string EscapeLabel(std::string_view s) {
  std::string r;
  for (char c : s) {
    if (c == '\\' || c == '"') r.push_back('\\');
    if (c == '\n') {
      r += "\\n";
      continue;
    }
    r.push_back(c);
  }
  return r;
}

}  // namespace

std::string EscapeLabelValue(std::string_view s) { return EscapeLabel(s); }

void DurationHistogram::Observe(double seconds) {
  ObserveBuckets(seconds, kBoundsS, buckets_, count_, sum_ns_);
}

void DurationHistogram::Render(const std::string& name, const std::string& help,
                               std::string& out) const {
  RenderBuckets(name, help, kBoundsS, buckets_, sum_ns_, out);
}

ReasonCounter::ReasonCounter(std::initializer_list<std::string_view> seed) {
  for (std::string_view reason : seed) by_reason_.emplace(std::string(reason), 0);
}

void ReasonCounter::Inc(std::string_view reason, std::uint64_t n) {
  std::lock_guard lock(mu_);
  auto it = by_reason_.find(reason);
  if (it == by_reason_.end()) it = by_reason_.emplace(std::string(reason), 0).first;
  it->second += n;
}

std::uint64_t ReasonCounter::value() const {
  std::lock_guard lock(mu_);
  std::uint64_t total = 0;
  for (const auto& [reason, n] : by_reason_) total += n;
  return total;
}

std::uint64_t ReasonCounter::value(std::string_view reason) const {
  std::lock_guard lock(mu_);
  auto it = by_reason_.find(reason);
  return it == by_reason_.end() ? 0 : it->second;
}

void ReasonCounter::Render(const std::string& name, const std::string& help,
                           std::string& out) const {
  const std::string full = "servodrift_" + name;
  out += "# HELP " + full + " " + help + "\n";
  out += "# TYPE " + full + " counter\n";
  std::lock_guard lock(mu_);
  for (const auto& [reason, n] : by_reason_) {
    out += full + "{reason=\"" + EscapeLabel(reason) + "\"} " + std::to_string(n) + "\n";
  }
}

void RenderProcessMetrics(std::string& out) {
  const auto gauge = [&out](const char* name, const char* type, const char* help, double v) {
    out += std::string("# HELP ") + name + " " + help + "\n";
    out += std::string("# TYPE ") + name + " " + type + "\n";
    out += std::string(name) + " " + FormatDouble(v) + "\n";
  };
  const long ticks = sysconf(_SC_CLK_TCK);
  const long page = sysconf(_SC_PAGESIZE);
  // /proc/self/stat: fields after the parenthesised command name (which may
  // hold spaces); utime and stime are fields 14 and 15, starttime 22,
  // vsize 23, rss 24 (proc(5)).
  std::ifstream stat_in("/proc/self/stat");
  std::string stat((std::istreambuf_iterator<char>(stat_in)), std::istreambuf_iterator<char>());
  const std::size_t close = stat.rfind(')');
  if (close != std::string::npos && ticks > 0 && page > 0) {
    std::istringstream rest(stat.substr(close + 1));
    std::vector<std::string> f;  // f[0] is field 3 (state)
    for (std::string x; rest >> x;) f.push_back(x);
    if (f.size() > 21) {
      const double utime = std::strtod(f[11].c_str(), nullptr);
      const double stime = std::strtod(f[12].c_str(), nullptr);
      const double start_ticks = std::strtod(f[19].c_str(), nullptr);
      const double vsize = std::strtod(f[20].c_str(), nullptr);
      const double rss_pages = std::strtod(f[21].c_str(), nullptr);
      gauge("process_cpu_seconds_total", "counter", "Total user and system CPU time in seconds.",
            (utime + stime) / static_cast<double>(ticks));
      gauge("process_resident_memory_bytes", "gauge", "Resident memory size in bytes.",
            rss_pages * static_cast<double>(page));
      gauge("process_virtual_memory_bytes", "gauge", "Virtual memory size in bytes.", vsize);
      // Boot time from /proc/stat's btime, plus the start in clock ticks.
      std::ifstream boot_in("/proc/stat");
      for (std::string line; std::getline(boot_in, line);) {
        if (line.rfind("btime ", 0) == 0) {
          const double btime = std::strtod(line.c_str() + 6, nullptr);
          gauge("process_start_time_seconds", "gauge",
                "Start time of the process since the Unix epoch in seconds.",
                btime + start_ticks / static_cast<double>(ticks));
          break;
        }
      }
    }
  }
  std::error_code ec;
  std::size_t fds = 0;
  for (std::filesystem::directory_iterator it("/proc/self/fd", ec), end; !ec && it != end;
       it.increment(ec)) {
    ++fds;
  }
  if (!ec)
    gauge("process_open_fds", "gauge", "Number of open file descriptors.",
          static_cast<double>(fds));
  std::ifstream limits("/proc/self/limits");
  for (std::string line; std::getline(limits, line);) {
    if (line.rfind("Max open files", 0) == 0) {
      std::istringstream in(line.substr(14));
      double soft = 0;
      if (in >> soft) {
        gauge("process_max_fds", "gauge", "Maximum number of open file descriptors.", soft);
      }
      break;
    }
  }
}

void LatencyHistogram::Observe(double seconds) {
  if (!(seconds > 0)) seconds = 0;
  std::size_t i = 0;
  while (i < kBoundsS.size() && seconds > kBoundsS[i]) ++i;
  buckets_[i].fetch_add(1, std::memory_order_relaxed);
  count_.fetch_add(1, std::memory_order_relaxed);
  sum_ns_.fetch_add(static_cast<std::uint64_t>(std::llround(seconds * 1e9)),
                    std::memory_order_relaxed);
}

void LatencyHistogram::Render(const std::string& name, const std::string& help,
                              std::string& out) const {
  const std::string full = "servodrift_" + name;
  out += "# HELP " + full + " " + help + "\n";
  out += "# TYPE " + full + " histogram\n";
  std::uint64_t cumulative = 0;
  for (std::size_t i = 0; i < kBoundsS.size(); ++i) {
    cumulative += buckets_[i].load(std::memory_order_relaxed);
    out += full + "_bucket{le=\"" + FormatDouble(kBoundsS[i]) + "\"} " +
           std::to_string(cumulative) + "\n";
  }
  cumulative += buckets_.back().load(std::memory_order_relaxed);
  out += full + "_bucket{le=\"+Inf\"} " + std::to_string(cumulative) + "\n";
  out += full + "_sum " + FormatDouble(sum_ns_.load(std::memory_order_relaxed) * 1e-9) + "\n";
  out += full + "_count " + std::to_string(cumulative) + "\n";
}

void Metrics::CountHttpRequest(const std::string& route, int status) {
  std::lock_guard lock(http_mu_);
  ++http_requests_[{route, status}];
}

std::uint64_t Metrics::HttpRequests(const std::string& route, int status) const {
  std::lock_guard lock(http_mu_);
  auto it = http_requests_.find({route, status});
  return it == http_requests_.end() ? 0 : it->second;
}

void Metrics::CountStorageError(const std::string& kind) {
  std::lock_guard lock(http_mu_);
  ++storage_errors_[kind];
}

std::uint64_t Metrics::StorageErrors(const std::string& kind) const {
  std::lock_guard lock(http_mu_);
  auto it = storage_errors_.find(kind);
  return it == storage_errors_.end() ? 0 : it->second;
}

void Metrics::SetRunFailProbability(std::int64_t run, const std::string& gyro,
                                    const std::string& table, double p) {
  std::lock_guard lock(http_mu_);
  run_fail_probability_[run] = RunGauge{gyro, table, p};
}

void Metrics::ClearRunFailProbability(std::int64_t run) {
  std::lock_guard lock(http_mu_);
  run_fail_probability_.erase(run);
}

std::optional<double> Metrics::RunFailProbability(std::int64_t run) const {
  std::lock_guard lock(http_mu_);
  auto it = run_fail_probability_.find(run);
  if (it == run_fail_probability_.end()) return std::nullopt;
  return it->second.p;
}

std::string Metrics::RenderPrometheus() const {
  std::string out;
  out.reserve(4096);
  const auto u = [](std::uint64_t v) { return std::to_string(v); };
  Scalar(out, "counter", "samples_accepted_total", "Samples committed to storage.",
         u(samples_accepted.value()));
  Scalar(out, "counter", "samples_duplicate_total", "Samples already stored (counted, not stored).",
         u(samples_duplicate.value()));
  samples_rejected.Render("samples_rejected_total",
                          "Lines or samples rejected, by reason (parse, invalid, conflict).", out);
  commit_latency.Render("commit_latency_seconds", "Enqueue-to-commit latency of write batches.",
                        out);
  Scalar(out, "gauge", "ingest_queue_depth", "Write batches waiting for the writer thread.",
         std::to_string(queue_depth.value()));
  Scalar(out, "gauge", "live_connections", "Open HTTP connections.",
         std::to_string(live_connections.value()));
  connections_refused.Render("connections_refused_total",
                             "HTTP connections refused, by reason (max_connections_per_address, "
                             "max_connections, reserved_only, shutdown).",
                             out);
  Scalar(out, "gauge", "ingest_connections", "Open TCP ingest connections.",
         std::to_string(ingest_connections.value()));
  ingest_connections_refused.Render(
      "ingest_connections_refused_total",
      "TCP ingest connections refused, by reason (max_connections_per_address, max_connections, "
      "max_pending_hellos, evicted, shutdown).",
      out);
  ingest_hello_refused.Render("ingest_hello_refused_total",
                              "TCP ingest hellos refused, by reason (malformed, refused, "
                              "rate_limited, timeout, evicted, storage, shutdown, error).",
                              out);
  auth_failures.Render("auth_failures_total",
                       "Failed authentications (HTTP and TCP), by reason (bad_token, "
                       "rate_limited).",
                       out);
  Scalar(out, "counter", "fits_run_total", "Fits completed.", u(fits_run.value()));
  Scalar(out, "counter", "fits_failed_total", "Fits that ended in an error.",
         u(fits_failed.value()));
  fit_duration.Render("fit_duration_seconds",
                      "Wall time of one fit (manual and scheduled window fits).", out);
  Scalar(out, "counter", "scheduled_fits_run_total", "Scheduled window fits stored (status ok).",
         u(scheduled_fits_run.value()));
  Scalar(out, "counter", "scheduled_fits_failed_total",
         "Scheduled window results stored as failed.", u(scheduled_fits_failed.value()));
  Scalar(out, "counter", "scheduled_insufficient_data_total",
         "Scheduled windows stored as insufficient_data (below minimum coverage).",
         u(scheduled_insufficient_data.value()));
  Scalar(out, "gauge", "jobs_queued", "Scheduled window jobs waiting in the job table.",
         std::to_string(jobs_queued.value()));
  Scalar(out, "gauge", "storage_degraded",
         "1 while storage fails (disk full, I/O error, ...): writes are retried, not acked.",
         std::to_string(storage_degraded.value()));
  std::lock_guard lock(http_mu_);
  out += "# HELP servodrift_storage_errors_total Storage failures met by the writer, by kind.\n";
  out += "# TYPE servodrift_storage_errors_total counter\n";
  for (const auto& [kind, n] : storage_errors_) {
    out += "servodrift_storage_errors_total{kind=\"" + EscapeLabel(kind) + "\"} " +
           std::to_string(n) + "\n";
  }
  out += "# HELP servodrift_http_requests_total HTTP requests by route and status.\n";
  out += "# TYPE servodrift_http_requests_total counter\n";
  for (const auto& [key, n] : http_requests_) {
    out += "servodrift_http_requests_total{route=\"" + EscapeLabel(key.first) + "\",status=\"" +
           std::to_string(key.second) + "\"} " + std::to_string(n) + "\n";
  }
  out +=
      "# HELP servodrift_run_fail_probability Early verdict of a run in evaluation: probability "
      "that its end-of-window residual std exceeds a limit.\n";
  out += "# TYPE servodrift_run_fail_probability gauge\n";
  for (const auto& [run, g] : run_fail_probability_) {
    out += "servodrift_run_fail_probability{run=\"" + std::to_string(run) + "\",gyro=\"" +
           EscapeLabel(g.gyro) + "\",table=\"" + EscapeLabel(g.table) + "\"} " + FormatDouble(g.p) +
           "\n";
  }
  return out;
}

}  // namespace servodrift::server
