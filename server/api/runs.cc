// HTTP API, runs: create, list, get, finish, and a run's gaps (api/api.h);
// the rest of a run's lifecycle and its notes are in lifecycle.cc.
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
#include "campaigns/campaign_schedule.h"
#include "campaigns/scheduler.h"
#include "campaigns/window_fit.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

// A run as the API shows it. `schedule` is RunScheduleJson (null when not
// computed); its stage replaces the plan-only RunStage.
json RunToJson(const RunInfo& r, double retention_s, json schedule = nullptr,
               json stream = nullptr) {
  const json stage = schedule.is_object() ? schedule["stage"] : json(std::string(RunStage(r)));
  return {{"id", r.id},
          {"gyro", {{"serial", r.gyro_serial}, {"model", r.gyro_model}}},
          {"table", {{"id", r.table_id}, {"name", r.table_name}, {"latitude_deg", r.latitude_deg}}},
          {"plan", ParseOrEmpty(r.plan_json)},
          {"limits", ParseOrEmpty(r.limits_json)},
          {"metadata", ParseOrEmpty(r.metadata_json)},
          {"angle_unit", AngleUnitName(r.angle_unit)},
          {"status", std::string(RunStatusName(r.status))},
          {"stage", stage},
          {"schedule", std::move(schedule)},
          {"created_at", Num(r.created_at)},
          {"finished_at", Num(r.finished_at)},
          {"samples", r.samples},
          {"first_t", Num(r.first_t)},
          {"last_t", Num(r.last_t)},
          {"coverage", Num(r.coverage)},
          {"latest_fit", r.latest_fit ? FitSummary(*r.latest_fit) : json(nullptr)},
          {"verdict", r.latest_fit ? FitSummary(*r.latest_fit)["verdict"] : json(nullptr)},
          {"lifecycle", LifecycleJson(r, retention_s)},
          {"stream", std::move(stream)}};
}

json IsoOrNull(const std::optional<double>& unix_s) {
  return unix_s ? json(UtcIso8601(*unix_s)) : json(nullptr);
}

}  // namespace

namespace api_detail {

json RunStreamJson(const RunStream& s) {
  return {{"state", std::string(StreamStateName(s.state))},
          {"last_sample_t_s", Num(s.last_sample_t_s)},
          {"last_sample_wall", IsoOrNull(s.last_sample_wall)},
          {"last_sample_wall_s", Num(s.last_sample_wall)},
          {"last_sample_age_s", Num(s.last_sample_age_s)},
          {"rate_hz", Num(s.rate_hz)},
          {"expected_interval_s", Num(s.expected_interval_s)},
          {"stall_after_s", Num(s.stall_after_s)},
          {"stalled_since", IsoOrNull(s.stalled_since)},
          {"stalled_since_s", Num(s.stalled_since)}};
}

}  // namespace api_detail

namespace {}  // namespace

void Api::Impl::CreateRun(Request& req, const PathParams&, Reply reply) {
  auto body = ParseJsonObject(req.body);
  if (!body) return reply(Response::FromError(body.error()));
  const json& b = *body;
  if (auto e = RefuseUnknownFields(
          b, {"gyro", "table", "gyro_model", "plan", "angle_unit", "limits", "metadata"})) {
    return reply(Response::FromError(*e));
  }
  RunSpec spec;
  if (!b.contains("gyro") || !b["gyro"].is_string() || b["gyro"].get<std::string>().empty()) {
    return reply(
        BadRequest(core::ErrorCode::kInvalidArgument, "gyro: expected a serial number (string)"));
  }
  if (!b.contains("table") || !b["table"].is_string()) {
    return reply(
        BadRequest(core::ErrorCode::kInvalidArgument, "table: expected a table name (string)"));
  }
  spec.gyro_serial = b["gyro"].get<std::string>();
  spec.table_name = b["table"].get<std::string>();
  if (b.contains("gyro_model")) {
    if (!b["gyro_model"].is_string()) {
      return reply(BadRequest(core::ErrorCode::kInvalidArgument, "gyro_model: expected a string"));
    }
    spec.gyro_model = b["gyro_model"].get<std::string>();
  }
  if (b.contains("plan")) {
    // Validation and the warmup_h "auto" option: campaigns/campaign_schedule.h.
    auto plan = ParseRunPlan(b["plan"]);
    if (!plan) return reply(BadRequest(plan.error().code, plan.error().message));
    spec.plan = *plan;
  }
  if (b.contains("angle_unit")) {
    auto unit = ParseAngleUnitField(b["angle_unit"]);
    if (!unit) return reply(BadRequest(unit.error().code, unit.error().message));
    spec.angle_unit = *unit;
  }
  if (b.contains("limits")) {
    auto l = ParseLimits(b["limits"]);
    if (!l) return reply(Response::FromError(l.error()));
    if (b["limits"].is_object() && b["limits"].contains("aging")) {
      return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                              "limits.aging: aging alarm limits belong to the gyro model's "
                              "acceptance profile (PUT /api/v1/profiles/{model}), not to a run"));
    }
    spec.limits_json = b["limits"].dump();
  }
  if (b.contains("metadata")) {
    auto metadata = MetadataField(b["metadata"]);
    if (!metadata) return reply(Response::FromError(metadata.error()));
    spec.metadata_json = std::move(metadata).value();
  }
  SubmitAudited<CreatedRun>(
      reply, req, "run.create", "run:?",
      [spec = std::move(spec)](Store& s, AuditChange& change) -> core::Result<CreatedRun> {
        auto run = s.CreateRun(spec);
        if (!run) return run.error();
        change.target = std::string("run:") + std::to_string(run->id);
        change.after = {
            {"id", run->id},
            {"gyro", spec.gyro_serial},
            {"gyro_model", spec.gyro_model},
            {"table", spec.table_name},
            {"plan", ParseOrEmpty(PlanJson(spec.plan))},
            {"limits", ParseOrEmpty(spec.limits_json)},
            {"angle_unit", spec.angle_unit ? json(AngleUnitName(*spec.angle_unit)) : json(nullptr)},
            {"metadata", ParseOrEmpty(spec.metadata_json)}};
        return run;
      },
      [](core::Result<CreatedRun> run, const Reply& r) {
        if (!run) return r(Response::FromError(run.error()));
        r(Response::Json(201, {{"id", run->id}, {"ingest_token", run->ingest_token}}));
      });
}

void Api::Impl::ListRuns(Request& req, const PathParams&, Reply reply) {
  RunFilter f;
  const auto lower = [](std::string s) {
    for (char& ch : s) {
      if (ch >= 'A' && ch <= 'Z') ch = static_cast<char>(ch - 'A' + 'a');
    }
    return s;
  };
  if (auto g = req.Query("gyro"); g && !g->empty()) f.gyro_serial = *g;
  if (auto t = req.Query("table"); t && !t->empty()) f.table_name = *t;
  if (auto v = req.Query("verdict"); v && !v->empty()) f.verdict = *v;
  if (auto q = req.Query("q"); q && !q->empty()) {
    if (q->size() > 128) {
      return reply(BadRequest(core::ErrorCode::kBadParam, "q: at most 128 bytes"));
    }
    f.search = *q;
  }
  std::optional<std::string> stage;
  if (auto s = req.Query("stage"); s && !s->empty()) stage = lower(*s);
  auto since = QueryTime(req, "since");
  if (!since) return reply(Response::FromError(since.error()));
  auto until = QueryTime(req, "until");
  if (!until) return reply(Response::FromError(until.error()));
  f.created_since = *since;
  f.created_until = *until;
  if (auto s = req.Query("status"); s && !s->empty()) {
    f.status = ParseRunStatus(lower(*s));
    if (!f.status) {
      return reply(
          BadRequest(core::ErrorCode::kBadParam, "status: expected active, finished or aborted"));
    }
  }
  auto limit = QueryInt(req, "limit");
  auto cursor = QueryInt(req, "cursor");
  if (!limit) return reply(Response::FromError(limit.error()));
  if (!cursor) return reply(Response::FromError(cursor.error()));
  if (auto include = req.Query("include")) {
    auto flags = ParseInclude(*include);
    if (!flags) return reply(Response::FromError(flags.error()));
    f.include_archived = flags->first;
    f.include_deleted = flags->second;
  }
  if (*limit) f.limit = static_cast<int>(std::clamp<std::int64_t>(**limit, 1, 1000));
  f.cursor = *cursor;
  auto out = readers.With([&](StoreReader& r) -> core::Result<json> {
    auto page = r.ListRuns(f);
    if (!page) return page.error();
    json runs = json::array();
    for (const RunInfo& run : page->runs) {
      auto j = RunWithSchedule(r, run);
      if (!j) return j.error();
      // The stage is computed, not stored: filtered on this page (a page may
      // then hold fewer runs than `limit`; next_cursor still continues).
      if (stage &&
          !((*j)["stage"].is_string() && lower((*j)["stage"].get<std::string>()) == *stage)) {
        continue;
      }
      runs.push_back(std::move(j).value());
    }
    return json{{"runs", std::move(runs)},
                {"next_cursor", page->next_cursor ? json(*page->next_cursor) : json(nullptr)}};
  });
  if (!out) return reply(Response::FromError(out.error()));
  reply(Response::Json(200, *out));
}

// A run with its campaign schedule (stage, progress, windows), its window
// results read on `r`, and its stream (storage/run_activity.h): while the
// stream is stalled the next window has no ETA but "stalled_since".
core::Result<json> Api::Impl::RunWithSchedule(StoreReader& r, const RunInfo& run,
                                              RunStream* stream_out) {
  auto results = r.ListWindowResults(run.id);
  if (!results) return results.error();
  const RunStream stream = StreamOf(run);
  std::optional<double> rate;
  if (options.scheduler != nullptr) rate = options.scheduler->DataRate(run.id);
  const bool stalled = stream.state == StreamState::kStalled;
  if (stalled) rate.reset();
  json schedule = RunScheduleJson(run, *results, rate);
  if (json& next = schedule["next_window"]; next.is_object()) {
    next["stalled_since"] = stalled ? json(UtcIso8601(*stream.stalled_since)) : json(nullptr);
  }
  if (stream_out != nullptr) *stream_out = stream;
  // The early verdict while the evaluation window streams
  // (campaigns/early_verdicts.h); null otherwise.
  std::optional<json> early;
  if (options.scheduler != nullptr) early = options.scheduler->EarlyVerdict(run.id);
  schedule["early_verdict"] = early ? std::move(*early) : json(nullptr);
  json out = RunToJson(run, RetentionSeconds(), std::move(schedule), RunStreamJson(stream));
  // The current QA sign-off (storage/signoffs.h), null when none.
  const std::int64_t ids[] = {run.id};
  auto signoff = CurrentSignoffs(r, ids);
  if (!signoff) return signoff.error();
  out["signoff"] = signoff->empty() ? json(nullptr) : SignoffJson(signoff->begin()->second);
  return out;
}

RunStream Api::Impl::StreamOf(const RunInfo& run) const {
  return ComputeRunStream(run, writer->activity().Get(run.id), NowUnixSeconds(),
                          StreamSettings{options.stall_factor, options.stall_min_s});
}

// GET /api/v1/runs/{id}, the most polled route (dashboards, scripts): an
// answer built from the database is reused while no write has been
// committed since (IngestWriter::generation) and it is younger than
// kRunCacheTtl (the schedule's ETA moves with wall time).
void Api::Impl::GetRun(Request&, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  auto body = RunBody(*id);
  if (!body) return reply(Response::FromError(body.error()));
  reply(Response::Text(200, std::move(body).value(), "application/json"));
}

// POST /api/v1/runs/{id}/finish, body (optional; empty means finished):
// {"status": "finished" | "aborted", "reason": text ≤ kMaxReasonBytes}.
void Api::Impl::FinishRun(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  RunStatus status = RunStatus::kFinished;
  RunChange change;
  change.by = Actor(req);
  if (req.body.find_first_not_of(" \t\r\n") != std::string::npos) {
    auto body = ParseBodyFields(req.body, {"status", "reason"});
    if (!body) return reply(Response::FromError(body.error()));
    if (body->contains("status")) {
      const json& s = (*body)["status"];
      auto parsed = s.is_string() ? ParseRunStatus(s.get<std::string>()) : std::nullopt;
      if (!parsed || *parsed == RunStatus::kActive) {
        return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                                R"(status: expected "finished" or "aborted")"));
      }
      status = *parsed;
    }
    if (body->contains("reason")) {
      auto reason = TextField(*body, "reason", kMaxReasonBytes, true);
      if (!reason) return reply(Response::FromError(reason.error()));
      change.reason = *reason;
    }
  }
  const std::int64_t run_id = *id;
  SubmitAudited<std::monostate>(
      reply, req, "run.finish", std::string("run:") + std::to_string(run_id),
      [run_id, status, change = std::move(change)](Store& s, AuditChange& audit) -> Status {
        auto before = s.reader().GetRun(run_id);
        if (!before) return before.error();
        auto st = s.FinishRun(run_id, status, change);
        if (!st) return st;
        audit.before = {{"status", std::string(RunStatusName(before->status))}};
        audit.after = {{"status", std::string(RunStatusName(status))}};
        return st;
      },
      [run_id, status, change, sched = options.scheduler](Status st, const Reply& r) {
        if (!st) return r(Response::FromError(st.error()));
        if (sched != nullptr) sched->Poke(run_id);  // the campaign window is now complete
        r(Response::Json(
            200, {{"id", run_id},
                  {"status", std::string(RunStatusName(status))},
                  {"reason", change.reason.empty() ? json(nullptr) : json(change.reason)}}));
      });
}

// GET /api/v1/runs/{id}/gaps[?max_gaps=N] (default 1000, at most 100000):
// {"run", "first_t", "last_t", "samples", "interval_s", "threshold_s",
//  "gaps": [{"from", "to", "missing_s", "missing_samples_est"}],
//  "truncated", "complete_through"}. from/to are held samples (Unix
// seconds), the hole is the open interval between them; missing_s = to −
// from; missing_samples_est = round(missing_s / interval_s) − 1 (≥ 0).
// The held ranges are the complement: [first_t, gaps[0].from], [gaps[0].to,
// gaps[1].from], …, [gaps[-1].to, last_t] — not sent. truncated: more gaps
// follow; the list is exact up to complete_through (= last_t otherwise).
void Api::Impl::GetGaps(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  auto max_gaps = QueryInt(req, "max_gaps");
  if (!max_gaps) return reply(Response::FromError(max_gaps.error()));
  std::int64_t cap = 1000;
  if (*max_gaps) {
    if (**max_gaps < 0 || **max_gaps > 100000) {
      return reply(BadRequest(core::ErrorCode::kBadParam, "max_gaps: expected 0..100000"));
    }
    cap = **max_gaps;
  }
  const std::int64_t run_id = *id;
  auto g = readers.With(
      [&](StoreReader& r) { return r.ListGaps(run_id, static_cast<std::size_t>(cap)); });
  if (!g) return reply(Response::FromError(g.error()));
  json gaps = json::array();
  for (const Gap& x : g->gaps) {
    const double missing = x.to_s - x.from_s;
    const double est =
        g->interval_s > 0 ? std::max(0.0, std::round(missing / g->interval_s) - 1) : 0.0;
    gaps.push_back({{"from", Num(x.from_s)},
                    {"to", Num(x.to_s)},
                    {"missing_s", Num(missing)},
                    {"missing_samples_est", static_cast<std::int64_t>(est)}});
  }
  reply(Response::Json(200, {{"run", run_id},
                             {"first_t", Num(g->first_t)},
                             {"last_t", Num(g->last_t)},
                             {"samples", g->samples},
                             {"interval_s", Num(g->interval_s)},
                             {"threshold_s", Num(g->threshold_s)},
                             {"gaps", std::move(gaps)},
                             {"truncated", g->truncated},
                             {"complete_through", Num(g->complete_through_t)}}));
}

}  // namespace servodrift::server
