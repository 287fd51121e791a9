// HTTP API, samples: posted batches (CSV or NDJSON) and the decimated or CSV export (api/api.h).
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
#include "campaigns/scheduler.h"
#include "wire/csv.h"
#include "wire/ingest_protocol.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

constexpr std::size_t kMaxListedRejects = 100;
constexpr std::size_t kCsvChunkBytes = 256 * 1024;

// "t,theta_x,theta_y" row as FormatSamplesCsv writes it (t 6 decimals, angles
// 9, std::to_chars fixed).
void AppendCsvRow(std::string& out, const Sample& s) {
  char buf[96];
  char* p = buf;
  char* end = buf + sizeof buf;
  p = std::to_chars(p, end, s.t_s, std::chars_format::fixed, 6).ptr;
  *p++ = ',';
  p = std::to_chars(p, end, s.theta_x_deg, std::chars_format::fixed, 9).ptr;
  *p++ = ',';
  p = std::to_chars(p, end, s.theta_y_deg, std::chars_format::fixed, 9).ptr;
  *p++ = '\n';
  out.append(buf, p);
}

std::string MediaType(std::string_view content_type) {
  std::string m(content_type.substr(0, content_type.find(';')));
  while (!m.empty() && m.back() == ' ') m.pop_back();
  for (char& c : m) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return m;
}

}  // namespace

void Api::Impl::PostSamples(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  const std::string media = MediaType(req.Header("content-type"));
  ParsedBody parsed;
  if (media.empty() || media == "text/csv" || media == "text/plain") {
    parsed = ParseCsvBody(req.body);
  } else if (media == "application/x-ndjson" || media == "application/ndjson" ||
             media == "application/jsonl") {
    parsed = ParseNdjsonBody(req.body);
  } else {
    return reply(Response::Error(core::ErrorCode::kUnsupportedMediaType,
                                 "expected text/csv or application/x-ndjson, got " + media));
  }
  req.body.clear();
  req.body.shrink_to_fit();
  auto shared = std::make_shared<ParsedBody>(std::move(parsed));
  const std::int64_t run_id = *id;
  Metrics* m = metrics;
  SubmitWrite<InsertResult>(
      reply, shared->samples.size(),
      [run_id, shared](Store& s) {
        return s.InsertSamples(run_id, std::span<const Sample>(shared->samples));
      },
      [shared, m, run_id, sched = options.scheduler](core::Result<InsertResult> res,
                                                     const Reply& r) {
        if (!res) return r(Response::FromError(res.error()));
        if (sched != nullptr && res->accepted > 0) sched->Poke(run_id);
        std::vector<ParsedBody::Reject> rejects = std::move(shared->rejects);
        m->samples_rejected.Inc("parse", rejects.size());
        m->samples_rejected.Inc("invalid", res->invalid.size());
        m->samples_rejected.Inc("conflict", res->conflicts.size());
        for (const auto* list : {&res->invalid, &res->conflicts}) {
          for (const RejectedSample& x : *list) {
            rejects.push_back({shared->lines.at(x.index), x.reason});
          }
        }
        std::sort(rejects.begin(), rejects.end(),
                  [](const auto& a, const auto& b) { return a.line < b.line; });
        json listed = json::array();
        for (std::size_t i = 0; i < rejects.size() && i < kMaxListedRejects; ++i) {
          listed.push_back({{"line", rejects[i].line}, {"error", rejects[i].error}});
        }
        m->samples_accepted.Inc(static_cast<std::uint64_t>(res->accepted));
        m->samples_duplicate.Inc(static_cast<std::uint64_t>(res->duplicates));
        r(Response::Json(rejects.empty() ? 200 : 400, {{"accepted", res->accepted},
                                                       {"duplicates", res->duplicates},
                                                       {"rejected", listed},
                                                       {"rejected_total", rejects.size()}}));
      });
}

void Api::Impl::GetSamples(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  auto from = QueryDouble(req, "from");
  auto to = QueryDouble(req, "to");
  auto max_points = QueryInt(req, "max_points");
  if (!from) return reply(Response::FromError(from.error()));
  if (!to) return reply(Response::FromError(to.error()));
  if (!max_points) return reply(Response::FromError(max_points.error()));
  TimeRange range;
  if (*from) range.from_s = **from;
  if (*to) range.to_s = **to;
  const std::int64_t run_id = *id;
  auto run = readers.With([&](StoreReader& r) { return r.GetRun(run_id); });
  if (!run) return reply(Response::FromError(run.error()));
  const std::string format = req.Query("format").value_or("json");
  if (format == "csv") return reply(CsvStream(run_id, range));
  if (format != "json")
    return reply(BadRequest(core::ErrorCode::kBadParam, "format: expected json or csv"));
  int n = options.default_max_points;
  if (*max_points) {
    if (**max_points < 2)
      return reply(BadRequest(core::ErrorCode::kBadParam, "max_points: expected ≥ 2"));
    n = static_cast<int>(std::min<std::int64_t>(**max_points, options.max_max_points));
  }
  auto d = readers.With([&](StoreReader& r) { return r.Decimated(run_id, range, n); });
  if (!d) return reply(Response::FromError(d.error()));
  reply(Response::Json(200, DecimatedJson(*d)));
}

// The full-resolution range as chunked CSV, one store read per chunk, so
// memory stays at one chunk whatever the range.
Response Api::Impl::CsvStream(std::int64_t run_id, TimeRange range) {
  struct State {
    TimeRange range;
    bool header = false;
    bool done = false;
  };
  auto st = std::make_shared<State>(State{range});
  Response r;
  r.content_type = "text/csv";
  r.stream = [this, st, run_id]() -> std::optional<std::string> {
    if (st->done) return std::nullopt;
    std::string chunk;
    if (!st->header) {
      chunk = "t,theta_x,theta_y\n";
      st->header = true;
    }
    bool cut = false;
    std::optional<double> last;
    auto n = readers.With([&](StoreReader& rd) {
      return rd.ReadSamples(run_id, st->range, [&](std::span<const Sample> block) {
        for (const Sample& s : block) AppendCsvRow(chunk, s);
        last = block.back().t_s;
        if (chunk.size() >= kCsvChunkBytes) {
          cut = true;
          return false;
        }
        return true;
      });
    });
    if (!n) throw std::runtime_error("CSV export read failed: " + n.error().message);
    if (!cut || !last) {
      st->done = true;
    } else {
      st->range.from_s = static_cast<double>(TimeKeyUs(*last) + 1) / 1e6;
    }
    if (chunk.empty()) return std::nullopt;
    return chunk;
  };
  return r;
}

}  // namespace servodrift::server
