// QA sign-offs (storage/signoffs.h).
#include "storage/signoffs.h"

#include <utility>

namespace servodrift::server {

namespace {

#define SD_SIGNOFF_STMT(var, db, sql)        \
  auto var##_r = (db).Cached(sql);           \
  if (!var##_r.ok()) return var##_r.error(); \
  CachedStatement var = std::move(var##_r).value()

// Columns: id, run_id, fit_id, decision, reason, actor, role, verdict, at.
SignoffRecord ReadRow(const Statement& st) {
  SignoffRecord s;
  s.id = st.ColumnInt64(0);
  s.run_id = st.ColumnInt64(1);
  s.fit_id = st.ColumnInt64(2);
  s.decision = std::string(st.ColumnText(3));
  s.reason = std::string(st.ColumnText(4));
  s.actor = std::string(st.ColumnText(5));
  s.role = std::string(st.ColumnText(6));
  s.verdict = std::string(st.ColumnText(7));
  s.at = st.ColumnDouble(8);
  return s;
}

bool OnlySpace(std::string_view s) {
  return s.find_first_not_of(" \t\r\n") == std::string_view::npos;
}

}  // namespace

core::Result<SignoffRecord> AddSignoff(Store& s, const SignoffSpec& spec) {
  if (spec.decision != "accept" && spec.decision != "reject") {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "decision: expected \"accept\" or \"reject\""};
  }
  if (OnlySpace(spec.reason)) {
    return core::Error{core::ErrorCode::kInvalidArgument, "reason: a sign-off needs a reason"};
  }
  if (spec.reason.size() > kMaxSignoffReasonBytes) {
    return core::Error{
        core::ErrorCode::kInvalidArgument,
        "reason is longer than " + std::to_string(kMaxSignoffReasonBytes) + " bytes"};
  }
  const std::string run_name = std::string("run ") + std::to_string(spec.run_id);
  {
    SD_SIGNOFF_STMT(run, s.db(), "SELECT 1 FROM runs WHERE id = ?1");
    run->Bind(1, spec.run_id);
    auto row = run->Step();
    if (!row) return row.error();
    if (!*row) return core::Error{core::ErrorCode::kNotFound, "no " + run_name};
  }
  std::int64_t fit_id = 0;
  std::string verdict;
  {
    // The fit named, which must be the run's; else its current ok campaign
    // result.
    SD_SIGNOFF_STMT(
        fit, s.db(),
        "SELECT id, COALESCE(json_extract(CASE WHEN json_valid(result_json) THEN result_json "
        "END, '$.verdict.result'), 'unknown') FROM fits WHERE run_id = ?1 AND "
        "(CASE WHEN ?2 IS NULL THEN window_key = 'campaign' AND current = 1 AND status = 'ok' "
        "ELSE id = ?2 END)");
    fit->Bind(1, spec.run_id).Bind(2, spec.fit_id);
    auto row = fit->Step();
    if (!row) return row.error();
    if (!*row) {
      return core::Error{
          core::ErrorCode::kNotFound,
          spec.fit_id
              ? std::string("fit ") + std::to_string(*spec.fit_id) + " is not a fit of " + run_name
              : run_name + " has no evaluated campaign to sign off (give fit_id)"};
    }
    fit_id = fit->ColumnInt64(0);
    verdict = std::string(fit->ColumnText(1));
  }
  SD_SIGNOFF_STMT(st, s.db(),
                  "INSERT INTO signoffs(run_id, fit_id, decision, reason, actor, role, verdict, "
                  "at) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)");
  st->Bind(1, spec.run_id)
      .Bind(2, fit_id)
      .Bind(3, spec.decision)
      .Bind(4, spec.reason)
      .Bind(5, spec.actor)
      .Bind(6, spec.role)
      .Bind(7, verdict)
      .Bind(8, spec.at);
  if (auto r = st->Run(); !r) return r.error();
  SignoffRecord out;
  out.id = s.db().LastInsertRowId();
  out.run_id = spec.run_id;
  out.fit_id = fit_id;
  out.decision = spec.decision;
  out.reason = spec.reason;
  out.actor = spec.actor;
  out.role = spec.role;
  out.verdict = std::move(verdict);
  out.at = spec.at;
  return out;
}

core::Result<std::vector<SignoffRecord>> ListSignoffs(StoreReader& r, std::int64_t run_id) {
  SD_SIGNOFF_STMT(st, r.db(),
                  "SELECT id, run_id, fit_id, decision, reason, actor, role, verdict, at "
                  "FROM signoffs WHERE run_id = ?1 ORDER BY id");
  st->Bind(1, run_id);
  std::vector<SignoffRecord> out;
  while (true) {
    auto row = st->Step();
    if (!row) return row.error();
    if (!*row) break;
    out.push_back(ReadRow(*st));
  }
  return out;
}

core::Result<std::map<std::int64_t, SignoffRecord>> CurrentSignoffs(
    StoreReader& r, std::span<const std::int64_t> run_ids) {
  std::map<std::int64_t, SignoffRecord> out;
  SD_SIGNOFF_STMT(st, r.db(),
                  "SELECT id, run_id, fit_id, decision, reason, actor, role, verdict, at "
                  "FROM signoffs WHERE run_id = ?1 ORDER BY id DESC LIMIT 1");
  for (const std::int64_t id : run_ids) {
    st->Reset();
    st->Bind(1, id);
    auto row = st->Step();
    if (!row) return row.error();
    if (*row) out.emplace(id, ReadRow(*st));
  }
  return out;
}

}  // namespace servodrift::server
