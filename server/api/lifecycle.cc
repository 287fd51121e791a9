// HTTP API, a run's lifecycle and notes (api/api.h): metadata edits (PATCH),
// archive, soft delete, restore, and the notes of a run. Finish and abort are
// in runs.cc. Every change is one Store method (storage/store_lifecycle.cc),
// written with who (Actor) and when.
#include <algorithm>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "api_impl.h"
#include "wire/json_util.h"

namespace servodrift::server {

namespace api_detail {

std::string Actor(const Request& req) { return Who(req).name; }

core::Result<json> ParseBodyFields(const std::string& body,
                                   const std::vector<std::string>& allowed) {
  auto b = ParseJsonObject(body);
  if (!b) return b.error();
  const std::vector<std::string_view> valid(allowed.begin(), allowed.end());
  if (auto e = RefuseUnknownFields(*b, valid)) return *e;
  return b;
}

core::Result<std::string> TextField(const json& body, const char* name, std::size_t max_bytes,
                                    bool allow_empty, bool multiline) {
  const auto it = body.find(name);
  const auto bad = [name](const std::string& what) {
    return core::Error{core::ErrorCode::kInvalidArgument, std::string(name) + ": " + what};
  };
  if (it == body.end() || !it->is_string()) return bad("expected a string");
  std::string text = it->get<std::string>();
  if (text.empty() && !allow_empty) return bad("expected a non-empty string");
  if (text.size() > max_bytes) {
    return bad("at most " + std::to_string(max_bytes) + " bytes, got " +
               std::to_string(text.size()));
  }
  for (const char c : text) {
    const auto u = static_cast<unsigned char>(c);
    if ((u < 0x20 && !(multiline && (c == '\n' || c == '\t'))) || u == 0x7f) {
      return bad(multiline ? "control characters other than tab and newline are not allowed"
                           : "control characters are not allowed");
    }
  }
  return text;
}

core::Result<std::string> MetadataField(const json& metadata) {
  if (!metadata.is_object()) {
    return core::Error{core::ErrorCode::kInvalidArgument, "metadata: expected an object"};
  }
  // Size, depth and keys are checked by the store (the rule CreateRun applies).
  return metadata.dump(-1, ' ', false, json::error_handler_t::replace);
}

core::Result<std::pair<bool, bool>> ParseInclude(const std::string& include) {
  std::pair<bool, bool> out{false, false};
  std::size_t start = 0;
  while (start <= include.size()) {
    const std::size_t end = std::min(include.find(',', start), include.size());
    const std::string item = include.substr(start, end - start);
    if (item == "archived") {
      out.first = true;
    } else if (item == "deleted") {
      out.second = true;
    } else if (!item.empty()) {
      return core::Error{core::ErrorCode::kBadParam,
                         "include: expected a comma-separated list of archived, deleted"};
    }
    start = end + 1;
  }
  return out;
}

json LifecycleJson(const RunInfo& r, double retention_s) {
  const auto text = [](const std::string& s) { return s.empty() ? json(nullptr) : json(s); };
  return {{"finish_reason", text(r.finish_reason)},
          {"finished_by", text(r.finished_by)},
          {"archived_at", Num(r.archived_at)},
          {"archived_by", text(r.archived_by)},
          {"deleted_at", Num(r.deleted_at)},
          {"deleted_by", text(r.deleted_by)},
          {"purge_after", r.deleted_at ? Num(*r.deleted_at + retention_s) : json(nullptr)},
          {"metadata_updated_at", Num(r.metadata_updated_at)},
          {"metadata_updated_by", text(r.metadata_updated_by)},
          {"last_ingest_at", Num(r.last_ingest_at)}};
}

json NoteJson(const NoteRecord& n) {
  return {{"id", n.id},
          {"run_id", n.run_id},
          {"t_from_s", Num(n.t_from_s)},
          {"t_to_s", Num(n.t_to_s)},
          {"text", n.text},
          {"author", n.author},
          {"created_at", Num(n.created_at)}};
}

}  // namespace api_detail

template <typename Op>
void Api::Impl::RunAction(const Request& req, const PathParams& p, Reply reply, std::string action,
                          Op op) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  const std::int64_t run_id = *id;
  RunChange change;
  change.by = Actor(req);
  // Audited (audit_log) in the same write: before and after, the run's
  // status, metadata and lifecycle, as the answer shows them.
  const auto state = [retention = RetentionSeconds()](const RunInfo& r) {
    return json{{"status", std::string(RunStatusName(r.status))},
                {"metadata", ParseOrEmpty(r.metadata_json)},
                {"lifecycle", LifecycleJson(r, retention)}};
  };
  SubmitAudited<RunInfo>(
      reply, req, std::move(action), std::string("run:") + std::to_string(run_id),
      [run_id, change, state, op = std::move(op)](Store& s,
                                                  AuditChange& audit) -> core::Result<RunInfo> {
        auto before = s.reader().GetRun(run_id);
        if (!before) return before.error();
        if (Status st = op(s, run_id, change); !st) return st.error();
        auto after = s.reader().GetRun(run_id);
        if (!after) return after.error();
        audit.before = state(*before);
        audit.after = state(*after);
        return after;
      },
      [state](core::Result<RunInfo> run, const Reply& r) {
        if (!run) return r(Response::FromError(run.error()));
        json out = state(*run);
        out["id"] = run->id;
        r(Response::Json(200, out));
      });
}

// PATCH /api/v1/runs/{id}: {"metadata": object} replaces the run's metadata.
void Api::Impl::PatchRun(Request& req, const PathParams& p, Reply reply) {
  auto body = ParseBodyFields(req.body, {"metadata"});
  if (!body) return reply(Response::FromError(body.error()));
  if (!body->contains("metadata")) {
    return reply(
        BadRequest(core::ErrorCode::kInvalidArgument, "nothing to change; valid fields: metadata"));
  }
  auto metadata = MetadataField((*body)["metadata"]);
  if (!metadata) return reply(Response::FromError(metadata.error()));
  RunAction(req, p, std::move(reply), "run.patch",
            [text = std::move(metadata).value()](Store& s, std::int64_t id, const RunChange& c) {
              return s.UpdateRunMetadata(id, text, c);
            });
}

void Api::Impl::ArchiveRun(Request& req, const PathParams& p, Reply reply) {
  RunAction(req, p, std::move(reply), "run.archive",
            [](Store& s, std::int64_t id, const RunChange& c) { return s.ArchiveRun(id, c); });
}

void Api::Impl::DeleteRun(Request& req, const PathParams& p, Reply reply) {
  RunAction(req, p, std::move(reply), "run.delete",
            [](Store& s, std::int64_t id, const RunChange& c) { return s.DeleteRun(id, c); });
}

void Api::Impl::RestoreRun(Request& req, const PathParams& p, Reply reply) {
  RunAction(req, p, std::move(reply), "run.restore",
            [](Store& s, std::int64_t id, const RunChange& c) { return s.RestoreRun(id, c); });
}

// POST /api/v1/runs/{id}/notes: {"t_from_s": Unix s, "t_to_s"?: Unix s ≥
// t_from_s (a range; absent or null: an instant), "text": ≤ kMaxNoteBytes,
// "author"?: ≤ kMaxAuthorBytes (default: the actor)}.
void Api::Impl::PostNote(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  auto body = ParseBodyFields(req.body, {"t_from_s", "t_to_s", "text", "author"});
  if (!body) return reply(Response::FromError(body.error()));
  const json& b = *body;
  NoteSpec note;
  note.run_id = *id;
  if (!b.contains("t_from_s") || !b["t_from_s"].is_number()) {
    return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                            "t_from_s: expected a sample time (Unix seconds)"));
  }
  note.t_from_s = b["t_from_s"].get<double>();
  if (b.contains("t_to_s") && !b["t_to_s"].is_null()) {
    if (!b["t_to_s"].is_number()) {
      return reply(BadRequest(core::ErrorCode::kInvalidArgument,
                              "t_to_s: expected a sample time (Unix seconds) or null"));
    }
    note.t_to_s = b["t_to_s"].get<double>();
  }
  auto text = TextField(b, "text", kMaxNoteBytes, false, true);
  if (!text) return reply(Response::FromError(text.error()));
  note.text = std::move(text).value();
  if (b.contains("author")) {
    auto author = TextField(b, "author", kMaxAuthorBytes, false);
    if (!author) return reply(Response::FromError(author.error()));
    note.author = std::move(author).value();
  } else {
    note.author = Actor(req);
  }
  const std::string target = "run:" + std::to_string(note.run_id);
  SubmitAudited<NoteRecord>(
      reply, req, "note.create", target,
      [note = std::move(note)](Store& s, AuditChange& audit) -> core::Result<NoteRecord> {
        auto n = s.AddNote(note);
        if (n) audit.after = NoteJson(*n);
        return n;
      },
      [](core::Result<NoteRecord> n, const Reply& r) {
        if (!n) return r(Response::FromError(n.error()));
        r(Response::Json(201, NoteJson(*n)));
      });
}

void Api::Impl::ListNotes(Request&, const PathParams& p, Reply reply) {
  auto id = Id(p, "id");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such run"));
  const std::int64_t run_id = *id;
  auto notes = readers.With([&](StoreReader& r) { return r.ListNotes(run_id); });
  if (!notes) return reply(Response::FromError(notes.error()));
  json list = json::array();
  for (const NoteRecord& n : *notes) list.push_back(NoteJson(n));
  reply(Response::Json(200, {{"run", run_id}, {"notes", std::move(list)}}));
}

void Api::Impl::DeleteNote(Request& req, const PathParams& p, Reply reply) {
  auto id = Id(p, "nid");
  if (!id) return reply(Response::Error(core::ErrorCode::kNotFound, "no such note"));
  const std::int64_t note_id = *id;
  SubmitAudited<NoteRecord>(
      reply, req, "note.delete", "note:" + std::to_string(note_id),
      [note_id](Store& s, AuditChange& audit) -> core::Result<NoteRecord> {
        auto n = s.DeleteNote(note_id);
        if (n) {
          audit.target = "run:" + std::to_string(n->run_id);
          audit.before = NoteJson(*n);
        }
        return n;
      },
      [](core::Result<NoteRecord> n, const Reply& r) {
        if (!n) return r(Response::FromError(n.error()));
        r(Response::Json(200, {{"deleted", NoteJson(*n)}}));
      });
}

}  // namespace servodrift::server
