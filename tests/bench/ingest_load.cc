// servodrift_ingest_load: load generator for the TCP ingest listener of
// `servodrift serve` (wire protocol in wire/ingest_protocol.h).
//
// Opens one TCP stream per run, sends the hello, then samples `t,theta_x,theta_y`
//  * --rate 0: as fast as the server takes them (batches of --batch lines, at
//    most --window lines unacknowledged per stream), or
//  * --rate HZ: one line per 1/HZ s per stream, phases spread over the period.
// After --warmup s it measures for --duration s: samples acknowledged (from the
// acks' `count`, so only committed samples count), ack latency (a line's send
// → the first ack whose `lines` covers it; at --rate 0 per batch, the batch's
// last line), this process's CPU time and, with --watch-pid, the server's CPU
// time and VmRSS (sampled every 0.5 s) and VmHWM. Then it stops sending, waits
// up to --drain s for the last acks, and prints one JSON object on stdout.
//
// Runs come from --run ID:TOKEN (repeated; --streams defaults to their count),
// or are created through the HTTP admin API with --http and --admin-token: one
// table "load-<pid>-<time>", one run per stream (gyro LOAD-<i>).
//
// One thread runs every stream on one io_context, so the generator uses at
// most one core; the JSON reports its CPU share, and at --rate 0 how often a
// stream had to wait for an ack because --window lines were unacknowledged
// (window_stalls), so a reader can tell whether the generator was the
// bottleneck. At --rate 0 the ack latency is mostly queueing: up to --window
// lines per stream wait in socket buffers and the server's queue. Exit status: 0 ok, 1 a stream
// failed (refused hello, connection lost, line errors), 2 bad arguments or setup failure.
#include <sys/resource.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read_until.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <deque>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "net/listen.h"
#include "wire/ingest_protocol.h"

namespace {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = net::ip::tcp;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
using servodrift::server::Hello;
using servodrift::server::ServerMessage;

struct Options {
  std::string ingest;  // HOST:PORT of the TCP listener
  std::string http;    // HOST:PORT of the HTTP API (run creation)
  std::string admin_token;
  std::vector<std::string> runs;  // "ID:TOKEN"
  int streams = 0;
  double rate_hz = 0;  // 0: as fast as possible
  double warmup_s = 3;
  double duration_s = 20;
  double drain_s = 15;
  int batch_lines = 1000;     // --rate 0: lines per write
  int window_lines = 50'000;  // --rate 0: unacknowledged lines per stream
  double t0_s = 1.7e9;        // first sample's t
  int watch_pid = 0;
};

struct RunRef {
  std::int64_t id = 0;
  std::string token;
};

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// --- measurement of this process and of the server --------------------------

double SelfCpuS() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  const auto tv = [](const timeval& t) {
    return static_cast<double>(t.tv_sec) + static_cast<double>(t.tv_usec) * 1e-6;
  };
  return tv(u.ru_utime) + tv(u.ru_stime);
}

// utime + stime of process `pid` (s), from /proc/PID/stat; nullopt if gone.
std::optional<double> ProcCpuS(int pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  const auto paren = text.rfind(')');  // the command name may hold spaces
  if (paren == std::string::npos) return std::nullopt;
  std::istringstream in(text.substr(paren + 2));
  std::string field;
  double utime = 0, stime = 0;
  // Fields after the name: state(3) ... utime(14) stime(15).
  for (int i = 3; i <= 15 && in >> field; ++i) {
    if (i == 14) utime = std::stod(field);
    if (i == 15) stime = std::stod(field);
  }
  return (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

// A "VmRSS:" style field of /proc/PID/status in kB; nullopt if absent.
std::optional<long> ProcStatusKb(int pid, std::string_view key) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(f, line)) {
    if (line.starts_with(key) && line.size() > key.size() && line[key.size()] == ':') {
      return std::stol(line.substr(key.size() + 1));
    }
  }
  return std::nullopt;
}

// --- run creation through the HTTP admin API -----------------------------------

class AdminClient {
 public:
  AdminClient(net::io_context& io, const servodrift::server::ListenAddress& a, std::string token)
      : stream_(io), host_(servodrift::server::FormatListenAddress(a)), token_(std::move(token)) {
    tcp::resolver resolver(io);
    stream_.connect(resolver.resolve(a.host, std::to_string(a.port)));
  }

  // POSTs `body` to `target`; returns the JSON reply. Throws unless 201.
  json Post(const std::string& target, const json& body) {
    http::request<http::string_body> req{http::verb::post, target, 11};
    req.set(http::field::host, host_);
    req.set(http::field::authorization, "Bearer " + token_);
    req.set(http::field::content_type, "application/json");
    req.body() = body.dump();
    req.prepare_payload();
    http::write(stream_, req);
    beast::flat_buffer buf;
    http::response<http::string_body> res;
    http::read(stream_, buf, res);
    if (res.result_int() != 201) {
      throw std::runtime_error("POST " + target + ": HTTP " + std::to_string(res.result_int()) +
                               " " + res.body());
    }
    return json::parse(res.body());
  }

 private:
  beast::tcp_stream stream_;
  std::string host_;
  std::string token_;
};

std::vector<RunRef> CreateRuns(net::io_context& io, const Options& o) {
  auto addr = servodrift::server::ParseListenAddress(o.http);
  if (!addr) throw std::runtime_error(addr.error().message);
  AdminClient admin(io, *addr, o.admin_token);
  const std::string table =
      "load-" + std::to_string(getpid()) + "-" +
      std::to_string(std::chrono::system_clock::now().time_since_epoch() / std::chrono::seconds(1));
  admin.Post("/api/v1/tables", {{"name", table}, {"latitude_deg", 45.0}});
  std::vector<RunRef> runs;
  for (int i = 0; i < o.streams; ++i) {
    json r = admin.Post("/api/v1/runs", {{"gyro", "LOAD-" + std::to_string(i)}, {"table", table}});
    runs.push_back({r.at("id").get<std::int64_t>(), r.at("ingest_token").get<std::string>()});
  }
  return runs;
}

// --- the streams -------------------------------------------------------------------

// What every stream shares: the schedule and the counters. One thread only.
struct Shared {
  Options opt;
  Clock::time_point measure_begin = Clock::time_point::max();
  Clock::time_point measure_end = Clock::time_point::max();
  bool stopping = false;           // no more sends
  std::vector<double> latency_ms;  // of lines sent and acked inside the window
  std::int64_t line_errors = 0;
  std::int64_t window_stalls = 0;  // --rate 0: times a stream waited for an ack to send
  std::string first_line_error;
  std::vector<std::string> failures;  // one per failed stream
  int open_streams = 0;
  std::function<void()> on_all_settled;  // when stopping and every stream is settled/closed
};

class Stream : public std::enable_shared_from_this<Stream> {
 public:
  Stream(net::io_context& io, Shared& shared, int index, RunRef run)
      : socket_(io), timer_(io), sh_(shared), index_(index), run_(std::move(run)) {
    const double rate = sh_.opt.rate_hz;
    step_us_ = rate > 0 ? static_cast<std::int64_t>(std::llround(1e6 / rate)) : 100'000;
    t_us_ = static_cast<std::int64_t>(std::llround(sh_.opt.t0_s * 1e6));
  }

  void Start(const tcp::endpoint& ep) {
    ++sh_.open_streams;
    socket_.async_connect(ep, [self = shared_from_this()](boost::system::error_code ec) {
      if (ec) return self->Fail("connect: " + ec.message());
      self->socket_.set_option(tcp::no_delay(true));
      Hello h;
      h.run = self->run_.id;
      h.token = self->run_.token;
      self->pending_ = servodrift::server::FormatHello(h) + "\n";
      self->next_line_ = 2;  // the hello is line 1
      self->Flush();
      self->Read();
    });
  }

  std::int64_t acked_count() const { return acked_count_; }
  std::int64_t sent_samples() const { return next_line_ > 2 ? next_line_ - 2 : 0; }
  bool settled() const { return closed_ || acked_lines_ + 1 >= next_line_; }

  // Called when sending stops: settled streams close now, others on their last ack.
  void OnStopping() {
    timer_.cancel();
    MaybeClose();
  }

 private:
  struct Batch {
    std::int64_t last_line;
    Clock::time_point sent;
  };

  void Read() {
    net::async_read_until(socket_, net::dynamic_buffer(in_), '\n',
                          [self = shared_from_this()](boost::system::error_code ec, std::size_t n) {
                            if (ec) {
                              if (self->closed_) return;
                              return self->Fail("read: " + ec.message());
                            }
                            std::string line = self->in_.substr(0, n - 1);
                            self->in_.erase(0, n);
                            if (!line.empty() && line.back() == '\r') line.pop_back();
                            if (!self->OnMessage(line)) return;
                            self->Read();
                          });
  }

  // Returns false when the stream is finished.
  bool OnMessage(std::string_view line) {
    auto m = servodrift::server::ParseServerMessage(line);
    if (!m) {
      Fail("unexpected server line: " + std::string(line));
      return false;
    }
    switch (m->kind) {
      case ServerMessage::Kind::kHelloRefused:
        Fail("hello refused: " + m->error);
        return false;
      case ServerMessage::Kind::kHelloOk:
        started_ = true;
        // A resumed run (--run): continue after its newest sample, so every
        // line is a new sample rather than a duplicate.
        if (m->t) {
          t_us_ = std::max(t_us_, static_cast<std::int64_t>(std::llround(*m->t * 1e6)) + step_us_);
        }
        if (sh_.opt.rate_hz > 0) {
          // Spread the streams' phases over one period.
          const double period_s = 1.0 / sh_.opt.rate_hz;
          next_tick_ = Clock::now() +
                       std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
                           period_s * index_ / std::max(1, sh_.opt.streams)));
          ScheduleTick();
        } else {
          FillAndFlush();
        }
        return true;
      case ServerMessage::Kind::kBusy:
        // Storage failing on the server: it keeps the lines and retries; the
        // acks (and their latency) come later.
        return true;
      case ServerMessage::Kind::kLineError:
        if (sh_.line_errors++ == 0) {
          sh_.first_line_error = "line " + std::to_string(m->line) + ": " + m->error;
        }
        return true;
      case ServerMessage::Kind::kAck: {
        const auto now = Clock::now();
        acked_count_ = m->count;
        acked_lines_ = std::max(acked_lines_, m->lines);
        while (!batches_.empty() && batches_.front().last_line <= acked_lines_) {
          const Batch& b = batches_.front();
          if (b.sent >= sh_.measure_begin && now <= sh_.measure_end) {
            sh_.latency_ms.push_back(Seconds(now - b.sent) * 1e3);
          }
          batches_.pop_front();
        }
        if (sh_.stopping) {
          MaybeClose();
          return !closed_;
        }
        if (sh_.opt.rate_hz == 0) FillAndFlush();
        return true;
      }
    }
    return true;
  }

  // Appends the line of the next sample to pending_.
  void AppendSample() {
    // t as integer microseconds printed with 6 decimals: exact on the wire.
    char buf[96];
    const std::int64_t k = next_line_ - 2;
    const double x = 1.0 + 1e-4 * std::sin(static_cast<double>(k) * 0.01);
    const double y = -0.5 + 1e-4 * std::cos(static_cast<double>(k) * 0.013);
    const int n =
        std::snprintf(buf, sizeof buf, "%lld.%06lld,", static_cast<long long>(t_us_ / 1'000'000),
                      static_cast<long long>(t_us_ % 1'000'000));
    char* p = buf + n;
    p = std::to_chars(p, buf + sizeof buf, x, std::chars_format::fixed, 9).ptr;
    *p++ = ',';
    p = std::to_chars(p, buf + sizeof buf, y, std::chars_format::fixed, 9).ptr;
    *p++ = '\n';
    pending_.append(buf, p);
    t_us_ += step_us_;
    ++next_line_;
  }

  // --rate 0: queue a batch if the window allows and nothing is being written.
  void FillAndFlush() {
    if (writing_ || sh_.stopping || !started_) return;
    const std::int64_t unacked = next_line_ - 1 - acked_lines_;
    const std::int64_t n =
        std::min<std::int64_t>(sh_.opt.batch_lines, sh_.opt.window_lines - unacked);
    if (n <= 0) {
      if (Clock::now() >= sh_.measure_begin) ++sh_.window_stalls;
      return;
    }
    for (std::int64_t i = 0; i < n; ++i) AppendSample();
    batches_.push_back({next_line_ - 1, Clock::now()});
    Flush();
  }

  // --rate HZ: one line per tick at next_tick_, next_tick_ + 1/HZ, … (an
  // absolute schedule: no drift).
  void ScheduleTick() {
    timer_.expires_at(next_tick_);
    timer_.async_wait([self = shared_from_this()](boost::system::error_code ec) {
      if (!ec) self->Tick();
    });
  }

  void Tick() {
    if (sh_.stopping) return;
    AppendSample();
    batches_.push_back({next_line_ - 1, Clock::now()});
    Flush();
    next_tick_ += std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(1.0 / sh_.opt.rate_hz));
    ScheduleTick();
  }

  // Writes pending_ unless a write is in flight (then it goes after it).
  void Flush() {
    if (writing_ || pending_.empty() || closed_) return;
    writing_ = true;
    out_.swap(pending_);
    pending_.clear();
    net::async_write(socket_, net::buffer(out_),
                     [self = shared_from_this()](boost::system::error_code ec, std::size_t) {
                       self->writing_ = false;
                       if (ec) {
                         if (self->closed_) return;
                         return self->Fail("write: " + ec.message());
                       }
                       self->out_.clear();
                       if (self->sh_.stopping) {
                         self->MaybeClose();
                       } else if (self->sh_.opt.rate_hz == 0) {
                         self->FillAndFlush();
                       } else {
                         self->Flush();
                       }
                     });
  }

  void MaybeClose() {
    if (closed_ || !settled() || writing_) return;
    Close();
  }

  void Close() {
    if (closed_) return;
    closed_ = true;
    timer_.cancel();
    boost::system::error_code ignored;
    socket_.shutdown(tcp::socket::shutdown_both, ignored);
    socket_.close(ignored);
    if (--sh_.open_streams == 0 && sh_.on_all_settled) sh_.on_all_settled();
  }

  void Fail(const std::string& why) {
    if (closed_) return;
    sh_.failures.push_back("stream " + std::to_string(index_) + " (run " + std::to_string(run_.id) +
                           "): " + why);
    Close();
  }

  tcp::socket socket_;
  net::steady_timer timer_;
  Shared& sh_;
  int index_;
  RunRef run_;
  std::int64_t step_us_ = 0;
  std::int64_t t_us_ = 0;
  std::int64_t next_line_ = 1;    // number of the next line to send
  std::int64_t acked_lines_ = 0;  // the latest ack's `lines`
  std::int64_t acked_count_ = 0;  // the latest ack's `count`
  std::string in_, pending_, out_;
  std::deque<Batch> batches_;  // sent, not yet covered by an ack
  Clock::time_point next_tick_;
  bool started_ = false;
  bool writing_ = false;
  bool closed_ = false;
};

struct Percentiles {
  double p50 = 0, p99 = 0, max = 0;
};

// Nearest-rank percentiles; zeros when empty.
Percentiles Summarize(std::vector<double> v) {
  Percentiles p;
  if (v.empty()) return p;
  std::sort(v.begin(), v.end());
  const auto rank = [&](double q) {
    const auto i = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size())));
    return v[std::clamp<std::size_t>(i, 1, v.size()) - 1];
  };
  p.p50 = rank(0.50);
  p.p99 = rank(0.99);
  p.max = v.back();
  return p;
}

int Run(const Options& opt) {
  net::io_context io;
  std::vector<RunRef> runs;
  for (const std::string& r : opt.runs) {
    const auto colon = r.find(':');
    if (colon == std::string::npos) throw std::invalid_argument("--run: expected ID:TOKEN");
    runs.push_back({std::stoll(r.substr(0, colon)), r.substr(colon + 1)});
  }
  Options o = opt;
  if (runs.empty()) {
    if (o.http.empty() || o.admin_token.empty()) {
      throw std::invalid_argument("give --run ID:TOKEN, or --http and --admin-token");
    }
    if (o.streams <= 0) o.streams = 16;
    runs = CreateRuns(io, o);
  } else {
    if (o.streams <= 0) o.streams = static_cast<int>(runs.size());
    if (o.streams > static_cast<int>(runs.size())) {
      throw std::invalid_argument("--streams exceeds the --run list");
    }
    runs.resize(static_cast<std::size_t>(o.streams));
  }
  auto addr = servodrift::server::ParseListenAddress(o.ingest);
  if (!addr) throw std::invalid_argument(addr.error().message);
  const tcp::endpoint ep =
      *tcp::resolver(io).resolve(addr->host, std::to_string(addr->port)).begin();

  Shared sh;
  sh.opt = o;
  std::vector<std::shared_ptr<Stream>> streams;
  for (int i = 0; i < o.streams; ++i) {
    streams.push_back(std::make_shared<Stream>(io, sh, i, runs[static_cast<std::size_t>(i)]));
  }
  const auto sum_acked = [&] {
    std::int64_t n = 0;
    for (const auto& s : streams) n += s->acked_count();
    return n;
  };

  const auto start = Clock::now();
  const auto to_dur = [](double s) {
    return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
  };
  sh.measure_begin = start + to_dur(o.warmup_s);
  sh.measure_end = sh.measure_begin + to_dur(o.duration_s);

  struct Snapshot {
    Clock::time_point at;
    std::int64_t acked = 0;
    double self_cpu_s = 0;
    std::optional<double> server_cpu_s;
  };
  const auto snapshot = [&] {
    Snapshot s{Clock::now(), sum_acked(), SelfCpuS(), std::nullopt};
    if (o.watch_pid > 0) s.server_cpu_s = ProcCpuS(o.watch_pid);
    return s;
  };
  Snapshot begin, end;
  long rss_max_kb = 0, rss_sum_kb = 0, rss_n = 0;

  net::steady_timer phase(io), rss_timer(io), drain_timer(io);
  std::function<void()> sample_rss = [&] {
    if (o.watch_pid <= 0) return;
    if (auto kb = ProcStatusKb(o.watch_pid, "VmRSS")) {
      rss_max_kb = std::max(rss_max_kb, *kb);
      rss_sum_kb += *kb;
      ++rss_n;
    }
    rss_timer.expires_after(std::chrono::milliseconds(500));
    rss_timer.async_wait([&](boost::system::error_code ec) {
      if (!ec) sample_rss();
    });
  };
  sh.on_all_settled = [&] {
    drain_timer.cancel();
    phase.cancel();
    rss_timer.cancel();
  };

  for (const auto& s : streams) s->Start(ep);
  phase.expires_at(sh.measure_begin);
  phase.async_wait([&](boost::system::error_code ec) {
    if (ec || sh.open_streams == 0) return;  // every stream failed: nothing to measure
    begin = snapshot();
    sample_rss();
    phase.expires_at(sh.measure_end);
    phase.async_wait([&](boost::system::error_code ec2) {
      if (ec2) return;
      end = snapshot();
      rss_timer.cancel();
      sh.stopping = true;
      for (const auto& s : streams) s->OnStopping();
      drain_timer.expires_after(to_dur(o.drain_s));
      drain_timer.async_wait([&](boost::system::error_code ec3) {
        if (!ec3) io.stop();  // unsettled streams are reported below
      });
    });
  });
  io.run();

  const bool measured = end.at != Clock::time_point{};
  const double window_s = measured ? Seconds(end.at - begin.at) : 0;
  std::int64_t sent = 0, acked = 0, unsettled = 0;
  for (const auto& s : streams) {
    sent += s->sent_samples();
    acked += s->acked_count();
    if (!s->settled()) ++unsettled;
  }
  const Percentiles lat = Summarize(sh.latency_ms);
  json out = {
      {"mode", o.rate_hz > 0 ? "paced" : "max"},
      {"streams", o.streams},
      {"rate_hz_per_stream", o.rate_hz},
      {"warmup_s", o.warmup_s},
      {"duration_s", window_s},
      {"batch_lines", o.rate_hz > 0 ? 1 : o.batch_lines},
      {"window_lines", o.window_lines},
      {"window_stalls", sh.window_stalls},
      {"acked_in_window", end.acked - begin.acked},
      {"acked_samples_per_s",
       window_s > 0 ? static_cast<double>(end.acked - begin.acked) / window_s : 0.0},
      {"sent_total", sent},
      {"acked_total", acked},
      {"unsettled_streams", unsettled},
      {"line_errors", sh.line_errors},
      {"latency_ms",
       {{"n", sh.latency_ms.size()}, {"p50", lat.p50}, {"p99", lat.p99}, {"max", lat.max}}},
      {"client_cpu_s", end.self_cpu_s - begin.self_cpu_s},
      {"client_cpu_fraction", window_s > 0 ? (end.self_cpu_s - begin.self_cpu_s) / window_s : 0},
  };
  if (!sh.first_line_error.empty()) out["first_line_error"] = sh.first_line_error;
  if (o.watch_pid > 0) {
    json srv = {{"pid", o.watch_pid}};
    if (begin.server_cpu_s && end.server_cpu_s && window_s > 0) {
      srv["cpu_s"] = *end.server_cpu_s - *begin.server_cpu_s;
      srv["cpu_fraction"] = (*end.server_cpu_s - *begin.server_cpu_s) / window_s;
    }
    if (rss_n > 0) {
      srv["rss_max_kb"] = rss_max_kb;
      srv["rss_mean_kb"] = rss_sum_kb / rss_n;
    }
    if (auto hwm = ProcStatusKb(o.watch_pid, "VmHWM")) srv["hwm_kb"] = *hwm;
    out["server"] = srv;
  }
  if (!sh.failures.empty()) out["failures"] = sh.failures;
  if (!measured) out["failures"].push_back("the run ended before the measurement window closed");
  std::cout << out.dump() << std::endl;
  return (sh.failures.empty() && measured && sh.line_errors == 0 && unsettled == 0) ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  CLI::App app{
      "Load generator for the servodrift TCP ingest listener: N streams, one per run, at full "
      "speed (--rate 0) or paced; prints one JSON line of acked samples/s, ack latency, CPU, "
      "server RSS."};
  app.add_option("--ingest", o.ingest, "TCP ingest address HOST:PORT")->required();
  app.add_option("--http", o.http, "HTTP API address HOST:PORT (to create the runs)");
  app.add_option("--admin-token", o.admin_token, "admin bearer token (to create the runs)");
  app.add_option("--run", o.runs, "an existing run as ID:TOKEN (repeatable)");
  app.add_option("--streams", o.streams, "streams (default: the --run count, else 16)");
  app.add_option("--rate", o.rate_hz, "samples/s per stream; 0: as fast as possible")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--warmup", o.warmup_s, "seconds before the measurement")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--duration", o.duration_s, "measurement seconds")->check(CLI::PositiveNumber);
  app.add_option("--drain", o.drain_s, "seconds to wait for the last acks")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--batch", o.batch_lines, "--rate 0: lines per write")
      ->check(CLI::Range(1, 1'000'000));
  app.add_option("--window", o.window_lines, "--rate 0: most unacknowledged lines per stream")
      ->check(CLI::Range(1, 100'000'000));
  app.add_option("--t0", o.t0_s, "t of each stream's first sample, Unix s");
  app.add_option("--watch-pid", o.watch_pid, "server PID: report its CPU time, VmRSS, VmHWM");
  CLI11_PARSE(app, argc, argv);
  try {
    return Run(o);
  } catch (const std::exception& e) {
    std::cerr << "servodrift_ingest_load: " << e.what() << "\n";
    return 2;
  }
}
