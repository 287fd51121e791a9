// `servodrift serve` (see app/serve.h).
#include "app/serve.h"

#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include "api/api.h"
#include "campaigns/scheduler.h"
#include "ingest/ingest_server.h"
#include "metrics/metrics.h"
#include "net/auth_limiter.h"
#include "net/http_server.h"
#include "net/static_files.h"
#include "reports/nightly.h"
#include "storage/db_check.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "tls/tls.h"

namespace servodrift::server {
namespace {

constexpr int kExitOk = 0;
constexpr int kExitConfig = 1;
constexpr int kExitRuntime = 2;
constexpr auto kDrain = std::chrono::seconds(10);

// %* in a pattern: the message as a JSON string body (escaped).
class JsonEscapedMessage : public spdlog::custom_flag_formatter {
 public:
  void format(const spdlog::details::log_msg& msg, const std::tm&,
              spdlog::memory_buf_t& dest) override {
    static constexpr char kHex[] = "0123456789abcdef";
    for (char c : msg.payload) {
      const auto u = static_cast<unsigned char>(c);
      if (c == '"' || c == '\\') {
        dest.push_back('\\');
        dest.push_back(c);
      } else if (u < 0x20) {
        const char esc[] = {'\\', 'u', '0', '0', kHex[u >> 4], kHex[u & 0xF]};
        dest.append(esc, esc + sizeof esc);
      } else {
        dest.push_back(c);
      }
    }
  }
  std::unique_ptr<custom_flag_formatter> clone() const override {
    return spdlog::details::make_unique<JsonEscapedMessage>();
  }
};

// The systemd readiness protocol (sd_notify(3), Type=notify): one datagram
// such as "READY=1" to the unix socket named by $NOTIFY_SOCKET (a leading '@'
// is the abstract namespace). Without the variable nothing happens.
void NotifySystemd(const std::string& state) {
  const char* path = std::getenv("NOTIFY_SOCKET");
  if (path == nullptr || (path[0] != '/' && path[0] != '@')) return;
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::size_t len = std::strlen(path);
  if (len >= sizeof addr.sun_path) return;
  std::memcpy(addr.sun_path, path, len);
  if (addr.sun_path[0] == '@') addr.sun_path[0] = '\0';
  const int fd = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return;
  const auto size = static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + len);
  if (::sendto(fd, state.data(), state.size(), MSG_NOSIGNAL, reinterpret_cast<sockaddr*>(&addr),
               size) < 0) {
    spdlog::warn("sd_notify to {} failed: {}", path, std::strerror(errno));
  }
  ::close(fd);
}

void SetUpLogging(const std::string& format) {
  auto logger = spdlog::get("servodrift");
  if (!logger) logger = spdlog::stderr_color_mt("servodrift");
  if (format == "json") {
    auto f = std::make_unique<spdlog::pattern_formatter>(spdlog::pattern_time_type::utc);
    f->add_flag<JsonEscapedMessage>('*').set_pattern(
        R"({"time":"%Y-%m-%dT%H:%M:%S.%fZ","level":"%l","msg":"%*"})");
    logger->set_formatter(std::move(f));
  } else {
    logger->set_pattern("%Y-%m-%dT%H:%M:%S.%e %l %v");
  }
  spdlog::set_default_logger(logger);
  spdlog::set_level(spdlog::level::info);
  spdlog::flush_on(spdlog::level::info);
}

}  // namespace

int RunServe(const ConfigOverrides& flags) {
  core::Result<ServeConfig> loaded = LoadConfig(flags, ProcessEnv());
  if (!loaded) {
    std::fprintf(stderr, "servodrift serve: %s\n", loaded.error().message.c_str());
    return kExitConfig;
  }
  ServeConfig config = std::move(loaded).value();
  // Installed first, so that a SIGTERM during start-up is not lost: the
  // service then starts, and stops at once, gracefully.
  boost::asio::io_context signals_ioc(1);
  boost::asio::signal_set signals(signals_ioc, SIGINT, SIGTERM);
  int received = 0;
  signals.async_wait([&received](const boost::system::error_code& ec, int sig) {
    if (!ec) received = sig;
  });
  SetUpLogging(config.log_format);
  auto http_addr = ParseListenAddress(config.http_listen);
  if (!http_addr) {
    spdlog::error("{}", http_addr.error().message);
    return kExitConfig;
  }
  auto ingest_addr = ParseListenAddress(config.ingest_listen);
  if (!ingest_addr) {
    spdlog::error("{}", ingest_addr.error().message);
    return kExitConfig;
  }
  // The dashboard, read before the database is touched: web_root,
  // else the installed copy beside the binary (PREFIX/bin/servodrift →
  // PREFIX/share/servodrift/web), else none.
  std::optional<StaticFiles> web;
  {
    std::filesystem::path root = config.web_root;
    if (root.empty()) {
      std::error_code ec;
      const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
      const auto installed = exe.parent_path().parent_path() / "share" / "servodrift" / "web";
      if (!ec && std::filesystem::is_directory(installed, ec)) root = installed;
    }
    if (root.empty()) {
      spdlog::warn("dashboard: not served (no web_root, and no {} beside the binary)",
                   "../share/servodrift/web");
    } else {
      auto files = StaticFiles::Load(root);
      if (!files) {
        spdlog::error("{}", files.error().message);
        return kExitConfig;
      }
      web.emplace(std::move(files).value());
      spdlog::info("dashboard: {} files ({} KiB) from {}", web->file_count(),
                   web->total_bytes() / 1024, web->root().string());
    }
  }
  // TLS for both listeners: the files are read now, so that a bad one stops
  // the start rather than the first connection.
  std::shared_ptr<TlsContext> tls;
  if (!config.tls_cert.empty()) {
    auto made = MakeServerTlsContext(config.tls_cert, config.tls_key);
    if (!made) {
      spdlog::error("{}", made.error().message);
      return kExitConfig;
    }
    tls = std::move(made).value();
  }

  if (config.admin_token.empty()) {
    auto token = GenerateToken();
    if (!token) {
      spdlog::error("cannot generate an admin token: {}", token.error().message);
      return kExitRuntime;
    }
    config.admin_token = *token;
    // Printed once, on stdout, so that it can be captured; never logged.
    std::printf("admin_token=%s\n", config.admin_token.c_str());
    std::fflush(stdout);
    spdlog::warn(
        "no admin token configured: generated one (printed on stdout); set "
        "SERVODRIFT_ADMIN_TOKEN to keep it across restarts");
  }

  if (config.db_path != ":memory:") {
    const std::filesystem::path parent = std::filesystem::path(config.db_path).parent_path();
    std::error_code ec;
    if (!parent.empty()) std::filesystem::create_directories(parent, ec);
    if (ec) {
      spdlog::error("cannot create {}: {}", parent.string(), ec.message());
      return kExitRuntime;
    }
  }
  // One writer per database: the lock first, so that a second `serve` stops
  // here, before it checks a database another process is writing.
  StoreOptions store_options;
  store_options.holder = "servodrift serve";
  WriterLock lock;
  if (config.db_path != ":memory:") {
    auto locked = WriterLock::Acquire(config.db_path, store_options.holder);
    if (!locked) {
      spdlog::error("{}", locked.error().message);
      return kExitRuntime;
    }
    lock = std::move(locked).value();
  }
  if (config.db_path != ":memory:" && config.startup_check != "off" &&
      std::filesystem::exists(config.db_path)) {
    const CheckDepth depth =
        config.startup_check == "full" ? CheckDepth::kFull : CheckDepth::kQuick;
    auto checked = CheckDatabase(config.db_path, depth, config.startup_check_timeout);
    const bool corrupt = checked ? !checked->problems.empty()
                                 : checked.error().code == core::ErrorCode::kSqliteCorrupt ||
                                       checked.error().code == core::ErrorCode::kSqliteNotadb;
    if (corrupt) {
      std::string what = !checked ? checked.error().message : checked->problems.front();
      if (checked && checked->problems.size() > 1) {
        what += " (and " + std::to_string(checked->problems.size() - 1) + " more)";
      }
      spdlog::error(
          "database {} is corrupt: {}; not serving it. Restore the newest backup (README: "
          "Backup and restore); `servodrift check --db {}` lists the problems",
          config.db_path, what, config.db_path);
      return kExitRuntime;
    }
    if (!checked) {
      spdlog::error("cannot check database {}: {}", config.db_path, checked.error().message);
      return kExitRuntime;
    }
    if (!checked->completed) {
      spdlog::warn("database {}: {} check not finished within {:.0f} s; serving anyway",
                   config.db_path, config.startup_check,
                   std::chrono::duration<double>(config.startup_check_timeout).count());
    } else {
      spdlog::info("database {}: {} check ok in {:.2f} s", config.db_path, config.startup_check,
                   checked->seconds);
    }
  }
  auto store = Store::Open(config.db_path, store_options, std::move(lock));
  if (!store) {
    spdlog::error("cannot open database {}: {}", config.db_path, store.error().message);
    return kExitRuntime;
  }

  Metrics metrics;
  IngestWriter writer(std::move(store).value(), &metrics);
  // The campaign scheduler: re-queues jobs a crash left running,
  // then plans and runs every complete window; poked by both ingest paths.
  SchedulerOptions sched_options;
  sched_options.worker_threads = 1;
  sched_options.idle_timeout_h = config.idle_timeout_h;
  sched_options.deleted_retention_days = config.deleted_retention_days;
  sched_options.early.refresh = config.early_refresh;
  sched_options.early.verdict.stop_probability = config.early_stop_probability;
  sched_options.early.verdict.warn_probability = config.early_warn_probability;
  sched_options.early.verdict.min_fraction = config.early_min_fraction;
  Scheduler scheduler(sched_options, &writer, &metrics);
  // One failed-authentication limit for both listeners: a guesser is slowed
  // down whichever port it tries.
  AuthLimiterOptions limiter_options;
  limiter_options.max_failures = config.auth_failure_limit;
  limiter_options.window = config.auth_failure_window;
  auto auth_limiter = std::make_shared<AuthFailureLimiter>(limiter_options);

  ApiOptions api_options;
  api_options.auth_limiter = auth_limiter;
  api_options.web = web ? &*web : nullptr;
  api_options.admin_token = config.admin_token;
  api_options.read_token = config.read_token;
  api_options.fit_threads = config.worker_threads;
  api_options.scheduler = &scheduler;
  api_options.default_latitude_deg = config.default_latitude_deg;
  api_options.timezone = config.timezone;
  api_options.deleted_retention_days = config.deleted_retention_days;
  api_options.stall_factor = config.stall_factor;
  api_options.stall_min_s = config.stall_min_s;
  Api api(api_options, &writer, &metrics);

  // The nightly acceptance report at report_time, local.
  NightlyOptions nightly_options;
  nightly_options.hour = config.report_time.hour;
  nightly_options.minute = config.report_time.minute;
  nightly_options.reports_dir = config.reports_dir;
  // The lab's zone: report_time is its wall clock, the report's times print in it.
  auto lab_zone = LabTimeZone::Find(config.timezone);
  if (!lab_zone) {
    spdlog::error("timezone: {}", lab_zone.error().message);
    return kExitConfig;
  }
  nightly_options.zone = std::move(lab_zone).value();
  NightlyReporter nightly(nightly_options, &writer);

  HttpServerOptions http_options;
  http_options.listen = *http_addr;
  http_options.limits = config.limits;
  http_options.io_threads = config.worker_threads;
  http_options.tls = tls;
  // What the reserved connections serve when the general cap is held (see
  // net/http_server.h): health probes and requests with the admin token or
  // a named admin key.
  http_options.reserved_request = [&api](const Request& req) {
    if (req.path == "/healthz" || req.path == "/readyz") return true;
    return api.IsAdminToken(req.BearerToken());
  };
  http_options.trusted_proxies = config.trusted_proxies;
  HttpServer http(
      http_options, [&api](Request req, Reply reply) { api.Handle(std::move(req), reply); },
      &metrics);

  // The TCP ingest listener; stopped first on shutdown (stop_all).
  IngestServerOptions ingest_options;
  ingest_options.listen = *ingest_addr;
  ingest_options.limits = config.limits;
  ingest_options.idle_timeout = config.ingest_idle_timeout;
  ingest_options.auto_create_gyros = config.auto_create_gyros;
  ingest_options.io_threads = config.worker_threads;
  ingest_options.on_committed = [&scheduler](std::int64_t run) { scheduler.Poke(run); };
  ingest_options.tls = tls;
  ingest_options.hello_timeout = config.ingest_hello_timeout;
  ingest_options.max_pending_hellos = config.ingest_max_pending_hellos;
  ingest_options.auth_limiter = auth_limiter;
  IngestServer ingest_server(ingest_options, &writer, &metrics);

  // The stop order, the one place it is written: TCP streams first (their
  // pending lines are committed and acked while the writer still runs), then
  // HTTP (requests received get their answers), the API (queued fits finish
  // and are saved), the nightly reporter (a report being made is saved), the
  // scheduler (a job mid-fit is saved, or re-runs after restart), and the
  // writer last (everything queued is committed). Each stage gets its own
  // drain budget; stopping what never started is a no-op, so a failed start
  // stops the same way.
  const auto stop_all = [&](std::chrono::milliseconds drain) {
    ingest_server.Shutdown(drain);
    http.Shutdown(drain);
    api.Stop();
    nightly.Stop();
    scheduler.Stop();
    writer.Stop();
  };
  const auto fail_start = [&](const std::string& message) {
    spdlog::error("{}", message);
    stop_all(std::chrono::milliseconds(0));
    return kExitRuntime;
  };
  if (auto started = scheduler.Start(); !started) {
    return fail_start("cannot start the scheduler: " + started.error().message);
  }
  nightly.Start();
  auto bound = http.Start();
  if (!bound) return fail_start(bound.error().message);
  auto ingest_bound = ingest_server.Start();
  if (!ingest_bound) return fail_start(ingest_bound.error().message);
  const std::string ingest = FormatListenAddress(*ingest_bound);

  spdlog::info("listening http={} ingest={} db={}{}", FormatListenAddress(*bound), ingest,
               config.db_path, tls ? " tls=on" : "");
  NotifySystemd("READY=1\nSTATUS=listening http=" + FormatListenAddress(*bound) +
                " ingest=" + ingest);
  signals_ioc.run();  // until SIGINT/SIGTERM
  NotifySystemd("STOPPING=1");

  spdlog::info("signal {}: shutting down (drain up to {} s)", received,
               std::chrono::duration_cast<std::chrono::seconds>(kDrain).count());
  const auto t0 = std::chrono::steady_clock::now();
  stop_all(kDrain);
  spdlog::info("stopped in {:.3f} s",
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return kExitOk;
}

struct ServeCommand::Args {
  std::string config_file, http_listen, ingest_listen, db, log_format, web_root, stall_factor,
      stall_min_s;
  std::string early_stop_probability;
  int workers = 0;
  bool allow_weak_tokens = false;
};

ServeCommand::ServeCommand(CLI::App& app) : args_(std::make_shared<Args>()) {
  cmd_ = app.add_subcommand(
      "serve",
      "Run the live service: TCP/HTTP ingest into SQLite and the JSON HTTP API.\n"
      "Settings: config file < SERVODRIFT_* environment < flags.");
  cmd_->add_option("--config", args_->config_file,
                   "Config file (key = value lines; keys in README.md, \"Configuration\")");
  cmd_->add_option("--http-listen", args_->http_listen,
                   "HTTP address HOST:PORT (default 127.0.0.1:8080; port 0: any free port)");
  cmd_->add_option("--ingest-listen", args_->ingest_listen,
                   "TCP ingest address HOST:PORT (default 127.0.0.1:7411)");
  cmd_->add_option("--db", args_->db, "SQLite database path (default ./var/servodrift.db)");
  cmd_->add_option("--web-root", args_->web_root,
                   "Dashboard files to serve at / (web/dist after `npm run build`; default "
                   "PREFIX/share/servodrift/web beside the binary, if present)");
  cmd_->add_option("--workers", args_->workers, "Worker threads (HTTP I/O and fits)")
      ->check(CLI::Range(1, 256));
  cmd_->add_option("--log-format", args_->log_format, "Log format")
      ->check(CLI::IsMember({"text", "json"}));
  cmd_->add_option("--stall-factor", args_->stall_factor,
                   "A run's stream is stalled after this many expected sample intervals "
                   "without data (default 10)");
  cmd_->add_option("--stall-min-s", args_->stall_min_s,
                   "... and at least this many seconds (default 30)");
  cmd_->add_option("--early-stop-probability", args_->early_stop_probability,
                   "P(fail) at which a run in evaluation is told to stop (0, 1]; default 0.99");
  cmd_->add_flag("--allow-weak-tokens", args_->allow_weak_tokens,
                 "Accept admin/read tokens under 128 bits (default: refused at start)");
  cmd_->footer(ServeEnvironmentHelp());
}

bool ServeCommand::parsed() const { return cmd_->parsed(); }

int ServeCommand::Run() const {
  ConfigOverrides f;
  const auto set = [](std::optional<std::string>& dst, const std::string& v) {
    if (!v.empty()) dst = v;
  };
  set(f.config_file, args_->config_file);
  set(f.http_listen, args_->http_listen);
  set(f.ingest_listen, args_->ingest_listen);
  set(f.db_path, args_->db);
  set(f.log_format, args_->log_format);
  set(f.web_root, args_->web_root);
  set(f.stall_factor, args_->stall_factor);
  set(f.stall_min_s, args_->stall_min_s);
  set(f.early_stop_probability, args_->early_stop_probability);
  if (args_->workers > 0) f.worker_threads = args_->workers;
  f.allow_weak_tokens = args_->allow_weak_tokens;
  return RunServe(f);
}

}  // namespace servodrift::server
