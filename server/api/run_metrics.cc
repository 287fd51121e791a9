// HTTP API, GET /metrics: the registry (metrics/metrics.h), the build, the
// process, and a gauge per open run of its stream (storage/run_activity.h).
#include <spdlog/spdlog.h>

#include <cstdio>
#include <string>
#include <vector>

#include "api_impl.h"

namespace servodrift::server {
namespace {

std::string FormatValue(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

}  // namespace

// The open runs' stream gauges, at most kMaxRunGauges runs (newest first):
//   servodrift_runs_open                                   open runs
//   servodrift_run_last_sample_age_seconds{run,table,gyro} runs with samples
//   servodrift_run_stalled{run,table,gyro}                 1 while stalled
// Labels come from the store (names of 1–128 bytes, escaped). A failed read
// leaves the run gauges out (logged) rather than failing the scrape.
void Api::Impl::RenderRunMetrics(std::string& out) {
  static constexpr std::size_t kMaxRunGauges = 1000;
  struct Row {
    std::string labels;
    RunStream stream;
  };
  std::vector<Row> rows;
  auto read = readers.With([&](StoreReader& r) -> core::Result<std::size_t> {
    RunFilter f;
    f.status = RunStatus::kActive;
    f.limit = static_cast<int>(kMaxRunGauges);
    auto page = r.ListRuns(f);
    if (!page) return page.error();
    for (const RunInfo& run : page->runs) {
      rows.push_back(Row{"run=\"" + std::to_string(run.id) + "\",table=\"" +
                             EscapeLabelValue(run.table_name) + "\",gyro=\"" +
                             EscapeLabelValue(run.gyro_serial) + "\"",
                         StreamOf(run)});
    }
    return rows.size();
  });
  if (!read) {
    spdlog::warn("metrics: cannot read the open runs: {}", read.error().message);
    return;
  }
  out += "# HELP servodrift_runs_open Open (active) runs.\n";
  out += "# TYPE servodrift_runs_open gauge\n";
  out += "servodrift_runs_open " + std::to_string(rows.size()) + "\n";
  out +=
      "# HELP servodrift_run_last_sample_age_seconds Seconds since the newest commit that "
      "stored samples in an open run.\n";
  out += "# TYPE servodrift_run_last_sample_age_seconds gauge\n";
  for (const Row& row : rows) {
    if (!row.stream.last_sample_age_s) continue;
    out += "servodrift_run_last_sample_age_seconds{" + row.labels + "} " +
           FormatValue(*row.stream.last_sample_age_s) + "\n";
  }
  out +=
      "# HELP servodrift_run_stalled 1 while an open run's stream is stalled (no sample for "
      "max(stall_factor x expected interval, stall_min_s)).\n";
  out += "# TYPE servodrift_run_stalled gauge\n";
  for (const Row& row : rows) {
    out += "servodrift_run_stalled{" + row.labels + "} " +
           (row.stream.state == StreamState::kStalled ? "1" : "0") + "\n";
  }
}

void Api::Impl::MetricsText(Request&, const PathParams&, Reply reply) {
  std::string out = metrics->RenderPrometheus();
  out += "# HELP servodrift_build_info The running build (always 1).\n";
  out += "# TYPE servodrift_build_info gauge\n";
  out += std::string("servodrift_build_info{version=\"") + EscapeLabelValue(SERVODRIFT_VERSION) +
         "\"} 1\n";
  RenderRunMetrics(out);
  RenderProcessMetrics(out);
  reply(Response::Text(200, std::move(out), "text/plain; version=0.0.4"));
}

}  // namespace servodrift::server
