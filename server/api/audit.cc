// HTTP API, the audit trail: the audit log and QA sign-offs (api/api.h;
// storage/audit_log.h, storage/signoffs.h).
#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "api_impl.h"
#include "wire/json_util.h"

namespace servodrift::server {

// GET /api/v1/audit?after=SEQ&limit=N&target=T&actor=A → {"entries": [...],
// "next_after": seq of the last entry or null when the page is not full}.
// before/after are the stored JSON values.
void Api::Impl::ListAuditLog(Request& req, const PathParams&, Reply reply) {
  AuditFilter f;
  auto after = QueryInt(req, "after");
  if (!after) return reply(Response::FromError(after.error()));
  auto limit = QueryInt(req, "limit");
  if (!limit) return reply(Response::FromError(limit.error()));
  if (*after) f.after_seq = **after;
  if (*limit) f.limit = static_cast<int>(std::clamp<std::int64_t>(**limit, 1, 1000));
  if (auto t = req.Query("target"); t && !t->empty()) f.target = *t;
  if (auto a = req.Query("actor"); a && !a->empty()) f.actor = *a;
  auto rows = readers.With([&](StoreReader& r) { return ListAudit(r, f); });
  if (!rows) return reply(Response::FromError(rows.error()));
  json out = json::array();
  for (const AuditEntry& a : *rows) {
    out.push_back({{"seq", a.seq},
                   {"at", Num(a.entry.at)},
                   {"actor", a.entry.actor},
                   {"role", a.entry.role},
                   {"action", a.entry.action},
                   {"target", a.entry.target},
                   {"before", ParseOr(a.entry.before_json, json(nullptr))},
                   {"after", ParseOr(a.entry.after_json, json(nullptr))},
                   {"prev_hash", a.prev_hash},
                   {"hash", a.hash}});
  }
  const bool full = static_cast<int>(rows->size()) == std::clamp(f.limit, 1, 1000);
  reply(Response::Json(
      200, {{"entries", out},
            {"next_after", full && !rows->empty() ? json(rows->back().seq) : json(nullptr)}}));
}

// POST /api/v1/runs/{id}/signoff {"decision", "reason", "fit_id"?} → 201 the
// sign-off. Appended, never replacing an earlier one; audited as
// signoff.create on run:ID with the previous current sign-off as before.
void Api::Impl::PostSignoff(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  auto body = ParseJsonObject(req.body);
  if (!body) return reply(Response::FromError(body.error()));
  const json& b = *body;
  SignoffSpec spec;
  spec.run_id = *id;
  if (!b.contains("decision") || !b["decision"].is_string()) {
    return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                            "decision: expected \"accept\" or \"reject\""));
  }
  if (!b.contains("reason") || !b["reason"].is_string()) {
    return reply(BadRequest(core::ErrorCode::kInvalidArgument, "reason: expected a string"));
  }
  spec.decision = b["decision"].get<std::string>();
  spec.reason = b["reason"].get<std::string>();
  if (b.contains("fit_id") && !b["fit_id"].is_null()) {
    if (!b["fit_id"].is_number_integer()) {
      return reply(BadRequest(core::ErrorCode::kInvalidArgument, "fit_id: expected an integer"));
    }
    spec.fit_id = b["fit_id"].get<std::int64_t>();
  }
  const Identity who = Who(req);
  spec.actor = who.name;
  spec.role = RoleName(who.role);
  SubmitAudited<SignoffRecord>(
      reply, who, "signoff.create", std::string("run:") + std::to_string(*id),
      [spec](Store& s, AuditChange& change) mutable -> core::Result<SignoffRecord> {
        const std::int64_t run_ids[] = {spec.run_id};
        auto previous = CurrentSignoffs(s.reader(), run_ids);
        if (!previous) return previous.error();
        if (auto it = previous->find(spec.run_id); it != previous->end()) {
          change.before = SignoffJson(it->second);
        }
        spec.at = NowUnixSeconds();
        auto added = AddSignoff(s, spec);
        if (!added) return added.error();
        change.after = SignoffJson(*added);
        return added;
      },
      [](core::Result<SignoffRecord> so, const Reply& r) {
        if (!so) return r(Response::FromError(so.error()));
        r(Response::Json(201, SignoffJson(*so)));
      });
}

// GET /api/v1/runs/{id}/signoffs → {"run_id", "current", "signoffs": [...]}.
void Api::Impl::ListRunSignoffs(Request&, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  auto list = readers.With([&](StoreReader& r) -> core::Result<std::vector<SignoffRecord>> {
    auto run = r.GetRun(*id);
    if (!run) return run.error();
    return ListSignoffs(r, *id);
  });
  if (!list) return reply(Response::FromError(list.error()));
  json out = json::array();
  for (const SignoffRecord& s : *list) out.push_back(SignoffJson(s));
  reply(Response::Json(200, {{"run_id", *id},
                             {"current", list->empty() ? json(nullptr) : SignoffJson(list->back())},
                             {"signoffs", out}}));
}

}  // namespace servodrift::server
