// HTTP API, a run's live stream: Server-Sent Events (api/api.h).
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/post.hpp>
#include <charconv>
#include <chrono>
#include <cmath>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "api_impl.h"
#include "wire/json_util.h"

namespace servodrift::server {

// GET /api/v1/runs/{id}/live: Server-Sent Events, the
// dashboard's live plot. Events:
//   retry: 2000                        first, the client's reconnect delay
//   event: run, data: GET /runs/{id}   at start and after a commit (≤ 1/s),
//                                       and when its stream turns stalled
//   event: samples, id: T, data: {t, theta_x, theta_y, source_count,
//       decimated}                      the samples with t > the last sent,
//                                       min/max decimated to max_points
//   ": keep-alive"                      a comment after 15 s of silence
// The stream starts after t = `after` (or the Last-Event-ID header, which
// an EventSource sends when it reconnects); without either, after the
// run's newest sample now. The session polls the producer every 250 ms;
// it reads the store only when IngestWriter::generation() has moved (some
// commit happened), so an idle stream costs one atomic load per poll.
void Api::Impl::LiveRun(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  auto after = QueryDouble(req, "after");
  if (!after) return reply(Response::FromError(after.error()));
  auto n = MaxPoints(req);
  if (!n) return reply(Response::FromError(n.error()));
  std::optional<double> start = *after;
  if (const std::string_view last_id = req.Header("last-event-id"); !last_id.empty()) {
    start = ParseDouble(last_id);
    if (!start)
      return reply(BadRequest(core::ErrorCode::kBadParam, "Last-Event-ID: expected a time"));
  }
  // Unix seconds a sample can have (the store keys t in microseconds, so a
  // wild value must not reach the key conversion).
  constexpr double kMaxAbsT = 1e11;
  if (start && std::fabs(*start) > kMaxAbsT) {
    return reply(
        BadRequest(core::ErrorCode::kBadParam, "after / Last-Event-ID: not a plausible time"));
  }
  const std::int64_t run_id = *id;
  auto run = readers.With([&](StoreReader& r) { return r.GetRun(run_id); });
  if (!run) return reply(Response::FromError(run.error()));
  if (!start) start = run->last_t.value_or(-INFINITY);
  reply(LiveStream(run_id, *start, *n));
}

Response Api::Impl::LiveStream(std::int64_t run_id, double after, int max_points) {
  using Clock = std::chrono::steady_clock;
  static constexpr auto kRunEvery = std::chrono::seconds(1);
  static constexpr auto kKeepAlive = std::chrono::seconds(15);
  struct State {
    double after;  // newest t sent
    bool started = false;
    std::uint64_t samples_gen = 0, run_gen = 0;  // generation last looked at
    Clock::time_point run_sent, last_write;
    std::optional<double> stalls_at;  // of the run last sent (RunStream::stalls_at)
  };
  auto st = std::make_shared<State>();
  st->after = after;
  Response r;
  r.content_type = "text/event-stream";
  r.headers.emplace_back("Cache-Control", "no-cache");
  r.headers.emplace_back("X-Accel-Buffering", "no");  // nginx: pass events through at once
  r.stream_poll = std::chrono::milliseconds(250);
  r.stream = [this, st, run_id, max_points]() -> std::optional<std::string> {
    const auto now = Clock::now();
    const std::uint64_t gen = writer->generation();  // before the reads
    std::string out;
    if (!st->started) {
      st->started = true;
      st->samples_gen = st->run_gen = gen - 1;  // look once at the start
      out += "retry: 2000\n\n";
    }
    if (gen != st->samples_gen) {
      st->samples_gen = gen;
      TimeRange range;
      if (std::isfinite(st->after))
        range.from_s = static_cast<double>(TimeKeyUs(st->after) + 1) / 1e6;
      auto d =
          readers.With([&](StoreReader& rd) { return rd.Decimated(run_id, range, max_points); });
      if (!d) throw std::runtime_error("live samples: " + d.error().message);
      if (!d->points.t_s.empty()) {
        st->after = d->points.t_s.back();
        char id[64];
        std::snprintf(id, sizeof id, "%.6f", st->after);
        out += "event: samples\nid: ";
        out += id;
        out += "\ndata: " + DecimatedJson(*d).dump() + "\n\n";
      }
    }
    // A live stream that goes quiet turns stalled without any commit: the
    // run is sent again once its stall time has passed.
    const bool stalled_since_sent = st->stalls_at && NowUnixSeconds() > *st->stalls_at;
    if ((st->run_gen != gen || stalled_since_sent) &&
        (st->run_sent == Clock::time_point() || now - st->run_sent >= kRunEvery)) {
      auto body = RunBody(run_id, &st->stalls_at);
      if (!body) throw std::runtime_error("live run: " + body.error().message);
      st->run_gen = gen;
      st->run_sent = now;
      out += "event: run\ndata: " + *body + "\n\n";
    }
    if (out.empty() && now - st->last_write >= kKeepAlive) out = ": keep-alive\n\n";
    if (!out.empty()) st->last_write = now;
    return out;
  };
  return r;
}

}  // namespace servodrift::server
