// A run's lifecycle and its notes (schema 0005): metadata edits, archive,
// soft delete, restore, the purge after the retention grace period, the idle
// timeout, and notes (storage/store.h). One method per action: each is the
// one place its change is written.
#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "storage/store.h"
#include "store_sql.h"

namespace servodrift::server {
namespace {

core::Error NoRun(std::int64_t run_id) {
  return core::Error{core::ErrorCode::kNotFound, "no run " + std::to_string(run_id)};
}

std::optional<std::string> OrNull(const std::string& s) {
  return s.empty() ? std::nullopt : std::optional<std::string>(s);
}

// The run's status and marks, for the checks every action makes first.
struct RunState {
  std::string status;
  bool archived = false;
  bool deleted = false;
};

core::Result<RunState> ReadState(Database& db, std::int64_t run_id) {
  SD_TRY_STMT(st, db, "SELECT status, archived_at, deleted_at FROM runs WHERE id = ?1");
  st->Bind(1, run_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NoRun(run_id);
  return RunState{std::string(st->ColumnText(0)), !st->ColumnIsNull(1), !st->ColumnIsNull(2)};
}

core::Error Deleted(std::int64_t run_id) {
  return core::Error{core::ErrorCode::kRunDeleted,
                     "run " + std::to_string(run_id) + " is deleted; restore it first"};
}

core::Error Active(std::int64_t run_id, const char* action) {
  return core::Error{
      core::ErrorCode::kRunActive,
      "run " + std::to_string(run_id) + " is active; finish or abort it before " + action + " it"};
}

constexpr const char* kNoteColumns =
    "SELECT n.id, n.run_id, n.t_from_s, n.t_to_s, n.text, n.author, n.created_at FROM notes n ";

NoteRecord ReadNote(const Statement& st) {
  NoteRecord n;
  n.id = st.ColumnInt64(0);
  n.run_id = st.ColumnInt64(1);
  n.t_from_s = st.ColumnDouble(2);
  if (!st.ColumnIsNull(3)) n.t_to_s = st.ColumnDouble(3);
  n.text = st.ColumnText(4);
  n.author = st.ColumnText(5);
  n.created_at = st.ColumnDouble(6);
  return n;
}

core::Result<std::vector<NoteRecord>> ReadNotes(Statement& st) {
  std::vector<NoteRecord> out;
  for (;;) {
    auto row = st.Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    out.push_back(ReadNote(st));
  }
  return out;
}

}  // namespace

// --- reader -------------------------------------------------------------------

core::Result<std::vector<NoteRecord>> StoreReader::ListNotes(std::int64_t run_id) {
  auto exists = RunExists(run_id);
  if (!exists) return exists.error();
  if (!*exists) return NoRun(run_id);
  static const std::string kSql =
      std::string(kNoteColumns) + "WHERE n.run_id = ?1 ORDER BY n.t_from_s, n.id";
  SD_TRY_STMT(st, *db_, kSql);
  st->Bind(1, run_id);
  return ReadNotes(*st);
}

core::Result<std::vector<NoteRecord>> StoreReader::ListNotesBetween(double from_s, double to_s,
                                                                    int limit) {
  static const std::string kSql =
      std::string(kNoteColumns) +
      "JOIN runs r ON r.id = n.run_id WHERE r.deleted_at IS NULL AND n.t_from_s < ?2 "
      "AND COALESCE(n.t_to_s, n.t_from_s) >= ?1 ORDER BY n.t_from_s, n.id LIMIT ?3";
  SD_TRY_STMT(st, *db_, kSql);
  st->Bind(1, from_s).Bind(2, to_s).Bind(3, std::clamp(limit, 1, 10000));
  return ReadNotes(*st);
}

core::Result<NoteRecord> StoreReader::GetNote(std::int64_t note_id) {
  static const std::string kSql = std::string(kNoteColumns) + "WHERE n.id = ?1";
  SD_TRY_STMT(st, *db_, kSql);
  st->Bind(1, note_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return core::Error{core::ErrorCode::kNotFound, "no note " + std::to_string(note_id)};
  return ReadNote(*st);
}

// --- writer -------------------------------------------------------------------

// Store::UpdateRunMetadata is in store.cc, beside the metadata rule of CreateRun.

Status Store::ArchiveRun(std::int64_t run_id, const RunChange& change) {
  auto state = ReadState(db_, run_id);
  if (!state) return state.error();
  if (state->deleted) return Deleted(run_id);
  if (state->status == "active") return Active(run_id, "archiving");
  if (state->archived) return OkStatus();
  SD_TRY_STMT(st, db_, "UPDATE runs SET archived_at = ?2, archived_by = ?3 WHERE id = ?1");
  st->Bind(1, run_id).Bind(2, change.at_s.value_or(NowUnixSeconds())).Bind(3, OrNull(change.by));
  return st->Run();
}

Status Store::DeleteRun(std::int64_t run_id, const RunChange& change) {
  auto state = ReadState(db_, run_id);
  if (!state) return state.error();
  if (state->status == "active") return Active(run_id, "deleting");
  if (state->deleted) return OkStatus();
  {
    // A QA sign-off is an append-only record (schema 0006) that keeps its
    // run: such a run can be archived, not deleted and purged.
    SD_TRY_STMT(so, db_, "SELECT 1 FROM signoffs WHERE run_id = ?1 LIMIT 1");
    so->Bind(1, run_id);
    auto row = so->Step();
    if (!row) return row.error();
    if (*row) {
      return core::Error{core::ErrorCode::kRunSignedOff,
                         "run " + std::to_string(run_id) +
                             " has a QA sign-off, which is kept with its run; archive it instead"};
    }
  }
  SD_TRY_STMT(st, db_, "UPDATE runs SET deleted_at = ?2, deleted_by = ?3 WHERE id = ?1");
  st->Bind(1, run_id).Bind(2, change.at_s.value_or(NowUnixSeconds())).Bind(3, OrNull(change.by));
  return st->Run();
}

Status Store::RestoreRun(std::int64_t run_id, const RunChange&) {
  auto state = ReadState(db_, run_id);
  if (!state) return state.error();
  SD_TRY_STMT(st, db_,
              "UPDATE runs SET archived_at = NULL, archived_by = NULL, deleted_at = NULL, "
              "deleted_by = NULL WHERE id = ?1");
  st->Bind(1, run_id);
  return st->Run();
}

core::Result<std::vector<std::int64_t>> Store::PurgeDeletedRuns(double deleted_before_s,
                                                                int max_runs) {
  std::vector<std::int64_t> ids;
  {
    SD_TRY_STMT(st, db_,
                "SELECT id FROM runs WHERE deleted_at IS NOT NULL AND deleted_at <= ?1 "
                "ORDER BY deleted_at, id LIMIT ?2");
    st->Bind(1, deleted_before_s).Bind(2, std::max(1, max_runs));
    for (;;) {
      auto row = st->Step();
      if (!row.ok()) return row.error();
      if (!*row) break;
      ids.push_back(st->ColumnInt64(0));
    }
  }
  if (ids.empty()) return ids;
  auto scope = BeginWrite();
  if (!scope) return scope.error();
  // ON DELETE CASCADE removes the blocks, fits, jobs, reports and notes.
  SD_TRY_STMT(del, db_, "DELETE FROM runs WHERE id = ?1 AND deleted_at IS NOT NULL");
  for (std::int64_t id : ids) {
    del->Bind(1, id);
    SD_TRY(del->Run());
    del->Reset();
    ForgetTail(id);
  }
  SD_TRY(scope.value().Commit());
  return ids;
}

core::Result<std::vector<std::int64_t>> Store::FinishIdleRuns(double now_s, double idle_s) {
  if (!(idle_s > 0) || !std::isfinite(idle_s) || !std::isfinite(now_s)) {
    return core::Error{core::ErrorCode::kInvalidArgument, "FinishIdleRuns needs idle_s > 0"};
  }
  std::vector<std::int64_t> ids;
  {
    SD_TRY_STMT(st, db_,
                "UPDATE runs SET status = 'finished', finished_at = ?1, "
                "finish_reason = 'idle_timeout', finished_by = 'scheduler' "
                "WHERE status = 'active' AND deleted_at IS NULL "
                "AND COALESCE(last_ingest_at, created_at) <= ?2 RETURNING id");
    st->Bind(1, now_s).Bind(2, now_s - idle_s);
    for (;;) {
      auto row = st->Step();
      if (!row.ok()) return row.error();
      if (!*row) break;
      ids.push_back(st->ColumnInt64(0));
    }
  }
  for (std::int64_t id : ids) ForgetTail(id);
  std::sort(ids.begin(), ids.end());
  return ids;
}

core::Result<NoteRecord> Store::AddNote(const NoteSpec& note) {
  if (note.text.empty()) {
    return core::Error{core::ErrorCode::kInvalidArgument, "text: expected a non-empty string"};
  }
  if (!std::isfinite(note.t_from_s) || (note.t_to_s && !std::isfinite(*note.t_to_s))) {
    return core::Error{core::ErrorCode::kInvalidArgument, "t_from_s/t_to_s: expected numbers"};
  }
  if (note.t_to_s && *note.t_to_s < note.t_from_s) {
    return core::Error{core::ErrorCode::kInvalidArgument, "t_to_s: expected ≥ t_from_s"};
  }
  auto state = ReadState(db_, note.run_id);
  if (!state) return state.error();
  if (state->deleted) return Deleted(note.run_id);
  NoteRecord out;
  out.run_id = note.run_id;
  out.t_from_s = note.t_from_s;
  out.t_to_s = note.t_to_s;
  out.text = note.text;
  out.author = note.author;
  out.created_at = note.created_at.value_or(NowUnixSeconds());
  SD_TRY_STMT(st, db_,
              "INSERT INTO notes(run_id, t_from_s, t_to_s, text, author, created_at) "
              "VALUES (?1, ?2, ?3, ?4, ?5, ?6)");
  st->Bind(1, out.run_id)
      .Bind(2, out.t_from_s)
      .Bind(3, out.t_to_s)
      .Bind(4, out.text)
      .Bind(5, out.author)
      .Bind(6, out.created_at);
  SD_TRY(st->Run());
  out.id = db_.LastInsertRowId();
  return out;
}

core::Result<NoteRecord> Store::DeleteNote(std::int64_t note_id) {
  auto note = reader_->GetNote(note_id);
  if (!note) return note.error();
  SD_TRY_STMT(st, db_, "DELETE FROM notes WHERE id = ?1");
  st->Bind(1, note_id);
  SD_TRY(st->Run());
  return note;
}

}  // namespace servodrift::server
