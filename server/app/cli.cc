// The `servodrift` command line (see app/cli.h): simulate, fit, compare,
// serve, feed.
//
// Exit codes: 0 success (for fit: a verdict or insufficient_data); 1 usage
// error (CLI11's message on stderr); 2 bad input data, an unfittable window
// or an I/O failure (for JSON output an {"error": {...}} object on stdout,
// otherwise a message on stderr). feed and
// simulate --live: see kFeedExit* in client/feed.h (3: lines rejected).
#include "app/cli.h"

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#if __has_include(<malloc.h>)
#include <malloc.h>
#endif
#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "app/serve.h"
#include "app/users_cli.h"
#include "campaigns/window_fit.h"
#include "client/feed.h"
#include "client/frame.h"
#include "client/table_source.h"
#include "core/campaign.h"
#include "core/kinematics.h"
#include "core/simulator.h"
#include "core/units.h"
#include "reports/fit_format.h"
#include "storage/backup.h"
#include "storage/db_check.h"
#include "wire/csv.h"
#include "wire/error_json.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr int kExitOk = 0;
constexpr int kExitUsage = 1;
constexpr int kExitData = 2;

// Paper's day-3 residual stds (core/METHOD.md §5), the default encoder noise.
constexpr double kPaperNoiseInnerArcsec = 2.01;
constexpr double kPaperNoiseOuterArcsec = 7.45;

// ------------------------------------------------------------ helpers ---

// Writes `text` to `path` ("-" or empty: stdout). Returns an error message.
std::optional<std::string> WriteText(const std::string& path, const std::string& text) {
  const bool to_stdout = path.empty() || path == "-";
  std::FILE* f = to_stdout ? stdout : std::fopen(path.c_str(), "wb");
  if (f == nullptr) return "cannot open '" + path + "' for writing: " + std::strerror(errno);
  const std::size_t n = std::fwrite(text.data(), 1, text.size(), f);
  const bool ok = n == text.size() && std::fflush(f) == 0;
  const int err = errno;
  if (!to_stdout && std::fclose(f) != 0 && ok) {
    return "cannot write '" + path + "': " + std::strerror(errno);
  }
  if (!ok)
    return "cannot write '" + (to_stdout ? std::string("stdout") : path) +
           "': " + std::strerror(err);
  return std::nullopt;
}

// Writes a series as CSV to `path` ("-" or empty: stdout), streaming.
std::optional<std::string> WriteCsv(const std::string& path, const core::Series& s) {
  const bool to_stdout = path.empty() || path == "-";
  std::FILE* f = to_stdout ? stdout : std::fopen(path.c_str(), "wb");
  if (f == nullptr) return "cannot open '" + path + "' for writing: " + std::strerror(errno);
  std::optional<std::string> err = WriteSamplesCsv(s, f);
  if (!to_stdout && std::fclose(f) != 0 && !err) err = std::string(std::strerror(errno));
  if (err) return "cannot write '" + (to_stdout ? std::string("stdout") : path) + "': " + *err;
  return std::nullopt;
}

// Verbose timing goes to stderr (stdout carries the data).
void SetUpLogging(bool verbose) {
  auto logger = spdlog::get("servodrift");
  if (!logger) {
    logger = spdlog::stderr_color_mt("servodrift");
    logger->set_pattern("[%H:%M:%S.%e] %v");
  }
  spdlog::set_default_logger(logger);
  spdlog::set_level(verbose ? spdlog::level::info : spdlog::level::warn);
}

double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// ------------------------------------------------------------- feed ---

constexpr const char* kFeedExitCodes =
    "Exit codes: 0 every line acknowledged, none rejected; 1 usage error; 2 server not reached "
    "within --connect-timeout, hello refused, TLS failure (certificate not verified), I/O "
    "error, or stopped with lines unacknowledged; "
    "3 finished, but lines were rejected (by the server or as unparseable).";

// The connection options shared by `feed` and `simulate --live`.
struct FeedArgs {
  std::string server;
  std::int64_t run = 0;
  std::string table;
  std::string gyro;
  std::string token;
  double connect_timeout_s = 60;
  bool quiet = false;
  bool tls = false;
  bool new_gyro = false;
  std::string ca_file;
  CLI::Option* server_opt = nullptr;
  CLI::Option* tls_opt = nullptr;
  CLI::Option* ca_opt = nullptr;
  CLI::Option* run_opt = nullptr;
  CLI::Option* table_opt = nullptr;
  CLI::Option* token_opt = nullptr;
};

void AddFeedOptions(CLI::App* cmd, FeedArgs& a, const char* group) {
  a.server_opt =
      cmd->add_option("--server", a.server, "TCP ingest address HOST:PORT")->group(group);
  a.run_opt = cmd->add_option("--run", a.run, "run id (hello by run)")
                  ->check(CLI::PositiveNumber)
                  ->group(group);
  a.table_opt = cmd->add_option("--table", a.table,
                                "table name (hello by table: opens or resumes the table's active "
                                "run of --gyro); excludes --run")
                    ->excludes(a.run_opt)
                    ->group(group);
  auto* gyro = cmd->add_option("--gyro", a.gyro, "gyro serial number (with --table)")
                   ->needs(a.table_opt)
                   ->group(group);
  a.table_opt->needs(gyro);
  cmd->add_flag("--new-gyro", a.new_gyro,
                "the --gyro serial is a new gyro (without it the server refuses a serial it "
                "does not know, naming close known ones, so a typo does not open a run)")
      ->needs(gyro)
      ->group(group);
  a.token_opt = cmd->add_option("--token", a.token,
                                "the run's or the table's ingest token (or $SERVODRIFT_TOKEN, "
                                "which keeps it out of the process list)")
                    ->envname("SERVODRIFT_TOKEN")
                    ->group(group);
  cmd->add_option("--connect-timeout", a.connect_timeout_s,
                  "give up when no connection is accepted for this long in a row, s")
      ->check(CLI::Range(0.001, 86400.0))
      ->capture_default_str()
      ->group(group);
  a.tls_opt = cmd->add_flag("--tls", a.tls,
                            "connect with TLS, verifying the server certificate and host name "
                            "(against the system trust store unless --ca is given)")
                  ->group(group);
  a.ca_opt = cmd->add_option("--ca", a.ca_file,
                             "PEM CA certificate(s) to verify the server with; implies --tls")
                 ->check(CLI::ExistingFile)
                 ->group(group);
  cmd->add_flag("-q,--quiet", a.quiet, "no progress line and no summary")->group(group);
}

// Options from the parsed arguments, or a usage error message.
core::Result<FeedOptions> ToFeedOptions(const FeedArgs& a) {
  if (a.server.empty())
    return core::Error{core::ErrorCode::kUsage, "--server HOST:PORT is required"};
  if (a.token.empty())
    return core::Error{core::ErrorCode::kUsage, "--token (or $SERVODRIFT_TOKEN) is required"};
  if (a.run == 0 && a.table.empty()) {
    return core::Error{core::ErrorCode::kUsage, "give --run ID or --table NAME --gyro SERIAL"};
  }
  auto address = ParseServerAddress(a.server);
  if (!address) return address.error();
  FeedOptions o;
  o.host = address->first;
  o.port = address->second;
  if (a.run > 0) {
    o.hello.run = a.run;
  } else {
    o.hello.table = a.table;
    o.hello.gyro = a.gyro;
    o.hello.new_gyro = a.new_gyro;
  }
  o.hello.token = a.token;
  o.tls = a.tls || !a.ca_file.empty();
  o.ca_file = a.ca_file;
  o.connect_timeout =
      std::chrono::milliseconds(static_cast<std::int64_t>(std::ceil(a.connect_timeout_s * 1000)));
  return o;
}

// SIGINT/SIGTERM while feeding: the first asks for a drain, a second exits at once.
std::atomic<bool> g_feed_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free);

extern "C" void OnFeedSignal(int) {
  if (g_feed_stop.exchange(true)) ::_exit(130);
}

// Runs the feed with signal handling, prints the summary, returns the exit code.
int RunFeedCli(FeedOptions o, LineSource& source, bool quiet) {
  g_feed_stop = false;
  o.stop = &g_feed_stop;
  struct sigaction sa {};
  sa.sa_handler = OnFeedSignal;
  sigemptyset(&sa.sa_mask);
  struct sigaction old_int {
  }, old_term{};
  sigaction(SIGINT, &sa, &old_int);
  sigaction(SIGTERM, &sa, &old_term);
  std::unique_ptr<FeedObserver> observer = MakeStderrObserver(quiet);
  const FeedSummary s = RunFeed(o, source, observer.get());
  observer.reset();  // clears the progress line
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
  if (!quiet) {
    std::fprintf(stderr, "%s\n", FormatFeedSummary(s).c_str());
  } else if (s.error) {
    std::fprintf(stderr, "servodrift feed: %s: %s\n", s.error->name().data(),
                 s.error->message.c_str());
  }
  return FeedExitCode(s);
}

struct FeedCmdArgs {
  FeedArgs feed;
  std::string file = "-";
  bool follow = false;
  // Table adapters (client/table_source.h) and their frame format.
  std::string serial;
  long baud = 9600;
  std::string serial_format = "8N1";
  bool rtscts = false;
  std::string udp;
  FrameFormatText frame;
  std::vector<CLI::Option*> frame_opts;  // any given: FILE is read as frames
};

CLI::App* AddFeed(CLI::App& app, FeedCmdArgs& a) {
  CLI::App* f = app.add_subcommand(
      "feed",
      "Stream a sample CSV (header t,theta_x,theta_y in any order; t Unix s UTC, angles °) to "
      "the TCP ingest port. Resumes after the server's last_t, reconnects with backoff and "
      "resends what was not acknowledged, so killing either side loses and doubles nothing.");
  f->footer(kFeedExitCodes);
  AddFeedOptions(f, a.feed, "Connection");
  a.feed.server_opt->required();
  a.feed.token_opt->required();
  f->add_option("FILE", a.file, "CSV file, or '-' for stdin")->capture_default_str();
  auto* follow = f->add_flag(
      "-f,--follow", a.follow,
      "at end of file keep waiting for appended lines (like tail -f) until SIGINT/SIGTERM");

  const char* kAdapters =
      "Table adapters (frames from a serial line or UDP; README: Table adapters)";
  auto* serial = f->add_option("--serial", a.serial,
                               "read frames from this serial device (raw mode; reopened with "
                               "backoff when it disappears); runs until SIGINT/SIGTERM")
                     ->group(kAdapters);
  f->add_option("--baud", a.baud, "serial speed, a standard rate (50 ... 4000000)")
      ->capture_default_str()
      ->needs(serial)
      ->group(kAdapters);
  f->add_option("--serial-format", a.serial_format,
                "data bits, parity, stop bits: 8N1, 7E1, 8O2, ...")
      ->capture_default_str()
      ->needs(serial)
      ->group(kAdapters);
  f->add_flag("--serial-rtscts", a.rtscts, "RTS/CTS hardware flow control")
      ->needs(serial)
      ->group(kAdapters);
  auto* udp = f->add_option("--udp", a.udp,
                            "bind HOST:PORT ([v6]:PORT) and read frames from its datagrams (one "
                            "or more lines each); runs until SIGINT/SIGTERM")
                  ->excludes(serial)
                  ->group(kAdapters);
  auto* file = f->get_option("FILE");
  file->excludes(serial)->excludes(udp);
  follow->excludes(serial)->excludes(udp);
  const auto frame_opt = [&](const char* name, std::string& into, const char* help) {
    auto* o = f->add_option(name, into, help)->group(kAdapters);
    a.frame_opts.push_back(o);
  };
  frame_opt("--frame-columns", a.frame.columns,
            "field order, comma-separated: t, x, y (or theta_x, theta_y), _ to ignore a field "
            "[t,x,y]");
  frame_opt("--frame-delim", a.frame.delim, "field separator: ',' ';' tab space auto [auto]");
  frame_opt("--frame-angle-unit", a.frame.angle_unit,
            "unit of x and y, converted to degrees: deg rad arcsec [deg]");
  frame_opt("--frame-time-unit", a.frame.time_unit, "unit of t (Unix time): s ms us [s]");
  frame_opt("--frame-time-source", a.frame.time_source,
            "frame: t from the frame; wall: stamp each frame with its receive time (tables "
            "that send no time) [frame]");
  frame_opt("--frame-checksum", a.frame.checksum,
            "none, nmea (*HH XOR after '$'), xor8 (*HH XOR of all), crc16 (*HHHH "
            "CCITT-FALSE), crc16-modbus (*HHHH); bad frames are dropped and counted [none]");
  frame_opt("--frame-tag", a.frame.tag,
            "take only frames whose first field is this (e.g. '$ANG'); others are skipped and "
            "counted");
  auto* max_bytes = f->add_option("--frame-max-bytes", a.frame.max_line_bytes,
                                  "longest frame line, bytes (64 ... 65536)")
                        ->capture_default_str()
                        ->group(kAdapters);
  a.frame_opts.push_back(max_bytes);
  return f;
}

int RunFeedCommand(const FeedCmdArgs& a) {
  core::Result<FeedOptions> o = ToFeedOptions(a.feed);
  if (!o) {
    std::fprintf(stderr, "servodrift feed: %s\n", o.error().message.c_str());
    return kFeedExitUsage;
  }
  const bool framed = !a.serial.empty() || !a.udp.empty() ||
                      std::any_of(a.frame_opts.begin(), a.frame_opts.end(),
                                  [](const CLI::Option* opt) { return opt->count() > 0; });
  if (!framed) {
    auto source = FdLineSource::Open(a.file, a.follow);
    if (!source) {
      std::fprintf(stderr, "servodrift feed: %s\n", source.error().message.c_str());
      return kFeedExitFailed;
    }
    return RunFeedCli(std::move(o).value(), **source, a.feed.quiet);
  }
  const auto usage = [](const core::Error& e) {
    std::fprintf(stderr, "servodrift feed: %s\n", e.message.c_str());
    return kFeedExitUsage;
  };
  const auto failed = [](const core::Error& e) {
    std::fprintf(stderr, "servodrift feed: %s\n", e.message.c_str());
    return kFeedExitFailed;
  };
  auto format = ParseFrameFormat(a.frame);
  if (!format) return usage(format.error());
  if (a.follow) {
    return usage(core::Error{core::ErrorCode::kUsage,
                             "--follow does not apply to frames (--frame-* options)"});
  }
  std::unique_ptr<LineSource> source;
  if (!a.serial.empty()) {
    SerialOptions so;
    so.device = a.serial;
    so.baud = a.baud;
    if (auto b = BaudConstant(a.baud); !b) return usage(b.error());
    auto framing = ParseSerialFraming(a.serial_format);
    if (!framing) return usage(framing.error());
    so.framing = *framing;
    so.rtscts = a.rtscts;
    auto s = SerialLineSource::Open(std::move(so), std::move(format).value());
    if (!s) return failed(s.error());
    source = std::move(s).value();
  } else if (!a.udp.empty()) {
    auto address = ParseServerAddress(a.udp);
    if (!address) {
      return usage(core::Error{core::ErrorCode::kUsage,
                               "--udp: " + address.error().message + " (e.g. 0.0.0.0:5000)"});
    }
    UdpOptions uo;
    uo.host = address->first;
    uo.port = address->second;
    auto s = UdpLineSource::Open(uo, std::move(format).value());
    if (!s) return failed(s.error());
    source = std::move(s).value();
  } else {
    auto s = FileFrameSource::Open(a.file, std::move(format).value());
    if (!s) return failed(s.error());
    source = std::move(s).value();
  }
  return RunFeedCli(std::move(o).value(), *source, a.feed.quiet);
}

// --------------------------------------------------------- simulate ---

struct SimulateArgs {
  std::string generator = "servo";
  std::string preset;
  core::SamplingOptions sampling;
  core::ServoOptions servo;
  core::ModelFormOptions model;
  double model_t0_h = 24.0;
  double arw_deg_per_sqrt_h = 0.0;
  std::string out;
  std::string truth;
  bool verbose = false;
  bool live = false;
  double speed = 1;
  FeedArgs feed;
};

CLI::App* AddSimulate(CLI::App& app, SimulateArgs& a) {
  // The default gyro: a 2° cone (θx0 = 0°, θy0 = 2°) with small constant
  // drift and conservative terms, white encoder noise like the paper's
  // measured residuals (2.01″ inner, 7.45″ outer), 3 days at 1 Hz.
  a.sampling.noise_x_arcsec = kPaperNoiseInnerArcsec;
  a.sampling.noise_y_arcsec = kPaperNoiseOuterArcsec;
  a.servo.drift.a0_deg_per_h = 0.01;
  a.servo.drift.b0_deg_per_h = -0.005;
  a.servo.drift.a2_per_h = 2e-5;
  a.servo.drift.b1_per_h = -2e-5;

  CLI::App* s = app.add_subcommand(
      "simulate",
      "Simulate a servo drift test record and write it as CSV (t,theta_x,theta_y; t Unix s UTC, "
      "angles °). Generators: 'servo' integrates the exact servo kinematics with the drift model "
      "ωdx = a0 + a1 θx + a2 θy, ωdy = b0 + b1 θx + b2 θy (default gyro: 2° cone, a0 = 0.01 °/h, "
      "b0 = −0.005 °/h, a2 = 2e-5 /h, b1 = −2e-5 /h, encoder noise 2.01″/7.45″); 'model' "
      "evaluates the paper's θx = α0 + α1 t + α2 e^{σt} sin(ωd t + φ1), "
      "θy = β0 + β1 t + β2 e^{σt} cos(ωd t + φ2) (default: the paper's α, β, ωd = ωe).");
  s->option_defaults()->always_capture_default();

  auto* gen = s->add_option("--generator", a.generator, "servo | model")
                  ->check(CLI::IsMember({"servo", "model"}));
  s->add_option("--preset", a.preset,
                "paper: the model-form generator with the paper's α/β and noise 2.01″/7.45″ "
                "(other options still apply)")
      ->check(CLI::IsMember({"paper"}))
      ->excludes(gen);

  const char* kSampling = "Sampling and measurement";
  s->add_option("--days", a.sampling.days, "record length, days")
      ->check(CLI::Range(0.01, 365.0))
      ->group(kSampling);
  s->add_option("--rate-hz", a.sampling.rate_hz, "nominal sample rate, Hz (0.1 … 100)")
      ->check(CLI::Range(0.1, 100.0))
      ->group(kSampling);
  s->add_option("--seed", a.sampling.seed, "random seed")->group(kSampling);
  s->add_option("--start", a.sampling.start_unix_s, "time of the first sample, Unix s UTC")
      ->default_str("1767225600 (2026-01-01T00:00:00Z)")
      ->group(kSampling);
  s->add_option("--noise-x", a.sampling.noise_x_arcsec, "encoder white noise 1σ, inner axis, ″")
      ->check(CLI::NonNegativeNumber)
      ->group(kSampling);
  s->add_option("--noise-y", a.sampling.noise_y_arcsec, "encoder white noise 1σ, outer axis, ″")
      ->check(CLI::NonNegativeNumber)
      ->group(kSampling);
  s->add_option("--quantum", a.sampling.quantum_arcsec, "encoder resolution, ″ (0: none)")
      ->check(CLI::NonNegativeNumber)
      ->group(kSampling);
  s->add_option("--jitter", a.sampling.jitter_s, "timestamp jitter, uniform ±, s")
      ->check(CLI::NonNegativeNumber)
      ->group(kSampling);
  s->add_option("--gap-fraction", a.sampling.gap_fraction,
                "fraction of samples missing, in bursts (0 … <1)")
      ->check(CLI::Range(0.0, 0.99))
      ->group(kSampling);
  s->add_option("--gap-mean", a.sampling.gap_mean_s, "mean burst length of a gap, s")
      ->check(CLI::PositiveNumber)
      ->group(kSampling);
  s->add_option("--arw", a.arw_deg_per_sqrt_h,
                "random drift: angle random walk, °/√h (servo: white rate noise on each drift "
                "axis; model: random walk added to each angle)")
      ->check(CLI::NonNegativeNumber)
      ->group(kSampling);

  const char* kServo = "Servo generator (drift model, units °/h and 1/h = (°/h)/°)";
  s->add_option("--a0", a.servo.drift.a0_deg_per_h, "constant drift, inner, °/h")->group(kServo);
  s->add_option("--a1", a.servo.drift.a1_per_h, "damping term a1, 1/h")->group(kServo);
  s->add_option("--a2", a.servo.drift.a2_per_h, "conservative term a2, 1/h")->group(kServo);
  s->add_option("--b0", a.servo.drift.b0_deg_per_h, "constant drift, outer, °/h")->group(kServo);
  s->add_option("--b1", a.servo.drift.b1_per_h, "conservative term b1, 1/h")->group(kServo);
  s->add_option("--b2", a.servo.drift.b2_per_h, "damping term b2, 1/h")->group(kServo);
  s->add_option("--a0-ramp", a.servo.a0_ramp_deg_per_h_per_day, "linear ramp of a0, (°/h)/day")
      ->group(kServo);
  s->add_option("--b0-ramp", a.servo.b0_ramp_deg_per_h_per_day, "linear ramp of b0, (°/h)/day")
      ->group(kServo);
  s->add_option("--theta-x0", a.servo.theta_x0_deg, "initial inner angle, °")->group(kServo);
  s->add_option("--theta-y0", a.servo.theta_y0_deg, "initial outer angle (cone radius), °")
      ->group(kServo);
  s->add_option("--gm-sigma", a.servo.gm_sigma_deg_per_h,
                "first-order Gauss–Markov rate noise 1σ, °/h")
      ->check(CLI::NonNegativeNumber)
      ->group(kServo);
  s->add_option("--gm-tau", a.servo.gm_tau_s, "Gauss–Markov correlation time, s")
      ->check(CLI::PositiveNumber)
      ->group(kServo);
  s->add_option("--step", a.servo.step_s, "RK4 integration step, s")
      ->check(CLI::PositiveNumber)
      ->group(kServo);

  const char* kModel = "Model-form generator (t from --model-t0-h)";
  s->add_option("--alpha0", a.model.alpha0_deg, "α0, °")->group(kModel);
  s->add_option("--alpha1", a.model.alpha1_deg_per_h, "α1, °/h")->group(kModel);
  s->add_option("--alpha2", a.model.alpha2_deg, "α2, °")->group(kModel);
  s->add_option("--phi1", a.model.phi1_rad, "φ1, rad")->group(kModel);
  s->add_option("--beta0", a.model.beta0_deg, "β0, °")->group(kModel);
  s->add_option("--beta1", a.model.beta1_deg_per_h, "β1, °/h")->group(kModel);
  s->add_option("--beta2", a.model.beta2_deg, "β2, °")->group(kModel);
  s->add_option("--phi2", a.model.phi2_rad, "φ2, rad")->group(kModel);
  s->add_option("--omega-d", a.model.omega_d_rad_s, "damped frequency ωd, rad/s (ωe = 7.292115e-5)")
      ->default_str("7.2921150e-05 (ωe)")
      ->check(CLI::PositiveNumber)
      ->group(kModel);
  s->add_option("--sigma", a.model.sigma_per_s, "growth rate σ = ζω, 1/s")->group(kModel);
  s->add_option("--model-t0-h", a.model_t0_h,
                "origin of the model's t, hours after --start (default 24: the start of the "
                "default fit window, so `fit` should recover α, β, φ as given)")
      ->group(kModel);

  auto* out = s->add_option("--out", a.out, "CSV output file ('-' or absent: stdout)");
  s->add_option("--truth", a.truth, "also write the true parameters as JSON to this file");
  s->add_flag("-v,--verbose", a.verbose, "log timings to stderr");

  const char* kLive = "Live (stream to a server instead of writing CSV)";
  auto* live = s->add_flag("--live", a.live,
                           "stream the samples to the TCP ingest port (as `servodrift feed`) in "
                           "accelerated time; needs --server, --token and --run or --table")
                   ->excludes(out)
                   ->group(kLive);
  s->add_option("--speed", a.speed,
                "data time runs this many times faster than wall time (1e6: as fast as possible)")
      ->check(CLI::Range(1e-3, 1e12))
      ->needs(live)
      ->group(kLive);
  AddFeedOptions(s, a.feed, kLive);
  for (CLI::Option* o :
       {a.feed.server_opt, a.feed.run_opt, a.feed.table_opt, a.feed.tls_opt, a.feed.ca_opt}) {
    o->needs(live);
  }
  s->footer(std::string("With --live: ") + kFeedExitCodes);
  return s;
}

json TruthJson(const SimulateArgs& a, const core::Series& s) {
  const core::SamplingOptions& p = a.sampling;
  json j;
  j["software"] = {{"name", "servodrift"}, {"version", SERVODRIFT_VERSION}};
  j["generator"] = a.generator;
  if (!a.preset.empty()) j["preset"] = a.preset;
  j["sampling"] = {{"start_unix_s", p.start_unix_s},
                   {"days", p.days},
                   {"rate_hz", p.rate_hz},
                   {"seed", p.seed},
                   {"jitter_s", p.jitter_s},
                   {"gap_fraction", p.gap_fraction},
                   {"gap_mean_s", p.gap_mean_s},
                   {"noise_x_arcsec", p.noise_x_arcsec},
                   {"noise_y_arcsec", p.noise_y_arcsec},
                   {"quantum_arcsec", p.quantum_arcsec}};
  j["samples"] = s.size();
  if (!s.empty()) {
    j["first_t_s"] = s.t_s.front();
    j["last_t_s"] = s.t_s.back();
  }
  if (a.generator == "servo") {
    const core::ServoOptions& v = a.servo;
    j["servo"] = {{"a0_deg_per_h", v.drift.a0_deg_per_h},
                  {"a1_per_h", v.drift.a1_per_h},
                  {"a2_per_h", v.drift.a2_per_h},
                  {"b0_deg_per_h", v.drift.b0_deg_per_h},
                  {"b1_per_h", v.drift.b1_per_h},
                  {"b2_per_h", v.drift.b2_per_h},
                  {"a0_ramp_deg_per_h_per_day", v.a0_ramp_deg_per_h_per_day},
                  {"b0_ramp_deg_per_h_per_day", v.b0_ramp_deg_per_h_per_day},
                  {"theta_x0_deg", v.theta_x0_deg},
                  {"theta_y0_deg", v.theta_y0_deg},
                  {"arw_deg_per_sqrt_h", v.arw_deg_per_sqrt_h},
                  {"gm_sigma_deg_per_h", v.gm_sigma_deg_per_h},
                  {"gm_tau_s", v.gm_tau_s},
                  {"step_s", v.step_s}};
    // The linear oscillator these coefficients make (core/METHOD.md §1).
    const core::Oscillator o = core::OscillatorOf(v.drift);
    auto num = [](double x) { return std::isfinite(x) ? json(x) : json(nullptr); };
    j["oscillator"] = {{"omega_rad_s", num(o.omega_rad_s)},
                       {"omega_d_rad_s", num(o.omega_d_rad_s)},
                       {"omega_d_over_sidereal", num(o.omega_d_rad_s / core::kEarthRateRadPerS)},
                       {"sigma_per_s", num(o.sigma_per_s)},
                       {"zeta", num(o.zeta)}};
  } else {
    const core::ModelFormOptions& m = a.model;
    j["model"] = {{"t0_unix_s", m.t0_unix_s},
                  {"alpha0_deg", m.alpha0_deg},
                  {"alpha1_deg_per_h", m.alpha1_deg_per_h},
                  {"alpha2_deg", m.alpha2_deg},
                  {"phi1_rad", m.phi1_rad},
                  {"beta0_deg", m.beta0_deg},
                  {"beta1_deg_per_h", m.beta1_deg_per_h},
                  {"beta2_deg", m.beta2_deg},
                  {"phi2_rad", m.phi2_rad},
                  {"omega_d_rad_s", m.omega_d_rad_s},
                  {"omega_d_over_sidereal", m.omega_d_rad_s / core::kEarthRateRadPerS},
                  {"sigma_per_s", m.sigma_per_s},
                  {"arw_deg_per_sqrt_h", m.arw_deg_per_sqrt_h}};
  }
  return j;
}

int RunSimulate(SimulateArgs a) {
  SetUpLogging(a.verbose);
  if (a.preset == "paper") a.generator = "model";  // paper α/β/ωd are the model defaults
  a.servo.arw_deg_per_sqrt_h = a.arw_deg_per_sqrt_h;
  a.model.arw_deg_per_sqrt_h = a.arw_deg_per_sqrt_h;
  a.model.t0_unix_s = a.sampling.start_unix_s + a.model_t0_h * core::kSecondsPerHour;

  const auto t0 = std::chrono::steady_clock::now();
  core::Result<core::Series> sim = a.generator == "servo"
                                       ? core::SimulateServo(a.sampling, a.servo)
                                       : core::SimulateModelForm(a.sampling, a.model);
  if (!sim) {
    std::fprintf(stderr, "servodrift simulate: %s: %s\n", sim.error().name().data(),
                 sim.error().message.c_str());
    return kExitData;
  }
  spdlog::info("simulated {} samples in {:.3f} s", sim->size(), SecondsSince(t0));
  if (a.live) {
    core::Result<FeedOptions> o = ToFeedOptions(a.feed);
    if (!o) {
      std::fprintf(stderr, "servodrift simulate: %s\n", o.error().message.c_str());
      return kFeedExitUsage;
    }
    o.value().speed = a.speed;
    if (!a.truth.empty()) {
      if (auto err = WriteText(a.truth, TruthJson(a, *sim).dump(2) + "\n")) {
        std::fprintf(stderr, "servodrift simulate: %s\n", err->c_str());
        return kExitData;
      }
    }
    SeriesLineSource source(std::move(sim).value());
    return RunFeedCli(std::move(o).value(), source, a.feed.quiet);
  }
  const auto t1 = std::chrono::steady_clock::now();
  if (auto err = WriteCsv(a.out, *sim)) {
    std::fprintf(stderr, "servodrift simulate: %s\n", err->c_str());
    return kExitData;
  }
  spdlog::info("wrote CSV in {:.3f} s", SecondsSince(t1));
  if (!a.truth.empty()) {
    if (auto err = WriteText(a.truth, TruthJson(a, *sim).dump(2) + "\n")) {
      std::fprintf(stderr, "servodrift simulate: %s\n", err->c_str());
      return kExitData;
    }
  }
  return kExitOk;
}

// -------------------------------------------------------- fit/compare ---

struct FitArgs {
  std::string file;
  std::string method = "refined";
  std::string format = "json";
  core::CampaignOptions options;
  double limit_trend_inner = 0, limit_trend_outer = 0, limit_a0 = 0, limit_b0 = 0;
  CLI::Option* opt_trend_inner = nullptr;
  CLI::Option* opt_trend_outer = nullptr;
  CLI::Option* opt_a0 = nullptr;
  CLI::Option* opt_b0 = nullptr;
  std::string angle_unit = "deg";
  std::string columns;
  double min_coverage = 0.9;
  bool compact = false;
  bool verbose = false;
};

// A window below this coverage is named by a low_coverage warning even when
// --min-coverage lets it be fitted: the service's default minimum (a plan's
// min_coverage, storage/store.h).
constexpr double kLowCoverage = 0.9;

constexpr const char* kFitFooter =
    "Input: a header line names the columns (t,theta_x,theta_y, any order, extra columns "
    "ignored; other names with --columns); the delimiter is ',' or, when the header holds no "
    "comma, ';' or tab. t is Unix seconds UTC or ISO-8601 (2026-03-01T12:00:00.125Z, "
    "+02:00 offsets; no zone = UTC). Rows may come in any order: they are sorted by t; a row "
    "identical to another at the same t (to 1 µs) is kept once and counted; different angles "
    "at the same t are an error naming both lines. t of 1e11 or more is an error "
    "(timestamp_unit) naming milliseconds, microseconds or nanoseconds. A degree record whose "
    "angles look like radians (all |angle| ≤ π, each axis spanning ≤ 0.35, the quieter "
    "axis's noise below 0.1″) gets an angle_unit warning. A fit or evaluation window covered "
    "below --min-coverage gives the result insufficient_data with its gaps (exit 0); coverage "
    "below 0.9 gives a low_coverage "
    "warning.\nExit codes: 0 result (pass, marginal, fail or insufficient_data); 1 usage "
    "error; 2 bad input, unfittable window or I/O error.";

CLI::App* AddFit(CLI::App& app, FitArgs& a, bool compare) {
  CLI::App* s =
      compare ? app.add_subcommand("compare",
                                   "Fit a record with both methods (paper and refined) and print "
                                   "them side by side (same as `fit --method both`, but the "
                                   "default format is table)")
              : app.add_subcommand(
                    "fit",
                    "Run the servo drift test on a CSV record: discard the warm-up, fit the drift "
                    "model on the fit window, extrapolate it over the evaluation window and judge "
                    "the residuals. Windows are measured from the first sample. Prints JSON "
                    "(default) or a Table-1 report.");
  s->option_defaults()->always_capture_default();
  if (compare) {
    a.method = "both";
    a.format = "table";
  }
  s->footer(kFitFooter);
  s->add_option("file", a.file,
                "CSV with header t,theta_x,theta_y (t Unix s or ISO-8601, angles per "
                "--angle-unit); - = stdin")
      ->required();
  const char* kInput = "Input";
  s->add_option("--angle-unit", a.angle_unit, "unit of the angle columns: deg | rad | arcsec")
      ->check(CLI::IsMember({"deg", "rad", "arcsec"}))
      ->group(kInput);
  s->add_option("--columns", a.columns,
                "column names to read, e.g. t=time,theta_x=inner,theta_y=outer (default: t, "
                "theta_x, theta_y)")
      ->group(kInput);
  s->add_option("--min-coverage", a.min_coverage,
                "minimum coverage (samples / expected) of the fit and the evaluation window, "
                "0 … 1; below it the result is insufficient_data")
      ->check(CLI::Range(0.0, 1.0))
      ->group(kInput);
  if (!compare) {
    s->add_option("--method", a.method,
                  "refined: joint nonlinear fit with shared ωd, σ (default); paper: FFT + "
                  "six-regressor least squares as in the paper; both: side by side")
        ->check(CLI::IsMember({"refined", "paper", "both"}));
  }
  s->add_option("--warmup-h", a.options.plan.warmup_h, "warm-up discarded, hours")
      ->check(CLI::NonNegativeNumber);
  s->add_flag("--warmup-auto", a.options.plan.warmup_auto,
              "warm-up \"auto\": when a transient is still present after --warmup-h, start the "
              "fit window once it has settled (core/METHOD.md §6.3)");
  s->add_option("--warmup-max-h", a.options.plan.warmup_max_h,
                "latest fit-window start under --warmup-auto, hours")
      ->check(CLI::PositiveNumber);
  s->add_option("--fit-h", a.options.plan.fit_h, "fit window length, hours")
      ->check(CLI::PositiveNumber);
  s->add_option("--eval-h", a.options.plan.eval_h, "evaluation window length, hours")
      ->check(CLI::PositiveNumber);
  s->add_option("--format", a.format, "json | table")->check(CLI::IsMember({"json", "table"}));
  s->add_option("--max-iterations", a.options.fit.max_iterations,
                "iteration limit of the nonlinear fit")
      ->check(CLI::PositiveNumber);

  const char* kLimits = "Acceptance limits";
  s->add_option("--limit-std-inner", a.options.limits.residual_std_inner_arcsec,
                "residual std limit, inner axis, ″")
      ->check(CLI::PositiveNumber)
      ->group(kLimits);
  s->add_option("--limit-std-outer", a.options.limits.residual_std_outer_arcsec,
                "residual std limit, outer axis, ″")
      ->check(CLI::PositiveNumber)
      ->group(kLimits);
  a.opt_trend_inner = s->add_option("--limit-trend-inner", a.limit_trend_inner,
                                    "limit on |α1|, °/h (default: none)")
                          ->check(CLI::NonNegativeNumber)
                          ->group(kLimits);
  a.opt_trend_outer = s->add_option("--limit-trend-outer", a.limit_trend_outer,
                                    "limit on |β1|, °/h (default: none)")
                          ->check(CLI::NonNegativeNumber)
                          ->group(kLimits);
  a.opt_a0 = s->add_option("--limit-a0", a.limit_a0, "limit on |a0|, °/h (default: none)")
                 ->check(CLI::NonNegativeNumber)
                 ->group(kLimits);
  a.opt_b0 = s->add_option("--limit-b0", a.limit_b0, "limit on |b0|, °/h (default: none)")
                 ->check(CLI::NonNegativeNumber)
                 ->group(kLimits);
  s->add_flag("--compact", a.compact, "JSON on one line instead of pretty-printed");
  s->add_flag("-v,--verbose", a.verbose, "log timings to stderr");
  return s;
}

// "Warnings:" and one line per warning; empty when there is none.
std::string WarningsToTable(const std::vector<InputWarning>& warnings) {
  if (warnings.empty()) return "";
  std::string out = "\nWarnings:\n";
  for (const InputWarning& w : warnings) out += "  " + w.code + ": " + w.message + "\n";
  return out;
}

// What was read: rows, duplicates dropped, rows out of order, the delimiter
// and the angle unit the file was read in.
json InputToJson(const RecordRead& r) {
  const char* delimiter = r.delimiter == ';' ? ";" : r.delimiter == '\t' ? "tab" : ",";
  return {{"rows", r.rows},
          {"samples", r.series.size()},
          {"duplicates", r.duplicates},
          {"out_of_order", r.out_of_order},
          {"delimiter", delimiter},
          {"angle_unit", AngleUnitName(r.angle_unit)}};
}

std::string Fixed(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

// A low_coverage warning for each window covered below `threshold`.
void AddCoverageWarnings(const CoverageCheck& c, double threshold,
                         std::vector<InputWarning>& warnings) {
  for (const auto& [name, w] : {std::pair{"fit", &c.fit}, std::pair{"evaluation", &c.eval}}) {
    if (w->coverage >= threshold) continue;
    std::string m = std::string(name) + " window coverage " + Fixed(w->coverage, 3) + " < " +
                    Fixed(threshold, 2) + " (" + std::to_string(w->samples) + " samples, " +
                    std::to_string(w->gaps.size()) + " gap(s), longest " +
                    Fixed(w->longest_gap_s, 1) + " s)";
    warnings.push_back(MakeInputWarning("low_coverage", m));
  }
}

// The result of a record whose windows are covered below --min-coverage:
// the service's insufficient_data object (campaigns/window_fit.h) with the
// verdict, warnings, input and options; or its table. Exit 0: a result.
int PrintInsufficient(const FitArgs& a, const CoverageCheck& c,
                      const std::vector<InputWarning>& warnings, const json& input) {
  std::string text;
  if (a.format == "json") {
    json j = InsufficientDataJson(c);
    j["method"] = a.method;
    j["verdict"] = {{"result", "insufficient_data"}, {"min_coverage", c.min_coverage}};
    j["warnings"] = WarningsToJson(warnings);
    j["input"] = input;
    j["options"] = {{"warmup_h", a.options.plan.warmup_h},
                    {"fit_h", a.options.plan.fit_h},
                    {"eval_h", a.options.plan.eval_h},
                    {"min_coverage", a.min_coverage}};
    text = j.dump(a.compact ? -1 : 2) + "\n";
  } else {
    text = "Result: INSUFFICIENT_DATA (a window is covered below --min-coverage " +
           Fixed(c.min_coverage, 2) + "; not fitted)\n";
    for (const auto& [name, w] : {std::pair{"fit", &c.fit}, std::pair{"evaluation", &c.eval}}) {
      text += "  " + std::string(name) + " window [" + Fixed(w->from_s, 3) + ", " +
              Fixed(w->to_s, 3) + ") Unix s: coverage " + Fixed(w->coverage, 3) + ", " +
              std::to_string(w->samples) + " samples\n";
      for (const core::Gap& g : w->gaps) {
        text += "    gap from " + Fixed(g.from_s, 3) + " to " + Fixed(g.to_s, 3) + " (" +
                Fixed(g.to_s - g.from_s, 1) + " s)\n";
      }
    }
    text += WarningsToTable(warnings);
  }
  if (auto err = WriteText("-", text)) {
    std::fprintf(stderr, "servodrift: %s\n", err->c_str());
    return kExitData;
  }
  return kExitOk;
}

// Reports an error the way the format asks: a JSON object on stdout, or a
// message on stderr.
int Fail(const FitArgs& a, const core::Error& e) {
  if (a.format == "json") {
    std::string text = ErrorBody(e).dump(a.compact ? -1 : 2) + "\n";
    if (auto err = WriteText("-", text)) std::fprintf(stderr, "servodrift: %s\n", err->c_str());
  }
  std::fprintf(stderr, "servodrift: error %s: %s\n", e.name().data(), e.message.c_str());
  return kExitData;
}

// `fit` and `compare` are one-shot processes whose stages allocate and free
// arrays the size of the record over and over. By default glibc hands a
// large freed block back to the kernel (an mmap above the adaptive
// threshold, or a trim of the heap's top), so the next stage's array faults
// its pages in again and zero-fills them; and every first touch of a 4 KiB
// page is a fault: on a 3-day 1 Hz record the page faults cost more than
// the arithmetic. Here freed blocks stay in the heap (32 MiB is glibc's
// largest mmap threshold; 3 days at 10 Hz is 21 MB per column), and the
// heap is grown once by kHeapReserve of address space (touched only as
// used) that may be backed by transparent huge pages (MADV_HUGEPAGE: one
// fault per 2 MiB). Results are unchanged; only memory is reused and mapped
// in larger pages. Any step that is unavailable is skipped.
constexpr std::size_t kHeapReserve = std::size_t{256} << 20;

void PrepareHeapForRecord() {
#if defined(M_MMAP_THRESHOLD) && defined(M_TRIM_THRESHOLD) && defined(M_TOP_PAD)
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, static_cast<int>(2 * kHeapReserve));
  mallopt(M_TOP_PAD, static_cast<int>(kHeapReserve));
#if defined(MADV_HUGEPAGE)
  // Grow the heap now (a block larger than its free top, freed again), then
  // mark the new range.
  const auto before = reinterpret_cast<std::uintptr_t>(sbrk(0));
  void* volatile grow = std::malloc(std::size_t{1} << 20);  // volatile: not elided
  std::free(grow);
  const auto after = reinterpret_cast<std::uintptr_t>(sbrk(0));
  constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
  const std::uintptr_t from = (before + kHuge - 1) & ~(kHuge - 1), to = after & ~(kHuge - 1);
  if (to > from) madvise(reinterpret_cast<void*>(from), to - from, MADV_HUGEPAGE);
#endif
#endif
}

int RunFit(FitArgs a) {
  PrepareHeapForRecord();
  SetUpLogging(a.verbose);
  if (a.opt_trend_inner->count() > 0)
    a.options.limits.trend_inner_abs_deg_per_h = a.limit_trend_inner;
  if (a.opt_trend_outer->count() > 0)
    a.options.limits.trend_outer_abs_deg_per_h = a.limit_trend_outer;
  if (a.opt_a0->count() > 0) a.options.limits.a0_abs_deg_per_h = a.limit_a0;
  if (a.opt_b0->count() > 0) a.options.limits.b0_abs_deg_per_h = a.limit_b0;

  RecordReadOptions read_options;
  if (auto unit = ParseAngleUnit(a.angle_unit)) read_options.angle_unit = *unit;
  if (!a.columns.empty()) {
    core::Result<CsvColumnNames> names = ParseColumnMap(a.columns);
    if (!names) {
      std::fprintf(stderr, "servodrift: --columns: %s\n", names.error().message.c_str());
      return kExitUsage;
    }
    read_options.columns = *names;
  }
  const auto t0 = std::chrono::steady_clock::now();
  core::Result<RecordRead> read = ReadRecordCsv(a.file, read_options);
  if (!read) return Fail(a, read.error());
  const core::Series& record = read->series;
  spdlog::info("read {} samples ({} rows, {} duplicates) from {} in {:.3f} s", record.size(),
               read->rows, read->duplicates, a.file, SecondsSince(t0));

  // Coverage of the plan's windows, decided as the service decides it.
  const double start = record.t_s.front();
  WindowSpec window;
  window.fit_from = start + a.options.plan.warmup_h * core::kSecondsPerHour;
  window.fit_to = window.fit_from + a.options.plan.fit_h * core::kSecondsPerHour;
  window.eval_to = window.fit_to + a.options.plan.eval_h * core::kSecondsPerHour;
  const CoverageCheck coverage = CheckCoverage(record, window, a.min_coverage);
  std::vector<InputWarning> warnings = read->warnings;
  AddCoverageWarnings(coverage, std::max(kLowCoverage, a.min_coverage), warnings);
  const json input = InputToJson(*read);
  if (!coverage.sufficient) return PrintInsufficient(a, coverage, warnings, input);

  std::vector<core::Method> methods;
  if (a.method == "both") {
    methods = {core::Method::kPaper, core::Method::kRefined};
  } else {
    auto m = core::ParseMethod(a.method);
    if (!m) return Fail(a, m.error());
    methods = {*m};
  }

  struct Run {
    core::CampaignOptions options;
    std::optional<core::CampaignResult> result;
    std::optional<core::Error> error;
  };
  std::vector<Run> runs;
  for (core::Method m : methods) {
    Run run;
    run.options = a.options;
    run.options.fit.method = m;
    const auto t1 = std::chrono::steady_clock::now();
    core::Result<core::CampaignResult> r = core::RunCampaign(record, run.options);
    spdlog::info("{} campaign in {:.3f} s", core::MethodName(m), SecondsSince(t1));
    if (r) {
      run.result = std::move(r).value();
      // The input's warnings first, then the fit's: one list.
      run.result->warnings.insert(run.result->warnings.begin(), warnings.begin(), warnings.end());
    } else {
      run.error = r.error();
    }
    runs.push_back(std::move(run));
  }

  // A single method: its error is the command's error.
  if (runs.size() == 1 && runs[0].error) return Fail(a, *runs[0].error);

  bool any_error = false;
  std::string text;
  if (a.format == "json") {
    json j;
    const auto fit_json = [&](const Run& run) {
      json f = CampaignToJson(*run.result, run.options);
      f["options"]["min_coverage"] = a.min_coverage;
      f["input"] = input;
      return f;
    };
    if (runs.size() == 1) {
      j = fit_json(runs[0]);
    } else {
      for (const Run& run : runs) {
        const char* name = core::MethodName(run.options.fit.method);
        j[name] = run.result ? fit_json(run) : ErrorBody(*run.error);
        any_error = any_error || run.error.has_value();
      }
    }
    text = j.dump(a.compact ? -1 : 2) + "\n";
  } else if (runs.size() == 1) {
    text = CampaignToTable(*runs[0].result, runs[0].options);
  } else {
    std::vector<TableColumn> cols;
    for (const Run& run : runs) {
      cols.push_back(TableColumn{core::MethodName(run.options.fit.method),
                                 run.result ? &*run.result : nullptr, run.error});
      any_error = any_error || run.error.has_value();
    }
    text = ComparisonTable(cols, a.options);
  }
  if (auto err = WriteText("-", text)) {
    std::fprintf(stderr, "servodrift: %s\n", err->c_str());
    return kExitData;
  }
  for (const Run& run : runs) {
    if (run.error) {
      std::fprintf(stderr, "servodrift: %s: error %s: %s\n",
                   core::MethodName(run.options.fit.method), run.error->name().data(),
                   run.error->message.c_str());
    }
  }
  return any_error ? kExitData : kExitOk;
}

// The database of `backup` and `check` without --db: $SERVODRIFT_DB, else
// serve's default.
std::string DefaultDbPath() {
  const char* env = std::getenv("SERVODRIFT_DB");
  return env != nullptr && *env != 0 ? env : "./var/servodrift.db";
}

}  // namespace

// `servodrift backup DEST [--db PATH]` (see storage/backup.h).
struct BackupArgs {
  std::string db;
  std::string dest;
};

CLI::App* AddBackup(CLI::App& app, BackupArgs& a) {
  CLI::App* cmd = app.add_subcommand(
      "backup",
      "Copy the service database while `servodrift serve` runs (SQLite online backup: one "
      "consistent snapshot, checked, written to DEST.tmp and renamed). Restore: stop the "
      "server, put the copy in place of the database, delete its -wal and -shm files, start.");
  cmd->add_option("DEST", a.dest, "backup file to write")->required();
  cmd->add_option("--db", a.db,
                  "database to copy (default: $SERVODRIFT_DB, else ./var/servodrift.db)");
  return cmd;
}

int RunBackup(BackupArgs a) {
  if (a.db.empty()) a.db = DefaultDbPath();
  if (!std::filesystem::exists(a.db)) {
    std::fprintf(stderr, "servodrift backup: no database at %s\n", a.db.c_str());
    return kExitData;
  }
  auto stats = BackupDatabase(a.db, a.dest);
  if (!stats) {
    std::fprintf(stderr, "servodrift backup: %s\n", stats.error().message.c_str());
    return kExitData;
  }
  std::fprintf(stderr, "servodrift backup: %s -> %s: %lld pages, %.1f MB in %.2f s, checked\n",
               a.db.c_str(), a.dest.c_str(), static_cast<long long>(stats->pages),
               static_cast<double>(stats->bytes) / 1e6, stats->seconds);
  return kExitOk;
}

// `servodrift check [--db PATH] [--full]` (see storage/db_check.h).
struct CheckArgs {
  std::string db;
  bool full = false;
};

CLI::App* AddCheck(CLI::App& app, CheckArgs& a) {
  CLI::App* cmd = app.add_subcommand(
      "check",
      "Check the service database for corruption (SQLite quick_check, or integrity_check with "
      "--full) on a read-only connection, safe beside a running server. Exit 0 when intact, "
      "2 when corrupt or unreadable (restore a backup: see `servodrift backup --help`).");
  cmd->add_option("--db", a.db,
                  "database to check (default: $SERVODRIFT_DB, else ./var/servodrift.db)");
  cmd->add_flag("--full", a.full, "also check every index entry against its row (slower)");
  return cmd;
}

int RunCheck(CheckArgs a) {
  if (a.db.empty()) a.db = DefaultDbPath();
  if (!std::filesystem::exists(a.db)) {
    std::fprintf(stderr, "servodrift check: no database at %s\n", a.db.c_str());
    return kExitData;
  }
  auto report = CheckDatabase(a.db, a.full ? CheckDepth::kFull : CheckDepth::kQuick);
  if (!report) {
    const core::ErrorCode code = report.error().code;
    const bool corrupt =
        code == core::ErrorCode::kSqliteCorrupt || code == core::ErrorCode::kSqliteNotadb;
    std::fprintf(stderr, "servodrift check: %s: %s: %s\n", a.db.c_str(),
                 corrupt ? "CORRUPT" : "cannot check", report.error().message.c_str());
    return kExitData;
  }
  for (const std::string& p : report->problems) {
    std::fprintf(stderr, "servodrift check: %s: %s\n", a.db.c_str(), p.c_str());
  }
  std::fprintf(stderr, "servodrift check: %s: %s (%s check, %.2f s)\n", a.db.c_str(),
               report->ok ? "ok" : "CORRUPT", a.full ? "full" : "quick", report->seconds);
  return report->ok ? kExitOk : kExitData;
}

int RunCli(int argc, char** argv) {
  CLI::App app{
      "servodrift " SERVODRIFT_VERSION
      " — servo test of free-rotor gyroscopes: simulate records, identify the drift model, "
      "judge the residuals.\nUnits: time Unix s UTC, angles °, residuals ″, rates °/h.",
      "servodrift"};
  app.set_version_flag("--version", std::string(SERVODRIFT_VERSION));
  app.require_subcommand(1);

  SimulateArgs simulate;
  FeedCmdArgs feed;
  FitArgs fit;
  FitArgs compare;
  CLI::App* simulate_cmd = AddSimulate(app, simulate);
  CLI::App* fit_cmd = AddFit(app, fit, false);
  CLI::App* compare_cmd = AddFit(app, compare, true);
  ServeCommand serve(app);
  CLI::App* feed_cmd = AddFeed(app, feed);
  BackupArgs backup;
  CLI::App* backup_cmd = AddBackup(app, backup);
  CheckArgs check;
  CLI::App* check_cmd = AddCheck(app, check);
  UsersCommands users(app);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? kExitOk : kExitUsage;
  }

  try {
    if (simulate_cmd->parsed()) return RunSimulate(simulate);
    if (fit_cmd->parsed()) return RunFit(fit);
    if (compare_cmd->parsed()) return RunFit(compare);
    if (serve.parsed()) return serve.Run();
    if (feed_cmd->parsed()) return RunFeedCommand(feed);
    if (backup_cmd->parsed()) return RunBackup(backup);
    if (check_cmd->parsed()) return RunCheck(check);
    if (users.parsed()) return users.Run();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "servodrift: internal error: %s\n", e.what());
    return kExitData;
  }
  return kExitUsage;
}

}  // namespace servodrift::server
