// Settings of `servodrift serve` (see app/config.h).
#include "app/config.h"

#include <arpa/inet.h>
#include <netinet/in.h>

#include <algorithm>
#include <charconv>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <utility>

#include "net/router.h"  // WeakTokenReason
#include "reports/time_zone.h"

namespace servodrift::server {
namespace {

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) {
    s.remove_suffix(1);
  }
  return s;
}

template <typename T>
std::optional<T> ParseNumber(std::string_view s) {
  T v{};
  const char* end = s.data() + s.size();
  auto [p, ec] = std::from_chars(s.data(), end, v);
  if (ec != std::errc() || p != end) return std::nullopt;
  return v;
}

// A numeric IPv4 or IPv6 address in the text form the HTTP server compares
// with (inet_ntop), or nullopt.
std::optional<std::string> CanonicalIp(std::string_view s) {
  const std::string text(s);
  unsigned char buf[sizeof(in6_addr)];
  char out[INET6_ADDRSTRLEN];
  for (const int family : {AF_INET, AF_INET6}) {
    if (::inet_pton(family, text.c_str(), buf) == 1 &&
        ::inet_ntop(family, buf, out, sizeof out) != nullptr) {
      return std::string(out);
    }
  }
  return std::nullopt;
}

// Applies one setting. Returns an error message (without location) or
// nullopt. `key` uses the config-file names.
std::optional<std::string> Apply(ServeConfig& c, std::string_view key, std::string_view value) {
  const std::string v(value);
  if (key == "http_listen" || key == "ingest_listen") {
    auto a = ParseListenAddress(v);
    if (!a) return a.error().message;
    (key == "http_listen" ? c.http_listen : c.ingest_listen) = v;
  } else if (key == "db") {
    if (v.empty()) return std::string("db: empty path");
    c.db_path = v;
  } else if (key == "admin_token") {
    c.admin_token = v;
  } else if (key == "read_token") {
    c.read_token = v;
  } else if (key == "workers") {
    auto n = ParseNumber<int>(value);
    if (!n || *n < 1 || *n > 256) return "workers: expected an integer 1..256, got '" + v + "'";
    c.worker_threads = *n;
  } else if (key == "log_format") {
    if (v != "text" && v != "json") return "log_format: expected text or json, got '" + v + "'";
    c.log_format = v;
  } else if (key == "header_limit_bytes" || key == "body_limit_bytes" || key == "max_connections") {
    auto n = ParseNumber<std::size_t>(value);
    if (!n || *n == 0) return std::string(key) + ": expected a positive integer, got '" + v + "'";
    if (key == "header_limit_bytes") c.limits.header_limit_bytes = *n;
    if (key == "body_limit_bytes") c.limits.body_limit_bytes = *n;
    if (key == "max_connections") c.limits.max_connections = *n;
  } else if (key == "reserved_connections" || key == "max_connections_per_address" ||
             key == "max_event_streams" || key == "auth_failure_limit") {
    auto n = ParseNumber<std::size_t>(value);
    if (!n || *n > 1'000'000) {
      return std::string(key) + ": expected an integer 0..1000000, got '" + v + "'";
    }
    if (key == "reserved_connections") c.limits.reserved_connections = *n;
    if (key == "max_connections_per_address") c.limits.max_connections_per_address = *n;
    if (key == "max_event_streams") c.limits.max_streams = *n;
    if (key == "auth_failure_limit") c.auth_failure_limit = static_cast<int>(*n);
  } else if (key == "ingest_max_pending_hellos") {
    auto n = ParseNumber<std::size_t>(value);
    if (!n || *n == 0) return std::string(key) + ": expected a positive integer, got '" + v + "'";
    c.ingest_max_pending_hellos = *n;
  } else if (key == "stream_write_timeout_s" || key == "ingest_hello_timeout_s" ||
             key == "auth_failure_window_s") {
    auto s = ParseNumber<double>(value);
    if (!s || !(*s > 0) || *s > 86400) {
      return std::string(key) + ": expected seconds in (0, 86400], got '" + v + "'";
    }
    const auto ms =
        std::chrono::milliseconds(std::max<std::int64_t>(1, static_cast<std::int64_t>(*s * 1000)));
    if (key == "stream_write_timeout_s") c.limits.stream_write_timeout = ms;
    if (key == "ingest_hello_timeout_s") c.ingest_hello_timeout = ms;
    if (key == "auth_failure_window_s") c.auth_failure_window = ms;
  } else if (key == "trusted_proxies") {
    std::vector<std::string> list;
    std::string_view rest = value;
    while (!rest.empty()) {
      const std::size_t comma = rest.find(',');
      const std::string_view item = Trim(rest.substr(0, comma));
      if (!item.empty()) {
        auto ip = CanonicalIp(item);
        if (!ip) return "trusted_proxies: '" + std::string(item) + "' is not an IP address";
        list.push_back(std::move(*ip));
      }
      if (comma == std::string_view::npos) break;
      rest.remove_prefix(comma + 1);
    }
    c.trusted_proxies = std::move(list);
  } else if (key == "allow_weak_tokens") {
    if (v == "true" || v == "1" || v == "yes") {
      c.allow_weak_tokens = true;
    } else if (v == "false" || v == "0" || v == "no" || v.empty()) {
      c.allow_weak_tokens = false;
    } else {
      return "allow_weak_tokens: expected true or false, got '" + v + "'";
    }
  } else if (key == "stall_factor") {
    auto f = ParseNumber<double>(value);
    if (!f || !(*f >= 1) || *f > 1e6) {
      return "stall_factor: expected a number in [1, 1000000], got '" + v + "'";
    }
    c.stall_factor = *f;
  } else if (key == "stall_min_s") {
    auto f = ParseNumber<double>(value);
    if (!f || !(*f > 0) || *f > 7 * 86400) {
      return "stall_min_s: expected seconds in (0, 604800], got '" + v + "'";
    }
    c.stall_min_s = *f;
  } else if (key == "read_timeout_s") {
    auto s = ParseNumber<double>(value);
    if (!s || !(*s > 0) || *s > 86400) {
      return "read_timeout_s: expected seconds in (0, 86400], got '" + v + "'";
    }
    c.limits.read_timeout = std::chrono::milliseconds(static_cast<std::int64_t>(*s * 1000));
  } else if (key == "ingest_idle_timeout_s") {
    auto s = ParseNumber<double>(value);
    if (!s || !(*s > 0) || *s > 7 * 86400) {
      return "ingest_idle_timeout_s: expected seconds in (0, 604800], got '" + v + "'";
    }
    c.ingest_idle_timeout = std::chrono::milliseconds(static_cast<std::int64_t>(*s * 1000));
  } else if (key == "idle_timeout_h") {
    auto h = ParseNumber<double>(value);
    if (!h || !(*h >= 0) || *h > 24 * 365) {
      return "idle_timeout_h: expected hours in [0, 8760] (0: off), got '" + v + "'";
    }
    c.idle_timeout_h = *h;
  } else if (key == "deleted_retention_days") {
    auto d = ParseNumber<double>(value);
    if (!d || !(*d >= 0) || *d > 3650) {
      return "deleted_retention_days: expected days in [0, 3650], got '" + v + "'";
    }
    c.deleted_retention_days = *d;
  } else if (key == "early_stop_probability" || key == "early_warn_probability" ||
             key == "early_min_fraction") {
    auto p = ParseNumber<double>(value);
    const bool fraction = key == "early_min_fraction";
    if (!p || !(fraction ? *p >= 0 : *p > 0) || !(*p <= 1)) {
      return std::string(key) +
             (fraction ? ": expected a fraction in [0, 1], got '"
                       : ": expected a probability in (0, 1], got '") +
             v + "'";
    }
    if (key == "early_stop_probability") c.early_stop_probability = *p;
    if (key == "early_warn_probability") c.early_warn_probability = *p;
    if (fraction) c.early_min_fraction = *p;
  } else if (key == "early_refresh_s") {
    auto s = ParseNumber<double>(value);
    if (!s || !(*s >= 0) || *s > 86400) {
      return "early_refresh_s: expected seconds in [0, 86400] (0: off), got '" + v + "'";
    }
    c.early_refresh = std::chrono::milliseconds(static_cast<std::int64_t>(*s * 1000));
  } else if (key == "report_time") {
    auto t = ParseTimeOfDay(value);
    if (!t) return "report_time: expected HH:MM (00:00..23:59), got '" + v + "'";
    c.report_time = *t;
  } else if (key == "reports_dir") {
    c.reports_dir = v;
  } else if (key == "web_root") {
    c.web_root = v;
  } else if (key == "tls_cert") {
    c.tls_cert = v;
  } else if (key == "tls_key") {
    c.tls_key = v;
  } else if (key == "startup_check") {
    if (v != "quick" && v != "full" && v != "off") {
      return "startup_check: expected quick, full or off, got '" + v + "'";
    }
    c.startup_check = v;
  } else if (key == "startup_check_timeout_s") {
    auto s = ParseNumber<double>(value);
    if (!s || !(*s > 0) || *s > 86400) {
      return "startup_check_timeout_s: expected seconds in (0, 86400], got '" + v + "'";
    }
    c.startup_check_timeout = std::chrono::milliseconds(static_cast<std::int64_t>(*s * 1000));
  } else if (key == "default_latitude_deg") {
    if (v.empty()) {
      c.default_latitude_deg.reset();
    } else {
      auto d = ParseNumber<double>(value);
      if (!d || !(*d >= -90 && *d <= 90)) {
        return "default_latitude_deg: expected degrees in [-90, 90], got '" + v + "'";
      }
      c.default_latitude_deg = *d;
    }
  } else if (key == "timezone") {
    if (auto why = TimeZoneProblem(v)) return "timezone: " + *why;
    c.timezone = v;
  } else if (key == "auto_create_gyros") {
    if (v == "true" || v == "1" || v == "yes") {
      c.auto_create_gyros = true;
    } else if (v == "false" || v == "0" || v == "no" || v.empty()) {
      c.auto_create_gyros = false;
    } else {
      return "auto_create_gyros: expected true or false, got '" + v + "'";
    }
  } else {
    return "unknown key '" + std::string(key) + "'";
  }
  return std::nullopt;
}

// Where tls_cert and tls_key were last set ("FILE:LINE" or the variable), for
// the both-or-neither check once every source is applied.
struct TlsOrigins {
  std::string cert, key;
  bool cert_in_file = false, key_in_file = false;

  void Note(std::string_view setting, std::string where, bool in_file) {
    if (setting == "tls_cert") {
      cert = std::move(where);
      cert_in_file = in_file;
    } else if (setting == "tls_key") {
      key = std::move(where);
      key_in_file = in_file;
    }
  }
};

core::Result<ServeConfig> ParseText(std::string_view text, const std::string& name,
                                    ServeConfig into, TlsOrigins* origins) {
  int line_no = 0;
  while (!text.empty()) {
    const std::size_t nl = text.find('\n');
    std::string_view line = text.substr(0, nl);
    text = nl == std::string_view::npos ? std::string_view() : text.substr(nl + 1);
    ++line_no;
    line = Trim(line);
    if (line.empty() || line.front() == '#') continue;
    const auto where = name + ":" + std::to_string(line_no) + ": ";
    const std::size_t eq = line.find('=');
    if (eq == std::string_view::npos) {
      return core::Error{core::ErrorCode::kConfigParse, where + "expected 'key = value'"};
    }
    const std::string_view key = Trim(line.substr(0, eq));
    std::string_view value = Trim(line.substr(eq + 1));
    if (key.empty())
      return core::Error{core::ErrorCode::kConfigParse, where + "missing key before '='"};
    if (value.size() >= 2 && value.front() == '"' && value.back() == '"') {
      value = value.substr(1, value.size() - 2);
    } else if (!value.empty() && value.front() == '"') {
      return core::Error{core::ErrorCode::kConfigParse, where + "unterminated quoted value"};
    }
    if (auto err = Apply(into, key, value))
      return core::Error{core::ErrorCode::kConfigParse, where + *err};
    if (origins != nullptr) origins->Note(key, name + ":" + std::to_string(line_no), true);
  }
  return into;
}

}  // namespace

std::optional<TimeOfDay> ParseTimeOfDay(std::string_view text) {
  const std::size_t colon = text.find(':');
  if (colon == std::string_view::npos || colon == 0 || colon > 2) return std::nullopt;
  const std::string_view mm = text.substr(colon + 1);
  if (mm.size() != 2) return std::nullopt;
  auto h = ParseNumber<unsigned>(text.substr(0, colon));
  auto m = ParseNumber<unsigned>(mm);
  if (!h || !m || *h > 23 || *m > 59) return std::nullopt;
  return TimeOfDay{static_cast<int>(*h), static_cast<int>(*m)};
}

EnvLookup ProcessEnv() {
  return [](const char* name) -> std::optional<std::string> {
    const char* v = std::getenv(name);  // NOLINT(concurrency-mt-unsafe): read at start
    if (v == nullptr) return std::nullopt;
    return std::string(v);
  };
}

namespace {
constexpr EnvSetting kEnv[] = {
    {"SERVODRIFT_HTTP_LISTEN", "http_listen", "HTTP address HOST:PORT (default 127.0.0.1:8080)"},
    {"SERVODRIFT_INGEST_LISTEN", "ingest_listen",
     "TCP ingest address HOST:PORT (default 127.0.0.1:7411)"},
    {"SERVODRIFT_DB", "db", "SQLite database path (default ./var/servodrift.db)"},
    {"SERVODRIFT_ADMIN_TOKEN", "admin_token",
     "bearer token of the admin routes (unset: generated and printed at start)"},
    {"SERVODRIFT_READ_TOKEN", "read_token", "bearer token of the read routes (unset: reads open)"},
    {"SERVODRIFT_WORKERS", "workers", "worker threads, HTTP I/O and fits (default 2)"},
    {"SERVODRIFT_LOG_FORMAT", "log_format", "text | json (default text)"},
    {"SERVODRIFT_REPORT_TIME", "report_time", "HH:MM local time of the nightly report (02:00)"},
    {"SERVODRIFT_REPORTS_DIR", "reports_dir",
     "directory the nightly reports are also written to (unset: database only)"},
    {"SERVODRIFT_WEB_ROOT", "web_root", "directory of the dashboard's files, served at /"},
    {"SERVODRIFT_TLS_CERT", "tls_cert", "PEM certificate chain (with SERVODRIFT_TLS_KEY: TLS)"},
    {"SERVODRIFT_TLS_KEY", "tls_key", "PEM private key (with SERVODRIFT_TLS_CERT)"},
    {"SERVODRIFT_STARTUP_CHECK", "startup_check",
     "database check before serving: quick | full | off (default quick)"},
    {"SERVODRIFT_ALLOW_WEAK_TOKENS", "allow_weak_tokens",
     "true: accept admin/read tokens under 128 bits"},
    {"SERVODRIFT_DEFAULT_LATITUDE_DEG", "default_latitude_deg",
     "latitude of a table created without latitude_deg (unset: required)"},
    {"SERVODRIFT_TIMEZONE", "timezone",
     "IANA zone the dashboard and report HTML show times in (default UTC)"},
    {"SERVODRIFT_AUTO_CREATE_GYROS", "auto_create_gyros",
     "true: a table hello for an unknown gyro serial opens a run without new_gyro=1"},
    {"SERVODRIFT_STALL_FACTOR", "stall_factor",
     "an open run is stalled after this many expected sample intervals without data (10)"},
    {"SERVODRIFT_STALL_MIN_S", "stall_min_s", "... and after at least this many seconds (30)"},
    {"SERVODRIFT_EARLY_STOP_PROBABILITY", "early_stop_probability",
     "P(fail) at which a run in evaluation is told to stop, (0, 1] (0.99)"},
    {"SERVODRIFT_EARLY_REFRESH_S", "early_refresh_s",
     "seconds between early-verdict refreshes (30; 0: off)"},
};
}  // namespace

std::span<const EnvSetting> ServeEnvironment() { return kEnv; }

std::string ServeEnvironmentHelp() {
  std::string out = "Environment (config file < environment < flags):\n";
  for (const EnvSetting& e : kEnv) {
    std::string line = std::string("  ") + e.var;
    if (line.size() < 34) line.resize(34, ' ');
    out += line + " " + e.meaning + " [config key " + e.key + "]\n";
  }
  out +=
      "The config file (--config) takes the same keys, one `key = value` a line, and more "
      "(limits, timeouts); see README.md, \"Configuration\".";
  return out;
}

std::optional<std::string> TimeZoneProblem(std::string_view name) {
  // The reports' own check (reports/time_zone.h), so a zone the service
  // accepts is one every report can print in.
  return TimeZoneNameProblem(name);
}

core::Result<ServeConfig> ParseConfigText(std::string_view text, const std::string& name,
                                          ServeConfig into) {
  return ParseText(text, name, std::move(into), nullptr);
}

std::optional<core::Error> CheckTokens(const ServeConfig& c) {
  if (!c.admin_token.empty() && c.admin_token == c.read_token) {
    return core::Error{core::ErrorCode::kConfigValue,
                       "read_token equals admin_token: the read token must differ from the "
                       "admin token (anyone who may read could administer)"};
  }
  if (c.allow_weak_tokens) return std::nullopt;
  for (const auto& [name, token] :
       {std::pair<const char*, const std::string&>{"admin_token", c.admin_token},
        std::pair<const char*, const std::string&>{"read_token", c.read_token}}) {
    if (token.empty()) continue;
    if (auto why = WeakTokenReason(token)) {
      return core::Error{
          core::ErrorCode::kConfigValue,
          std::string(name) + " is too weak: " + *why +
              " (a token needs at least 128 bits: 32 hex digits, 22 base64 characters or 20 "
              "other printable characters, at least 8 of them distinct; e.g. `openssl rand "
              "-hex 32`; allow_weak_tokens = true or --allow-weak-tokens accepts it)"};
    }
  }
  return std::nullopt;
}

core::Result<ServeConfig> LoadConfig(const ConfigOverrides& flags, const EnvLookup& env) {
  ServeConfig c;
  TlsOrigins tls_from;
  if (flags.config_file) {
    std::ifstream in(*flags.config_file, std::ios::binary);
    if (!in)
      return core::Error{core::ErrorCode::kConfigIo,
                         "cannot read config file '" + *flags.config_file + "'"};
    std::stringstream ss;
    ss << in.rdbuf();
    auto parsed = ParseText(ss.str(), *flags.config_file, std::move(c), &tls_from);
    if (!parsed) return parsed.error();
    c = std::move(parsed).value();
  }
  for (const auto& [var, key, meaning] : ServeEnvironment()) {
    if (auto v = env(var)) {
      if (auto err = Apply(c, key, *v)) {
        return core::Error{core::ErrorCode::kConfigValue, std::string(var) + ": " + *err};
      }
      tls_from.Note(key, var, false);
    }
  }
  // TLS needs both files; one alone is a mistake, named where it was made.
  if (c.tls_cert.empty() != c.tls_key.empty()) {
    const bool cert = !c.tls_cert.empty();
    const std::string& where = cert ? tls_from.cert : tls_from.key;
    const bool in_file = cert ? tls_from.cert_in_file : tls_from.key_in_file;
    const std::string what =
        cert ? "tls_cert is set but tls_key is not" : "tls_key is set but tls_cert is not";
    return core::Error{in_file ? core::ErrorCode::kConfigParse : core::ErrorCode::kConfigValue,
                       where + ": " + what + " (TLS needs both, or neither)"};
  }
  const auto flag = [&](const char* name, const char* key,
                        const std::optional<std::string>& v) -> std::optional<core::Error> {
    if (!v) return std::nullopt;
    if (auto err = Apply(c, key, *v))
      return core::Error{core::ErrorCode::kConfigValue, std::string(name) + ": " + *err};
    return std::nullopt;
  };
  if (auto e = flag("--http-listen", "http_listen", flags.http_listen)) return *e;
  if (auto e = flag("--ingest-listen", "ingest_listen", flags.ingest_listen)) return *e;
  if (auto e = flag("--db", "db", flags.db_path)) return *e;
  if (auto e = flag("--log-format", "log_format", flags.log_format)) return *e;
  if (auto e = flag("--web-root", "web_root", flags.web_root)) return *e;
  if (auto e = flag("--stall-factor", "stall_factor", flags.stall_factor)) return *e;
  if (auto e = flag("--stall-min-s", "stall_min_s", flags.stall_min_s)) return *e;
  if (auto e = flag("--early-stop-probability", "early_stop_probability",
                    flags.early_stop_probability)) {
    return *e;
  }
  if (flags.worker_threads) {
    if (auto e = flag("--workers", "workers", std::to_string(*flags.worker_threads))) return *e;
  }
  if (flags.allow_weak_tokens) c.allow_weak_tokens = true;
  if (auto e = CheckTokens(c)) return *e;
  return c;
}

}  // namespace servodrift::server
