// Metrics registry and its Prometheus rendering (see metrics/metrics.h).
#include "metrics/metrics.h"

#include <cmath>
#include <cstdio>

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

// Label values are route patterns from the route table; escape anyway.
std::string EscapeLabel(const std::string& s) {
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
  Scalar(out, "counter", "samples_rejected_total", "Samples rejected (invalid or conflicting).",
         u(samples_rejected.value()));
  commit_latency.Render("commit_latency_seconds", "Enqueue-to-commit latency of write batches.",
                        out);
  Scalar(out, "gauge", "ingest_queue_depth", "Write batches waiting for the writer thread.",
         std::to_string(queue_depth.value()));
  Scalar(out, "gauge", "live_connections", "Open HTTP connections.",
         std::to_string(live_connections.value()));
  Scalar(out, "counter", "connections_refused_total", "Connections refused over the cap.",
         u(connections_refused.value()));
  Scalar(out, "gauge", "ingest_connections", "Open TCP ingest connections.",
         std::to_string(ingest_connections.value()));
  Scalar(out, "counter", "ingest_connections_refused_total",
         "TCP ingest connections refused over the cap.", u(ingest_connections_refused.value()));
  Scalar(out, "counter", "ingest_hello_refused_total",
         "TCP ingest hellos refused (malformed, wrong token, inactive run, timeout).",
         u(ingest_hello_refused.value()));
  Scalar(out, "counter", "fits_run_total", "Fits completed.", u(fits_run.value()));
  Scalar(out, "counter", "fits_failed_total", "Fits that ended in an error.",
         u(fits_failed.value()));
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
