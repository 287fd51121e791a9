// HTTP API, acceptance reports: make, list, get, and a run's report (api/api.h).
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
#include "reports/report_builder.h"
#include "reports/report_from_store.h"
#include "reports/time_zone.h"
#include "wire/json_util.h"

namespace servodrift::server {

// {"id", "kind", "since", "until", "created_at", "run_id", "report": <json>}
// spliced as text: the stored report JSON is not parsed again.
Response Api::Impl::ReportResponse(int status, const ReportRecord& rec, const std::string& report) {
  const json head = {{"id", rec.id},
                     {"kind", rec.kind},
                     {"since", Num(rec.since)},
                     {"until", Num(rec.until)},
                     {"created_at", Num(rec.created_at)},
                     {"run_id", rec.run_id ? json(*rec.run_id) : json(nullptr)}};
  std::string body = head.dump();
  body.pop_back();  // the closing brace
  body += ",\"report\":";
  body += report;
  body += '}';
  return Response::Text(status, std::move(body), "application/json");
}

// POST /api/v1/reports {"since": t, "until": t, "timezone": "Europe/Berlin"},
// times in Unix seconds or ISO-8601 (all optional: from the first campaign,
// now, and the service's timezone). The zone is recorded in the report
// (meta.timezone) and its HTML printed in it; an unknown zone is 400
// invalid_argument. A period without any evaluated (or failed) campaign
// window: 422 empty_period, nothing stored.
void Api::Impl::PostReport(Request& req, const PathParams&, Reply reply) {
  json b = json::object();
  if (req.body.find_first_not_of(" \t\r\n") != std::string::npos) {
    auto body = ParseJsonObject(req.body);
    if (!body) return reply(Response::FromError(body.error()));
    b = std::move(body).value();
  }
  if (auto e = RefuseUnknownFields(b, {"since", "until", "timezone"})) {
    return reply(Response::FromError(*e));
  }
  std::string timezone = options.timezone;
  if (b.contains("timezone") && !b["timezone"].is_null()) {
    if (!b["timezone"].is_string()) {
      return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                              "timezone: expected an IANA zone name (a string), e.g. "
                              "\"Europe/Berlin\" or \"UTC\""));
    }
    timezone = b["timezone"].get<std::string>();
    if (auto why = TimeZoneNameProblem(timezone)) {
      return reply(BadRequest(core::ErrorCode::kInvalidArgument, "timezone: " + *why));
    }
  }
  const double now = NowUnixSeconds();
  double since = 0, until = now;
  bool since_given = false;
  for (auto [key, dst] : {std::pair<const char*, double*>{"since", &since}, {"until", &until}}) {
    if (!b.contains(key) || b[key].is_null()) continue;
    auto t = ParseTimeValue(b[key], key);
    if (!t) return reply(Response::FromError(t.error()));
    *dst = *t;
    if (dst == &since) since_given = true;
  }
  if (since > until)
    return reply(BadRequest(core::ErrorCode::kBadParam, "since must not be after until"));
  const Identity who = Who(req);
  PostToPool(reply, "report", [this, who, since, since_given, until, now, timezone, reply] {
    ReportRequest rq;
    rq.timezone = timezone;
    rq.since = since;
    rq.since_open = !since_given;
    rq.until = until;
    rq.kind = "on_demand";
    rq.generated_at = now;
    auto made = readers.With([&](StoreReader& r) { return MakeReport(r, rq); });
    if (!made) return reply(Response::FromError(made.error()));
    // A period in which nothing was evaluated is refused, not stored as an
    // empty report (documented in README, "Campaigns and reports").
    const json summary = At(ParseOrEmpty(made->json), {"summary"});
    const auto count = [&](const char* k) {
      return summary.contains(k) && summary[k].is_number() ? summary[k].get<double>() : 0.0;
    };
    if (count("campaigns") == 0 && count("not_evaluated") == 0) {
      return reply(Response::Error(
          core::ErrorCode::kEmptyPeriod,
          std::string("no campaign was evaluated ") +
              (since_given
                   ? std::string("in [") + UtcIso8601(since) + ", " + UtcIso8601(until) + ")"
                   : std::string("before ") + UtcIso8601(until)) +
              "; nothing was stored (GET /api/v1/runs shows the runs and their stages)"));
    }
    ReportSpec report = std::move(made).value();
    report.created_at = now;
    auto spec = std::make_shared<const ReportSpec>(std::move(report));
    SubmitAudited<std::int64_t>(
        reply, who, "report.create", "report:?",
        [spec](Store& s, AuditChange& change) -> core::Result<std::int64_t> {
          auto id = s.SaveReport(*spec);
          if (!id) return id.error();
          change.target = std::string("report:") + std::to_string(*id);
          change.after = {{"id", *id},
                          {"kind", spec->kind},
                          {"since", Num(spec->since)},
                          {"until", Num(spec->until)}};
          return id;
        },
        [spec](core::Result<std::int64_t> id, const Reply& r) {
          if (!id) return r(Response::FromError(id.error()));
          ReportRecord rec;
          rec.id = *id;
          rec.kind = spec->kind;
          rec.since = spec->since;
          rec.until = spec->until;
          rec.created_at = spec->created_at.value_or(std::nan(""));
          r(ReportResponse(201, rec, spec->json));
        });
  });
}

void Api::Impl::ListReports(Request& req, const PathParams&, Reply reply) {
  auto limit = QueryInt(req, "limit");
  if (!limit) return reply(Response::FromError(limit.error()));
  constexpr std::int64_t kDefaultLimit = 50, kMaxLimit = 1000;
  const std::int64_t n = limit->value_or(kDefaultLimit);
  if (n < 1 || n > kMaxLimit)
    return reply(BadRequest(core::ErrorCode::kBadParam, "limit: expected 1..1000"));
  auto items =
      readers.With([&](StoreReader& r) { return ListReportSummaries(r, static_cast<int>(n)); });
  if (!items) return reply(Response::FromError(items.error()));
  json out = json::array();
  for (const ReportListItem& it : *items) {
    const ReportRecord& rec = it.record;
    out.push_back({{"id", rec.id},
                   {"kind", rec.kind},
                   {"since", Num(rec.since)},
                   {"until", Num(rec.until)},
                   {"created_at", Num(rec.created_at)},
                   {"run_id", rec.run_id ? json(*rec.run_id) : json(nullptr)},
                   {"summary", it.summary}});
  }
  reply(Response::Json(200, {{"reports", out}}));
}

// GET /api/v1/reports/{id} (JSON) and /api/v1/reports/{id}.html.
void Api::Impl::GetReport(Request&, const PathParams& p, Reply reply) {
  std::string_view text = p.at("id");
  constexpr std::string_view kHtml = ".html";
  const bool html = text.ends_with(kHtml);
  if (html) text.remove_suffix(kHtml.size());
  auto id = ParseInt(text);
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such report"));
  auto rec = readers.With([&](StoreReader& r) { return r.GetReport(*id); });
  if (!rec) return reply(Response::FromError(rec.error()));
  if (html) return reply(Response::Text(200, std::move(rec->html), "text/html; charset=utf-8"));
  reply(ReportResponse(200, *rec, rec->json));
}

// GET /api/v1/runs/{id}/report[.html]: the report JSON itself (kind "run").
void Api::Impl::GetRunReport(const PathParams& p, Reply reply, bool html) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  const std::int64_t run_id = *id;
  PostToPool(reply, "run report", [this, run_id, html, reply] {
    ReportRequest rq;
    rq.kind = "run";
    rq.run_id = run_id;
    rq.timezone = options.timezone;
    rq.generated_at = NowUnixSeconds();
    auto made = readers.With([&](StoreReader& r) { return MakeReport(r, rq); });
    if (!made) return reply(Response::FromError(made.error()));
    if (html) return reply(Response::Text(200, std::move(made->html), "text/html; charset=utf-8"));
    reply(Response::Text(200, std::move(made->json), "application/json"));
  });
}

}  // namespace servodrift::server
