// The nightly acceptance report: at a wall-clock time of the lab's zone
// (config report_time, default 02:00, in config timezone) a report of every campaign evaluated
// since the previous nightly report (reports/report_from_store.h), stored in the
// database and optionally written to a directory.
//
// Continuity: each nightly report covers [since, until) with since = the
// previous nightly report's until (0 for the first) and until = now, so a
// result is in exactly one nightly report even when the service was down at
// report time (it lands in the next one). The "day" of a nightly report is
// thus from report_time to report_time on the lab's wall clock: 24 h, or 23 /
// 25 h across a daylight-saving change (NextReportTime). A report is made even when nothing
// was evaluated (an empty report records that).
//
// Wiring (serve.cc):
//   NightlyReporter nightly(opts, &writer);   // after the writer
//   nightly.Start();
//   ...
//   nightly.Stop();                           // before writer.Stop()
#pragma once

#include <condition_variable>
#include <cstdint>
#include <ctime>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include "core/result.h"
#include "reports/time_zone.h"

namespace servodrift::server {

class IngestWriter;

// The first time strictly after `now` at which the wall clock of `zone` (the
// lab's, config `timezone`; not the process's TZ) shows hour:minute:00
// (LabTimeZone::NextWallClock): one report per local day, days of 23 or 25
// hours across a DST change included; a time skipped by the change maps to
// the corresponding time after it, a time that happens twice to its first
// occurrence. Precondition: hour 0..23, minute 0..59.
std::time_t NextReportTime(std::time_t now, int hour, int minute, const LabTimeZone& zone);

struct NightlyOptions {
  int hour = 2, minute = 0;  // wall-clock time of the report in `zone`
  // The lab's zone: when the report is made, and the zone its times are
  // printed in (recorded in the report, ReportRequest::timezone).
  LabTimeZone zone;
  // When set, each nightly report is also written there as report-<id>.json
  // and report-<id>.html (temporary file + rename, so readers never see a
  // partial file). Created if missing.
  std::string reports_dir;
  int figure_points = 2000;
  // The wall clock as Unix seconds (tests inject one).
  std::function<double()> now;
};

// What RunNow made.
struct NightlyResult {
  std::int64_t report_id = 0;
  double since = 0, until = 0;
  std::int64_t campaigns = 0;
  // Gyro models whose control charts fire a Nelson rule (summary
  // "out_of_control_models"; also logged as a warning).
  std::size_t out_of_control_models = 0;
};

class NightlyReporter {
 public:
  // Borrows `writer` (must outlive this object). Starts nothing.
  NightlyReporter(NightlyOptions options, IngestWriter* writer);
  // Stop().
  ~NightlyReporter();
  NightlyReporter(const NightlyReporter&) = delete;
  NightlyReporter& operator=(const NightlyReporter&) = delete;

  // Starts the timer thread. Idempotent.
  void Start();
  // Wakes and joins the thread; a report in progress finishes (or gives up
  // saving if the writer refuses). Idempotent. Call before stopping the writer.
  void Stop();

  // Makes, saves and (with reports_dir) writes one nightly report now, on the
  // calling thread; what the timer does at report time. Serialised with the
  // timer's own runs. Saving retries while the writer's queue is full, until
  // Stop(). Errors: those of MakeReport and the save, "stopped", "io_error"
  // (file writing; the report is stored nonetheless).
  core::Result<NightlyResult> RunNow();

 private:
  void Loop();

  NightlyOptions options_;
  IngestWriter* writer_;
  std::mutex run_mu_;  // serialises RunNow
  std::mutex mu_;      // guards stopping_, started_
  std::condition_variable cv_;
  bool stopping_ = false;
  bool started_ = false;
  std::thread thread_;
};

}  // namespace servodrift::server
