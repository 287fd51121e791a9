// Settings of `servodrift serve` and where they come from.
//
// Precedence, lowest to highest: built-in defaults < config file <
// environment variables < command-line flags.
//
// Config file format: UTF-8 text, one `key = value` per line; blank lines and
// lines whose first non-blank character is '#' are ignored; spaces around key
// and value are trimmed; a value may be wrapped in double quotes. Keys:
//   http_listen, ingest_listen   HOST:PORT (port 0: pick a free port)
//   db                           SQLite database path (":memory:" allowed)
//   admin_token, read_token      bearer tokens (read_token empty: reads open)
//   workers                      worker threads (HTTP I/O and fit pool), ≥ 1
//   log_format                   text | json
//   header_limit_bytes, body_limit_bytes, read_timeout_s, max_connections
//   reserved_connections         HTTP connections beyond max_connections for
//                                /healthz, /readyz and admin requests
//                                (default 16; 0: none)
//   max_connections_per_address  connections from one IP address, HTTP and
//                                ingest each (default 128; 0: no limit)
//   max_event_streams            Server-Sent Events streams open at once
//                                (default 32)
//   stream_write_timeout_s       an event-stream chunk not written within
//                                this (client not reading) drops it (10)
//   ingest_hello_timeout_s       TCP ingest: seconds from the connect to the
//                                hello line (default 5; read_timeout_s if
//                                shorter)
//   ingest_max_pending_hellos    TCP ingest: connections without a hello
//                                yet, at most (default 64; the oldest is
//                                dropped for a newcomer)
//   auth_failure_limit, auth_failure_window_s
//                                failed authentications (HTTP bearer
//                                tokens, ingest hellos) per client address:
//                                a burst of auth_failure_limit, regained
//                                over the window (default 10 per 60 s);
//                                beyond: 429 / a refused hello. 0: off
//   trusted_proxies              comma-separated peer IP addresses (a local
//                                reverse proxy) whose X-Real-IP header names
//                                the client for the failed-authentication
//                                limit (default none)
//   allow_weak_tokens            true: accept admin/read tokens under 128
//                                bits (default false; see CheckTokens)
//   ingest_idle_timeout_s        TCP ingest: seconds without input before a
//                                connection is closed (blank lines count)
//   idle_timeout_h               hours without a commit of samples after
//                                which an active run is finished (reason
//                                idle_timeout) and its campaign evaluated
//                                with what exists (default 0: off)
//   deleted_retention_days       days a deleted run is kept (restorable)
//                                before its data is purged (default 30)
//   stall_factor, stall_min_s    an open run's stream is "stalled" after
//                                max(stall_factor × its expected interval,
//                                stall_min_s) without a committed sample
//                                (default 10 and 30 s; storage/run_activity.h)
//   report_time                  HH:MM of the nightly report on the wall
//                                clock of `timezone`
//                                (24 h clock, default 02:00)
//   reports_dir                  directory the nightly reports are also
//                                written to (empty: database only)
//   web_root                     directory of the dashboard's files (web/dist
//                                after `npm run build`); served at / (empty:
//                                <binary>/../share/servodrift/web if present)
//   tls_cert, tls_key            PEM certificate chain and private key: when
//                                set (both, or neither — one alone is an
//                                error naming where it was set), the HTTP and
//                                the TCP ingest listeners speak TLS only.
//                                Relative paths are taken from the working
//                                directory; an empty value unsets. The files
//                                are read by `serve` at start-up.
//   default_latitude_deg         latitude (degrees, -90..90) of a table
//                                created without latitude_deg (unset: the
//                                field is required)
//   timezone                     IANA zone name times are shown in by the
//                                dashboard and report HTML, and the zone of
//                                report_time (default UTC)
//   auto_create_gyros            true: a table hello naming an unknown gyro
//                                serial opens a run without new_gyro=1
//                                (default false: refused, close serials
//                                listed)
//   early_stop_probability       the early verdict of a run in evaluation
//                                (campaigns/early_verdicts.h) recommends
//                                stopping at P(fail) ≥ this, (0, 1]
//                                (default 0.99)
//   early_warn_probability       ... shows at_risk at P(fail) ≥ this (0.5)
//   early_min_fraction           ... never recommends stopping before this
//                                share of the evaluation window, [0, 1] (0.1)
//   early_refresh_s              ... is refreshed at most this often, s
//                                (default 30; 0: off)
// An unknown key, a malformed line or a bad value is an error that names the
// file and the line ("FILE:LINE: ...").
//
// Environment: the variables of ServeEnvironment() (one list, used by
// LoadConfig and by `serve --help`).
// Flags: --allow-weak-tokens, --stall-factor, --stall-min-s,
// --early-stop-probability.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"
#include "net/listen.h"  // ListenAddress, ServerLimits

namespace servodrift::server {

// A local wall-clock time of day.
struct TimeOfDay {
  int hour = 0;    // 0..23
  int minute = 0;  // 0..59
};

// "HH:MM" (one or two digit hour 0..23, two digit minute 00..59); nullopt
// for anything else.
std::optional<TimeOfDay> ParseTimeOfDay(std::string_view text);

// Why `name` is not a usable time zone (nullopt: it is): "UTC", or an IANA
// name of the OS time zone database /usr/share/zoneinfo
// (TimeZoneNameProblem, reports/time_zone.h).
std::optional<std::string> TimeZoneProblem(std::string_view name);

struct ServeConfig {
  std::string http_listen = "127.0.0.1:8080";
  std::string ingest_listen = "127.0.0.1:7411";
  std::string db_path = "./var/servodrift.db";
  std::string admin_token;  // empty: generated at start (store.h GenerateToken)
  std::string read_token;   // empty: reads need no token
  int worker_threads = 2;
  std::string log_format = "text";  // "text" or "json"
  ServerLimits limits;
  std::chrono::milliseconds ingest_idle_timeout{600'000};
  TimeOfDay report_time{2, 0};         // nightly report, wall clock of `timezone`
  double idle_timeout_h = 0;           // SchedulerOptions::idle_timeout_h; 0: off
  double deleted_retention_days = 30;  // SchedulerOptions / ApiOptions
  std::string reports_dir;             // empty: reports are only stored in the database
  std::string web_root;  // dashboard files; empty: see serve.h (installed copy or none)
  std::string tls_cert;  // PEM chain; empty (with tls_key): no TLS
  std::string tls_key;   // PEM private key
  // Corruption check of an existing database before serving (db_check.h):
  // "quick" (default), "full" or "off"; a check still running after
  // startup_check_timeout is reported incomplete and the server starts.
  std::string startup_check = "quick";
  std::chrono::milliseconds startup_check_timeout{60'000};
  std::chrono::milliseconds ingest_hello_timeout{5'000};
  std::size_t ingest_max_pending_hellos = 64;
  int auth_failure_limit = 10;  // failures per address before 429; 0: no limit
  std::chrono::milliseconds auth_failure_window{60'000};  // to regain auth_failure_limit
  bool allow_weak_tokens = false;
  std::vector<std::string> trusted_proxies;  // IP addresses, as text
  // The latitude of a table created without latitude_deg (the lab's site);
  // unset: POST /api/v1/tables requires latitude_deg.
  std::optional<double> default_latitude_deg;
  // IANA time-zone name the dashboard and report HTML show times in
  // ("UTC", "Europe/Paris"); checked at load against the system's zoneinfo.
  std::string timezone = "UTC";
  // A table hello naming a gyro serial the store has never seen opens a run
  // only with new_gyro=1, or always when this is true.
  bool auto_create_gyros = false;
  double stall_factor = 10;  // × a run's expected interval: stalled after that
  double stall_min_s = 30;   // ... and at least this long
  // The early verdict (campaigns/early_verdicts.h, core/early_verdict.h).
  double early_stop_probability = 0.99;
  double early_warn_probability = 0.5;
  double early_min_fraction = 0.10;
  std::chrono::milliseconds early_refresh{30'000};
};

// One SERVODRIFT_* environment variable: its name, the config-file key it
// sets and what it means. LoadConfig reads exactly these; `serve --help`
// lists them.
struct EnvSetting {
  const char* var;
  const char* key;
  const char* meaning;
};
std::span<const EnvSetting> ServeEnvironment();

// The `serve --help` footer: every ServeEnvironment() variable and meaning.
std::string ServeEnvironmentHelp();

// Values given on the command line; unset fields leave lower sources alone.
struct ConfigOverrides {
  std::optional<std::string> config_file;
  std::optional<std::string> http_listen;
  std::optional<std::string> ingest_listen;
  std::optional<std::string> db_path;
  std::optional<int> worker_threads;
  std::optional<std::string> log_format;
  std::optional<std::string> web_root;
  bool allow_weak_tokens = false;           // --allow-weak-tokens
  std::optional<std::string> stall_factor;  // --stall-factor
  std::optional<std::string> stall_min_s;   // --stall-min-s
  // --early-stop-probability
  std::optional<std::string> early_stop_probability;
};

// Reads an environment variable; nullopt when unset. Tests inject a map.
using EnvLookup = std::function<std::optional<std::string>(const char* name)>;

// The process environment (std::getenv).
EnvLookup ProcessEnv();

// Applies the config file `flags.config_file` (if set), then `env`, then
// `flags` to the defaults and validates the result. Errors:
//   "config_io"     the file cannot be read (message names it)
//   "config_parse"  "FILE:LINE: ..." for a malformed line, unknown key or bad
//                   value in the file
//   "config_value"  a bad value from the environment or a flag (names it)
// tls_cert without tls_key (or the reverse) after every source is applied is
// "config_parse" naming FILE:LINE when the lone one was set in the file, else
// "config_value" naming the variable.
core::Result<ServeConfig> LoadConfig(const ConfigOverrides& flags, const EnvLookup& env);

// Parses config-file text (`name` is used in error messages only) on top of
// `into`. Errors as LoadConfig ("config_parse").
// The admin and read tokens, once every source is applied: read_token equal
// to a non-empty admin_token is always refused; unless allow_weak_tokens, a
// set token that net/router.h WeakTokenReason finds under 128 bits is
// refused. Error "config_value" naming the setting and the rule.
std::optional<core::Error> CheckTokens(const ServeConfig& c);

core::Result<ServeConfig> ParseConfigText(std::string_view text, const std::string& name,
                                          ServeConfig into);

}  // namespace servodrift::server
