// The JSON HTTP API of `servodrift serve` on the Store: the
// route table and its handlers. Transport-free: Handle() takes a Request and
// replies a Response, so tests call it without a socket.
//
// Threads: Handle() may be called from any thread (the HTTP I/O threads).
// Reads run on the calling thread on a pooled StoreReader (file database) or
// on the writer's connection between group commits (":memory:"). Writes are
// jobs of the IngestWriter, answered after COMMIT. Fits run on a fixed
// worker pool (boost::asio::thread_pool), never on an I/O thread; at most
// max_pending_fits wait or run, beyond that 503 "busy".
#pragma once

#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "net/router.h"

namespace servodrift::server {

class IngestWriter;
class Scheduler;
class StaticFiles;
struct Metrics;

struct ApiOptions {
  std::string admin_token;  // required (non-empty) for admin routes
  std::string read_token;   // empty: reads open
  int fit_threads = 2;
  std::size_t max_pending_fits = 8;
  // Samples listed by GET …/samples when max_points is not given, and its cap.
  int default_max_points = 2000;
  int max_max_points = 1'000'000;
  // Residual points kept with a stored fit (decimated min/max per bucket).
  int stored_residual_points = 20'000;
  // Days a deleted run's samples are kept before the purge (shown as the
  // run's lifecycle.purge_after; the scheduler purges:
  // SchedulerOptions::deleted_retention_days).
  double deleted_retention_days = 30;
  // The campaign scheduler (optional, borrowed; must outlive the Api): poked
  // after every committed sample batch and run finish, and asked for the data
  // rate shown in a run's schedule.
  Scheduler* scheduler = nullptr;
  // The dashboard (optional, borrowed; must outlive the Api): a GET outside
  // /api/, /healthz, /readyz and /metrics is answered from these files.
  // Without it, GET / says how to install the dashboard.
  const StaticFiles* web = nullptr;
  // Failed bearer tokens per client address (net/auth_limiter.h), optional;
  // handed to the router (RouterOptions::auth_limiter).
  std::shared_ptr<AuthFailureLimiter> auth_limiter;
  // Latitude of a table created without latitude_deg (unset: required).
  std::optional<double> default_latitude_deg;
  // IANA zone name the dashboard and report HTML show times in (GET
  // /api/v1/config); the default zone of POST /api/v1/reports (its body's
  // "timezone" overrides it) and of a run's report. Must be one
  // LabTimeZone::Find accepts (reports/time_zone.h).
  std::string timezone = "UTC";
  // The stall rule of a run's stream (storage/run_activity.h StreamSettings):
  // an open run is "stalled" after max(stall_factor × its expected interval,
  // stall_min_s) without a committed sample.
  double stall_factor = 10;
  double stall_min_s = 30;
};

class Api {
 public:
  // Borrows `writer` and `metrics` (both must outlive the Api). Opens reader
  // connections lazily on writer->db_path() unless it is ":memory:".
  Api(ApiOptions options, IngestWriter* writer, Metrics* metrics);
  // Stop().
  ~Api();
  Api(const Api&) = delete;
  Api& operator=(const Api&) = delete;

  // The RequestHandler of the HTTP server: the dashboard's files, else the
  // route table. Replies exactly once.
  void Handle(Request req, Reply reply);

  // Handle() and wait: for tests and in-process callers.
  Response Call(Request req);

  // Whether `token` is the bootstrap admin token or a named, unrevoked key
  // with the admin role: what the HTTP server's reserved connections serve
  // besides health probes (net/http_server.h). Reads the key table.
  bool IsAdminToken(std::string_view token);

  // Stops taking fits, waits for those queued or running, joins the pool.
  // Idempotent. Call before stopping the writer.
  void Stop();

  const Router& router() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace servodrift::server
