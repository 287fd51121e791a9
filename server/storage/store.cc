#include "storage/store.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/rand.h>

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstring>
#include <functional>
#include <nlohmann/json.hpp>
#include <numbers>
#include <string>
#include <utility>

#include "storage/migrations.h"
#include "store_sql.h"

namespace servodrift::server {
namespace {

// --- blocks --------------------------------------------------------------------

// One stored sample: key in microseconds and the two angles.
struct Rec {
  std::int64_t t_us;
  double x;
  double y;
};
constexpr std::size_t kRecBytes = 24;

// Summary columns of a block row.
struct Summary {
  std::int64_t count = 0;
  double x_min = 0, x_max = 0, x_mean = 0, y_min = 0, y_max = 0, y_mean = 0;
  std::int64_t x_min_us = 0, x_max_us = 0, y_min_us = 0, y_max_us = 0;
};

Summary Summarize(std::span<const Rec> recs) {
  Summary s;
  s.count = static_cast<std::int64_t>(recs.size());
  s.x_min = s.x_max = recs.front().x;
  s.y_min = s.y_max = recs.front().y;
  s.x_min_us = s.x_max_us = s.y_min_us = s.y_max_us = recs.front().t_us;
  double sx = 0, sy = 0;
  for (const Rec& r : recs) {
    sx += r.x;
    sy += r.y;
    if (r.x < s.x_min) s.x_min = r.x, s.x_min_us = r.t_us;
    if (r.x > s.x_max) s.x_max = r.x, s.x_max_us = r.t_us;
    if (r.y < s.y_min) s.y_min = r.y, s.y_min_us = r.t_us;
    if (r.y > s.y_max) s.y_max = r.y, s.y_max_us = r.t_us;
  }
  s.x_mean = sx / static_cast<double>(recs.size());
  s.y_mean = sy / static_cast<double>(recs.size());
  return s;
}

template <typename T>
T ToLittle(T v) {
  if constexpr (std::endian::native == std::endian::little) {
    return v;
  } else {
    auto bytes = std::bit_cast<std::array<std::byte, sizeof(T)>>(v);
    std::reverse(bytes.begin(), bytes.end());
    return std::bit_cast<T>(bytes);
  }
}

void Encode(std::span<const Rec> recs, std::vector<std::byte>& out) {
  out.resize(recs.size() * kRecBytes);
  std::byte* p = out.data();
  for (const Rec& r : recs) {
    const std::int64_t t = ToLittle(r.t_us);
    const double x = ToLittle(r.x), y = ToLittle(r.y);
    std::memcpy(p, &t, 8);
    std::memcpy(p + 8, &x, 8);
    std::memcpy(p + 16, &y, 8);
    p += kRecBytes;
  }
}

core::Result<bool> Decode(std::span<const std::byte> blob, std::int64_t expected_count,
                          std::vector<Rec>& out) {
  if (blob.size() % kRecBytes != 0 ||
      (expected_count >= 0 &&
       blob.size() / kRecBytes != static_cast<std::size_t>(expected_count))) {
    return core::Error{core::ErrorCode::kCorruptBlock,
                       "sample block of " + std::to_string(blob.size()) + " bytes does not hold " +
                           std::to_string(expected_count) + " samples"};
  }
  const std::size_t n = blob.size() / kRecBytes;
  out.resize(n);
  const std::byte* p = blob.data();
  for (std::size_t i = 0; i < n; ++i, p += kRecBytes) {
    std::int64_t t;
    double x, y;
    std::memcpy(&t, p, 8);
    std::memcpy(&x, p + 8, 8);
    std::memcpy(&y, p + 16, 8);
    out[i] = Rec{ToLittle(t), ToLittle(x), ToLittle(y)};
  }
  return true;
}

double UsToSeconds(std::int64_t t_us) { return static_cast<double>(t_us) / 1e6; }

constexpr std::int64_t kMinKey = std::numeric_limits<std::int64_t>::min();
constexpr std::int64_t kMaxKey = std::numeric_limits<std::int64_t>::max();

// Range bounds on keys; infinities (and out-of-range values) saturate.
std::int64_t BoundKey(double t_s) {
  if (std::isnan(t_s)) return kMinKey;
  if (t_s <= -9.2e12) return kMinKey;
  if (t_s >= 9.2e12) return kMaxKey;
  return TimeKeyUs(t_s);
}

core::Error NotFound(std::string what) {
  return core::Error{core::ErrorCode::kNotFound, std::move(what)};
}

}  // namespace

// --- write scope ----------------------------------------------------------------

core::Result<WriteScope> WriteScope::Open(Database& db, std::function<void()> on_undo) {
  WriteScope scope(&db);
  scope.on_undo_ = std::move(on_undo);
  if (db.InTransaction()) {
    if (auto s = db.Exec("SAVEPOINT servodrift_write"); !s.ok()) return s.error();
    scope.savepoint_ = true;
  } else {
    auto tx = db.Begin();
    if (!tx.ok()) return tx.error();
    scope.tx_.emplace(std::move(tx).value());
  }
  return scope;
}

WriteScope::WriteScope(WriteScope&& o) noexcept
    : db_(std::exchange(o.db_, nullptr)),
      savepoint_(o.savepoint_),
      tx_(std::move(o.tx_)),
      on_undo_(std::move(o.on_undo_)) {
  o.tx_.reset();
}

WriteScope::~WriteScope() {
  if (db_ == nullptr) return;
  if (savepoint_ && db_->InTransaction()) {
    (void)db_->Exec("ROLLBACK TO servodrift_write; RELEASE servodrift_write");
  }
  tx_.reset();  // rolls back its own transaction
  if (on_undo_) on_undo_();
}

Status WriteScope::Commit() {
  Database* db = std::exchange(db_, nullptr);
  if (db == nullptr)
    return core::Error{core::ErrorCode::kInvalidArgument, "the write scope is closed"};
  if (!savepoint_) {
    Status s = tx_->Commit();  // a failed COMMIT is rolled back
    if (!s.ok() && on_undo_) on_undo_();
    return s;
  }
  Status s = db->Exec("RELEASE servodrift_write");
  if (!s.ok()) {
    if (db->InTransaction()) {
      (void)db->Exec("ROLLBACK TO servodrift_write; RELEASE servodrift_write");
    }
    if (on_undo_) on_undo_();
  }
  return s;
}

// --- JSON of the plan -----------------------------------------------------------

std::string PlanJson(const TestPlan& p) {
  nlohmann::json j = {{"warmup_h", p.warmup_h},
                      {"fit_h", p.fit_h},
                      {"eval_h", p.eval_h},
                      {"min_coverage", p.min_coverage},
                      {"rolling", p.rolling}};
  if (p.warmup_auto) {
    j["warmup_h"] = "auto";
    j["warmup_max_h"] = p.warmup_max_h;
  }
  return j.dump();
}

TestPlan ParsePlan(std::string_view text) {
  TestPlan p;
  const auto j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object()) return p;
  auto get = [&](const char* key, double& out) {
    if (auto it = j.find(key); it != j.end() && it->is_number()) out = it->get<double>();
  };
  get("warmup_h", p.warmup_h);
  if (auto it = j.find("warmup_h"); it != j.end() && *it == "auto") {
    p.warmup_auto = true;
    p.warmup_h = 0;
    get("warmup_max_h", p.warmup_max_h);
  }
  get("fit_h", p.fit_h);
  get("eval_h", p.eval_h);
  get("min_coverage", p.min_coverage);
  if (auto it = j.find("rolling"); it != j.end() && it->is_boolean()) p.rolling = it->get<bool>();
  return p;
}

// --- tokens ------------------------------------------------------------------------

core::Result<std::string> GenerateToken() {
  unsigned char bytes[32];
  if (RAND_bytes(bytes, sizeof bytes) != 1) {
    return core::Error{core::ErrorCode::kRandomFailed, "RAND_bytes failed"};
  }
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  out.reserve(64);
  for (unsigned char b : bytes) {
    out += kHex[b >> 4];
    out += kHex[b & 15];
  }
  OPENSSL_cleanse(bytes, sizeof bytes);
  return out;
}

std::string HashToken(std::string_view token) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_Digest(token.data(), token.size(), md, &len, EVP_sha256(), nullptr);
  return std::string(reinterpret_cast<const char*>(md), len);
}

bool TokenMatches(std::string_view presented, std::string_view stored_hash) {
  const std::string h = HashToken(presented);
  if (stored_hash.size() != h.size()) return false;
  return CRYPTO_memcmp(h.data(), stored_hash.data(), h.size()) == 0;
}

// --- samples -----------------------------------------------------------------------

std::int64_t TimeKeyUs(double t_s) { return std::llround(t_s * 1e6); }

namespace {

// Longest table name, gyro serial or model (bytes).
constexpr std::size_t kMaxNameBytes = 128;

// Why `name` cannot be a table name, gyro serial or model (`what` names it in
// the message), or nullopt: 1..kMaxNameBytes bytes of UTF-8 without control
// characters (C0, DEL, C1), so that names that display alike are alike.
std::optional<std::string> ValidateName(std::string_view what, std::string_view name) {
  if (name.empty()) return std::string(what) + " is empty";
  if (name.size() > kMaxNameBytes) {
    return std::string(what) + " is longer than " + std::to_string(kMaxNameBytes) + " bytes";
  }
  // UTF-8, without C0/C1 control characters or DEL: names that display
  // alike must be alike.
  for (std::size_t i = 0; i < name.size();) {
    const auto c = static_cast<unsigned char>(name[i]);
    std::size_t len = 0;
    std::uint32_t cp = 0;
    if (c < 0x80) {
      len = 1;
      cp = c;
    } else if ((c & 0xE0) == 0xC0) {
      len = 2;
      cp = c & 0x1F;
    } else if ((c & 0xF0) == 0xE0) {
      len = 3;
      cp = c & 0x0F;
    } else if ((c & 0xF8) == 0xF0) {
      len = 4;
      cp = c & 0x07;
    }
    bool valid = len > 0 && i + len <= name.size();
    for (std::size_t k = 1; valid && k < len; ++k) {
      const auto cc = static_cast<unsigned char>(name[i + k]);
      valid = (cc & 0xC0) == 0x80;
      cp = (cp << 6) | (cc & 0x3F);
    }
    // Overlong forms, surrogates and values past U+10FFFF are not UTF-8.
    static constexpr std::uint32_t kMinOfLength[] = {0, 0, 0x80, 0x800, 0x10000};
    if (valid && (cp < kMinOfLength[len] || (cp >= 0xD800 && cp <= 0xDFFF) || cp > 0x10FFFF)) {
      valid = false;
    }
    if (!valid) return std::string(what) + " is not valid UTF-8";
    if (cp < 0x20 || cp == 0x7F || (cp >= 0x80 && cp <= 0x9F)) {
      return std::string(what) + " contains a control character (code " + std::to_string(cp) + ")";
    }
    i += len;
  }
  return std::nullopt;
}

// Largest metadata object of a run (bytes of its JSON text) and deepest
// nesting: metadata is the operator's notes (operator, rig, firmware…), not
// a place for data.
constexpr std::size_t kMaxMetadataBytes = 16 * 1024;
constexpr int kMaxMetadataDepth = 8;

// Why `metadata_json` cannot be a run's metadata, or nullopt: a JSON object
// of at most kMaxMetadataBytes whose keys, at every depth, are names in the
// sense of ValidateName ("metadata key '…'" in the message).
std::optional<std::string> ValidateMetadata(std::string_view metadata_json) {
  if (metadata_json.empty()) return std::nullopt;  // stored as {}
  if (metadata_json.size() > kMaxMetadataBytes) {
    return "metadata is longer than " + std::to_string(kMaxMetadataBytes) + " bytes";
  }
  const auto j = nlohmann::json::parse(metadata_json, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) return std::string("metadata is not a JSON object");
  std::optional<std::string> bad;
  const std::function<void(const nlohmann::json&, int)> walk = [&](const nlohmann::json& v,
                                                                   int depth) {
    if (bad) return;
    if (v.is_structured() && depth > kMaxMetadataDepth) {
      bad = "metadata is nested deeper than " + std::to_string(kMaxMetadataDepth) + " levels";
      return;
    }
    if (v.is_object()) {
      for (const auto& [k, child] : v.items()) {
        if (auto why = ValidateName("metadata key", k)) {
          bad = *why;
          return;
        }
        walk(child, depth + 1);
      }
    } else if (v.is_array()) {
      for (const auto& child : v) walk(child, depth + 1);
    }
  };
  walk(j, 1);
  return bad;
}

}  // namespace

std::optional<std::string> ValidateSample(double t_s, double theta_x_deg, double theta_y_deg,
                                          double now_s) {
  if (!std::isfinite(t_s) || !std::isfinite(theta_x_deg) || !std::isfinite(theta_y_deg)) {
    return "non-finite value";
  }
  if (std::abs(theta_x_deg) > 90) return "|theta_x| > 90 deg";
  if (std::abs(theta_y_deg) > 90) return "|theta_y| > 90 deg";
  if (t_s < 946684800.0) return "t before 2000-01-01";
  if (t_s > now_s + 86400.0) return "t more than one day in the future";
  return std::nullopt;
}

double NowUnixSeconds() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string_view RunStatusName(RunStatus s) {
  switch (s) {
    case RunStatus::kActive:
      return "active";
    case RunStatus::kFinished:
      return "finished";
    case RunStatus::kAborted:
      return "aborted";
  }
  return "active";
}

std::optional<RunStatus> ParseRunStatus(std::string_view name) {
  if (name == "active") return RunStatus::kActive;
  if (name == "finished") return RunStatus::kFinished;
  if (name == "aborted") return RunStatus::kAborted;
  return std::nullopt;
}

std::string_view JobStateName(JobState s) {
  switch (s) {
    case JobState::kQueued:
      return "queued";
    case JobState::kRunning:
      return "running";
    case JobState::kDone:
      return "done";
    case JobState::kFailed:
      return "failed";
  }
  return "queued";
}

namespace {
JobState ParseJobState(std::string_view s) {
  if (s == "running") return JobState::kRunning;
  if (s == "done") return JobState::kDone;
  if (s == "failed") return JobState::kFailed;
  return JobState::kQueued;
}
}  // namespace

std::string_view RunStage(const RunInfo& run) {
  if (!run.first_t || !run.last_t) return "waiting";
  const double span_h = (*run.last_t - *run.first_t) / 3600.0;
  const double warmup_h = run.plan.latest_warmup_h();
  if (span_h < warmup_h) return "warmup";
  if (span_h < warmup_h + run.plan.fit_h) return "fit";
  if (span_h < warmup_h + run.plan.fit_h + run.plan.eval_h) return "eval";
  return "complete";
}

// ===================================================================================
// StoreReader

struct StoreReader::Block {
  std::int64_t start_us = 0, end_us = 0;
  Summary s;
};

StoreReader::StoreReader(Database* db) : db_(db) {}
StoreReader::~StoreReader() = default;

core::Result<std::unique_ptr<StoreReader>> StoreReader::Open(const std::string& path,
                                                             int busy_timeout_ms) {
  DatabaseOptions o;
  o.create = false;
  o.wal = false;  // the writer set WAL; it is persistent
  o.query_only = true;
  o.busy_timeout_ms = busy_timeout_ms;
  auto db = Database::Open(path, o);
  if (!db.ok()) return db.error();
  auto owned = std::make_unique<Database>(std::move(db).value());
  auto version = CurrentSchemaVersion(*owned);
  if (!version.ok()) return version.error();
  if (*version < LatestSchemaVersion()) {
    return core::Error{core::ErrorCode::kSchemaTooOld,
                       path + " is at schema version " + std::to_string(*version) + ", expected " +
                           std::to_string(LatestSchemaVersion())};
  }
  auto reader = std::make_unique<StoreReader>(owned.get());
  reader->owned_ = std::move(owned);
  return reader;
}

core::Result<int> StoreReader::SchemaVersion() { return CurrentSchemaVersion(*db_); }

namespace {
// A row of SELECT id, name, latitude_deg, created_at, angle_unit.
TableInfo ReadTableRow(const Statement& st) {
  TableInfo t{st.ColumnInt64(0), std::string(st.ColumnText(1)), st.ColumnDouble(2),
              st.ColumnDouble(3)};
  if (auto unit = ParseAngleUnit(st.ColumnText(4))) t.angle_unit = *unit;
  return t;
}
}  // namespace

core::Result<std::vector<TableInfo>> StoreReader::ListTables() {
  SD_TRY_STMT(st, *db_,
              "SELECT id, name, latitude_deg, created_at, angle_unit FROM servo_tables "
              "ORDER BY name");
  std::vector<TableInfo> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    out.push_back(ReadTableRow(*st));
  }
  return out;
}

core::Result<TableInfo> StoreReader::GetTable(std::string_view name) {
  SD_TRY_STMT(st, *db_,
              "SELECT id, name, latitude_deg, created_at, angle_unit FROM servo_tables "
              "WHERE name = ?1");
  st->Bind(1, name);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no servo table named '" + std::string(name) + "'");
  return ReadTableRow(*st);
}

core::Result<GyroInfo> StoreReader::GetGyro(std::string_view serial) {
  SD_TRY_STMT(st, *db_, "SELECT id, serial, model FROM gyros WHERE serial = ?1");
  st->Bind(1, serial);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no gyro with serial '" + std::string(serial) + "'");
  return GyroInfo{st->ColumnInt64(0), std::string(st->ColumnText(1)),
                  std::string(st->ColumnText(2))};
}

namespace {
constexpr const char* kRunColumns =
    "SELECT r.id, r.gyro_id, g.serial, g.model, r.table_id, t.name, t.latitude_deg, "
    "r.plan_json, r.limits_json, r.metadata_json, r.status, r.created_at, r.finished_at, "
    "r.sample_count, r.first_t_us, r.last_t_us, r.angle_unit, r.finish_reason, r.finished_by, "
    "r.archived_at, r.archived_by, r.deleted_at, r.deleted_by, r.metadata_updated_at, "
    "r.metadata_updated_by, r.last_ingest_at "
    "FROM runs r JOIN gyros g ON g.id = r.gyro_id JOIN servo_tables t ON t.id = r.table_id ";

// A reports row read from columns id, since, until, created_at, kind, run_id.
ReportRecord ReadReportRow(const Statement& st) {
  ReportRecord r;
  r.id = st.ColumnInt64(0);
  r.since = st.ColumnDouble(1);
  r.until = st.ColumnDouble(2);
  r.created_at = st.ColumnDouble(3);
  r.kind = st.ColumnText(4);
  if (!st.ColumnIsNull(5)) r.run_id = st.ColumnInt64(5);
  return r;
}

FitRecord ReadFitRow(const Statement& st) {
  FitRecord f;
  f.id = st.ColumnInt64(0);
  f.run_id = st.ColumnInt64(1);
  f.method = st.ColumnText(2);
  f.trigger = st.ColumnText(3);
  f.fit_from = st.ColumnDouble(4);
  f.fit_to = st.ColumnDouble(5);
  f.eval_from = st.ColumnDouble(6);
  f.eval_to = st.ColumnDouble(7);
  f.result_json = st.ColumnText(8);
  f.created_at = st.ColumnDouble(9);
  f.stale = st.ColumnInt64(10) != 0;
  if (!st.ColumnIsNull(11)) f.window_key = std::string(st.ColumnText(11));
  f.status = st.ColumnText(12);
  f.current = st.ColumnInt64(13) != 0;
  return f;
}
constexpr const char* kFitColumns =
    "SELECT id, run_id, method, trigger, fit_from, fit_to, eval_from, eval_to, result_json, "
    "created_at, stale, window_key, status, current FROM fits ";
}  // namespace

core::Result<RunInfo> StoreReader::ReadRunRow(Statement& st) {
  RunInfo r;
  r.id = st.ColumnInt64(0);
  r.gyro_id = st.ColumnInt64(1);
  r.gyro_serial = st.ColumnText(2);
  r.gyro_model = st.ColumnText(3);
  r.table_id = st.ColumnInt64(4);
  r.table_name = st.ColumnText(5);
  r.latitude_deg = st.ColumnDouble(6);
  r.plan_json = st.ColumnText(7);
  r.plan = ParsePlan(r.plan_json);
  r.limits_json = st.ColumnText(8);
  r.metadata_json = st.ColumnText(9);
  r.status = ParseRunStatus(st.ColumnText(10)).value_or(RunStatus::kActive);
  r.created_at = st.ColumnDouble(11);
  if (!st.ColumnIsNull(12)) r.finished_at = st.ColumnDouble(12);
  r.samples = st.ColumnInt64(13);
  if (!st.ColumnIsNull(14)) r.first_t = UsToSeconds(st.ColumnInt64(14));
  if (!st.ColumnIsNull(15)) r.last_t = UsToSeconds(st.ColumnInt64(15));
  if (auto unit = ParseAngleUnit(st.ColumnText(16))) r.angle_unit = *unit;
  const auto opt_double = [&st](int col) {
    return st.ColumnIsNull(col) ? std::optional<double>() : std::optional(st.ColumnDouble(col));
  };
  r.finish_reason = st.ColumnText(17);
  r.finished_by = st.ColumnText(18);
  r.archived_at = opt_double(19);
  r.archived_by = st.ColumnText(20);
  r.deleted_at = opt_double(21);
  r.deleted_by = st.ColumnText(22);
  r.metadata_updated_at = opt_double(23);
  r.metadata_updated_by = st.ColumnText(24);
  r.last_ingest_at = opt_double(25);

  // Coverage from the typical spacing of the newest blocks.
  if (r.samples >= 2 && r.first_t && r.last_t && *r.last_t > *r.first_t) {
    auto dt = TypicalInterval(r.id);
    if (!dt.ok()) return dt.error();
    if (*dt > 0) {
      const double span = *r.last_t - *r.first_t;
      r.coverage = std::clamp(static_cast<double>(r.samples) * *dt / (span + *dt), 0.0, 1.0);
      r.sample_interval_s = *dt;
    }
  }
  {
    static const std::string kLatestFitSql =
        std::string(kFitColumns) + "WHERE run_id = ?1 ORDER BY id DESC LIMIT 1";
    SD_TRY_STMT(ft, *db_, kLatestFitSql);
    ft->Bind(1, r.id);
    auto row = ft->Step();
    if (!row.ok()) return row.error();
    if (*row) r.latest_fit = ReadFitRow(*ft);
  }
  return r;
}

// The median mean spacing of the newest 16 blocks holding ≥ 2 samples.
core::Result<double> StoreReader::TypicalInterval(std::int64_t run_id) {
  SD_TRY_STMT(bl, *db_,
              "SELECT block_start_us, block_end_us, count FROM sample_blocks "
              "WHERE run_id = ?1 ORDER BY block_start_us DESC LIMIT 16");
  bl->Bind(1, run_id);
  std::vector<double> spacing;
  for (;;) {
    auto row = bl->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    const std::int64_t n = bl->ColumnInt64(2);
    if (n >= 2) {
      spacing.push_back(static_cast<double>(bl->ColumnInt64(1) - bl->ColumnInt64(0)) / 1e6 /
                        static_cast<double>(n - 1));
    }
  }
  if (spacing.empty()) return 0.0;
  std::nth_element(spacing.begin(), spacing.begin() + spacing.size() / 2, spacing.end());
  return spacing[spacing.size() / 2];
}

core::Result<RunInfo> StoreReader::GetRun(std::int64_t run_id) {
  static const std::string kRunByIdSql = std::string(kRunColumns) + "WHERE r.id = ?1";
  SD_TRY_STMT(st, *db_, kRunByIdSql);
  st->Bind(1, run_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no run " + std::to_string(run_id));
  return ReadRunRow(*st);
}

core::Result<RunPage> StoreReader::ListRuns(const RunFilter& filter) {
  const int limit = std::clamp(filter.limit, 1, 1000);
  static const std::string kListRunsSql =
      std::string(kRunColumns) +
      "WHERE (?1 IS NULL OR g.serial = ?1 COLLATE NOCASE) "
      "AND (?2 IS NULL OR t.name = ?2 COLLATE NOCASE) "
      "AND (?3 IS NULL OR r.status = ?3) AND (?4 IS NULL OR r.id < ?4) "
      "AND (?6 IS NULL OR (SELECT json_extract(f.result_json, '$.verdict.result') FROM fits f "
      "WHERE f.run_id = r.id ORDER BY f.id DESC LIMIT 1) = ?6 COLLATE NOCASE) "
      "AND (?7 IS NULL OR g.serial LIKE ?7 ESCAPE '\\' OR g.model LIKE ?7 ESCAPE '\\' "
      "OR t.name LIKE ?7 ESCAPE '\\') "
      "AND (?8 IS NULL OR r.created_at >= ?8) AND (?9 IS NULL OR r.created_at < ?9) "
      "AND (?10 OR r.archived_at IS NULL) AND (?11 OR r.deleted_at IS NULL) "
      "ORDER BY r.id DESC LIMIT ?5";
  SD_TRY_STMT(st, *db_, kListRunsSql);
  st->Bind(1, filter.gyro_serial).Bind(2, filter.table_name);
  if (filter.status) {
    st->Bind(3, RunStatusName(*filter.status));
  }
  st->Bind(4, filter.cursor).Bind(5, limit + 1).Bind(6, filter.verdict);
  if (filter.search) {
    // LIKE pattern: the text's own %, _ and \ escaped, so it matches literally.
    std::string pattern = "%";
    for (const char ch : *filter.search) {
      if (ch == '%' || ch == '_' || ch == '\\') pattern += '\\';
      pattern += ch;
    }
    pattern += '%';
    st->Bind(7, pattern);
  }
  st->Bind(8, filter.created_since).Bind(9, filter.created_until);
  st->Bind(10, filter.include_archived ? 1 : 0).Bind(11, filter.include_deleted ? 1 : 0);
  RunPage page;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    if (static_cast<int>(page.runs.size()) == limit) {
      page.next_cursor = page.runs.back().id;
      break;
    }
    auto run = ReadRunRow(*st);
    if (!run.ok()) return run.error();
    page.runs.push_back(std::move(run).value());
  }
  return page;
}

core::Result<std::int64_t> StoreReader::ActiveRunForTable(std::string_view table_name,
                                                          std::string_view gyro_serial) {
  SD_TRY_STMT(st, *db_,
              "SELECT r.id FROM runs r JOIN servo_tables t ON t.id = r.table_id "
              "JOIN gyros g ON g.id = r.gyro_id "
              "WHERE t.name = ?1 AND g.serial = ?2 AND r.status = 'active' "
              "ORDER BY r.id DESC LIMIT 1");
  st->Bind(1, table_name).Bind(2, gyro_serial);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) {
    return NotFound("no active run of gyro '" + std::string(gyro_serial) + "' on table '" +
                    std::string(table_name) + "'");
  }
  return st->ColumnInt64(0);
}

namespace {
core::Result<bool> CheckHash(Statement& st, std::string_view token) {
  auto row = st.Step();
  if (!row.ok()) return row.error();
  static const std::string kDummy(32, '\0');
  // Same work whether or not the row exists.
  if (!*row) {
    (void)TokenMatches(token, kDummy);
    return false;
  }
  const auto blob = st.ColumnBlob(0);
  return TokenMatches(token,
                      std::string_view(reinterpret_cast<const char*>(blob.data()), blob.size()));
}
}  // namespace

core::Result<bool> StoreReader::CheckRunToken(std::int64_t run_id, std::string_view token) {
  SD_TRY_STMT(st, *db_, "SELECT token_hash FROM runs WHERE id = ?1");
  st->Bind(1, run_id);
  return CheckHash(*st, token);
}

core::Result<bool> StoreReader::CheckTableToken(std::string_view table_name,
                                                std::string_view token) {
  SD_TRY_STMT(st, *db_, "SELECT token_hash FROM servo_tables WHERE name = ?1");
  st->Bind(1, table_name);
  return CheckHash(*st, token);
}

core::Result<std::vector<std::string>> StoreReader::ListGyroSerials(std::size_t max) {
  SD_TRY_STMT(st, *db_, "SELECT serial FROM gyros ORDER BY serial LIMIT ?1");
  st->Bind(1, static_cast<std::int64_t>(std::min<std::size_t>(max, 1u << 30)));
  std::vector<std::string> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    out.emplace_back(st->ColumnText(0));
  }
  return out;
}

core::Result<std::pair<std::string, RunStatus>> StoreReader::GetRunTable(std::int64_t run_id) {
  SD_TRY_STMT(st, *db_,
              "SELECT t.name, r.status FROM runs r JOIN servo_tables t ON t.id = r.table_id "
              "WHERE r.id = ?1");
  st->Bind(1, run_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no run " + std::to_string(run_id));
  return std::pair<std::string, RunStatus>(
      std::string(st->ColumnText(0)),
      ParseRunStatus(st->ColumnText(1)).value_or(RunStatus::kActive));
}

core::Result<std::optional<IdempotentResponse>> StoreReader::GetIdempotentResponse(
    std::string_view route, std::string_view key, double not_before) {
  SD_TRY_STMT(st, *db_,
              "SELECT body_sha256, status, content_type, response, created_at "
              "FROM idempotency_keys WHERE route = ?1 AND key = ?2 AND created_at >= ?3");
  st->Bind(1, route).Bind(2, key).Bind(3, not_before);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return std::optional<IdempotentResponse>();
  IdempotentResponse r;
  r.route = route;
  r.key = key;
  const auto blob = st->ColumnBlob(0);
  r.body_sha256.assign(reinterpret_cast<const char*>(blob.data()), blob.size());
  r.status = static_cast<int>(st->ColumnInt64(1));
  r.content_type = st->ColumnText(2);
  r.response = st->ColumnText(3);
  r.created_at = st->ColumnDouble(4);
  return std::optional<IdempotentResponse>(std::move(r));
}

core::Result<bool> StoreReader::RunExists(std::int64_t run_id) {
  SD_TRY_STMT(st, *db_, "SELECT 1 FROM runs WHERE id = ?1");
  st->Bind(1, run_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  return *row;
}

core::Result<std::optional<double>> StoreReader::LastSampleTime(std::int64_t run_id) {
  SD_TRY_STMT(st, *db_, "SELECT last_t_us FROM runs WHERE id = ?1");
  st->Bind(1, run_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no run " + std::to_string(run_id));
  if (st->ColumnIsNull(0)) return std::optional<double>();
  return std::optional<double>(UsToSeconds(st->ColumnInt64(0)));
}

namespace {
// Blocks overlapping [from, to]: from the block containing `from` (the last one
// starting at or before it) onwards. Blocks never overlap, so this is exact.
constexpr const char* kBlocksInRange =
    "FROM sample_blocks WHERE run_id = ?1 AND block_start_us <= ?3 AND block_start_us >= "
    "(SELECT COALESCE(MAX(block_start_us), -9223372036854775807 - 1) FROM sample_blocks "
    "WHERE run_id = ?1 AND block_start_us <= ?2) AND block_end_us >= ?2 "
    "ORDER BY block_start_us";
}  // namespace

core::Result<std::int64_t> StoreReader::ReadSamples(
    std::int64_t run_id, const TimeRange& range,
    const std::function<bool(std::span<const Sample>)>& on_block) {
  auto exists = RunExists(run_id);
  if (!exists.ok()) return exists.error();
  if (!*exists) return NotFound("no run " + std::to_string(run_id));
  const std::int64_t from = BoundKey(range.from_s), to = BoundKey(range.to_s);
  if (from > to) return std::int64_t{0};
  SD_TRY_STMT(st, *db_, std::string("SELECT count, data ") + kBlocksInRange);
  st->Bind(1, run_id).Bind(2, from).Bind(3, to);
  std::vector<Rec> recs;
  std::vector<Sample> out;
  std::int64_t total = 0;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    SD_TRY(Decode(st->ColumnBlob(1), st->ColumnInt64(0), recs));
    out.clear();
    for (const Rec& r : recs) {
      if (r.t_us < from || r.t_us > to) continue;
      out.push_back(Sample{UsToSeconds(r.t_us), r.x, r.y});
    }
    if (out.empty()) continue;
    total += static_cast<std::int64_t>(out.size());
    if (!on_block(out)) break;
  }
  return total;
}

core::Result<core::Series> StoreReader::LoadSeries(std::int64_t run_id, const TimeRange& range) {
  // One reservation for the exact count (block counts; at most two edge
  // blocks decoded). Reserving per block would reallocate and copy the whole
  // series once per 1024 samples: quadratic, minutes for 3 days at 10 Hz.
  auto count = CountSamples(run_id, range);
  if (!count.ok()) return count.error();
  core::Series s;
  s.reserve(static_cast<std::size_t>(*count));
  auto n = ReadSamples(run_id, range, [&](std::span<const Sample> block) {
    for (const Sample& x : block) s.push_back(x.t_s, x.theta_x_deg, x.theta_y_deg);
    return true;
  });
  if (!n.ok()) return n.error();
  return s;
}

core::Result<std::int64_t> StoreReader::CountSamples(std::int64_t run_id, const TimeRange& range) {
  auto exists = RunExists(run_id);
  if (!exists.ok()) return exists.error();
  if (!*exists) return NotFound("no run " + std::to_string(run_id));
  const std::int64_t from = BoundKey(range.from_s), to = BoundKey(range.to_s);
  if (from > to) return std::int64_t{0};
  SD_TRY_STMT(st, *db_,
              std::string("SELECT block_start_us, block_end_us, count ") + kBlocksInRange);
  st->Bind(1, run_id).Bind(2, from).Bind(3, to);
  std::vector<std::int64_t> edges;  // start keys of blocks only partly inside
  std::int64_t n = 0;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    if (st->ColumnInt64(0) >= from && st->ColumnInt64(1) <= to) {
      n += st->ColumnInt64(2);
    } else {
      edges.push_back(st->ColumnInt64(0));
    }
  }
  SD_TRY_STMT(blob, *db_,
              "SELECT count, data FROM sample_blocks WHERE run_id = ?1 AND block_start_us = ?2");
  std::vector<Rec> recs;
  for (std::int64_t start : edges) {
    blob->Reset();
    blob->Bind(1, run_id).Bind(2, start);
    auto row = blob->Step();
    if (!row.ok()) return row.error();
    if (!*row) continue;
    SD_TRY(Decode(blob->ColumnBlob(1), blob->ColumnInt64(0), recs));
    n += std::count_if(recs.begin(), recs.end(),
                       [&](const Rec& r) { return r.t_us >= from && r.t_us <= to; });
  }
  return n;
}

core::Result<RunGaps> StoreReader::ListGaps(std::int64_t run_id, std::size_t max_gaps) {
  // One snapshot for the run row, the summaries and the decoded blocks.
  std::optional<Transaction> snapshot;
  if (!db_->InTransaction()) {
    auto tx = db_->Begin(/*immediate=*/false);
    if (!tx.ok()) return tx.error();
    snapshot.emplace(std::move(tx).value());
  }
  auto run = GetRun(run_id);
  if (!run.ok()) return run.error();
  RunGaps g;
  g.run_id = run_id;
  g.samples = run->samples;
  g.first_t = run->first_t;
  g.last_t = run->last_t;
  g.complete_through_t = run->last_t;
  g.interval_s = run->sample_interval_s;
  g.threshold_s = 1.5 * g.interval_s;
  if (g.threshold_s > 0) {
    const double threshold_us = g.threshold_s * 1e6;
    SD_TRY_STMT(st, *db_,
                "SELECT block_start_us, block_end_us, count FROM sample_blocks "
                "WHERE run_id = ?1 ORDER BY block_start_us");
    SD_TRY_STMT(blob, *db_,
                "SELECT count, data FROM sample_blocks WHERE run_id = ?1 AND block_start_us = ?2");
    st->Bind(1, run_id);
    std::vector<Rec> recs;
    std::optional<std::int64_t> prev_us;  // the newest key walked so far
    // False once a gap beyond max_gaps was met (the walk stops there).
    const auto add = [&](std::int64_t from_us, std::int64_t to_us) {
      if (g.gaps.size() >= max_gaps) {
        g.truncated = true;
        g.complete_through_t = UsToSeconds(from_us);
        return false;
      }
      g.gaps.push_back(Gap{UsToSeconds(from_us), UsToSeconds(to_us)});
      return true;
    };
    for (bool go = true; go;) {
      auto row = st->Step();
      if (!row.ok()) return row.error();
      if (!*row) break;
      const std::int64_t start = st->ColumnInt64(0), end = st->ColumnInt64(1);
      const std::int64_t n = st->ColumnInt64(2);
      if (prev_us && static_cast<double>(start - *prev_us) > threshold_us && !add(*prev_us, start))
        break;
      prev_us = end;
      // n unique integer keys over [start, end]: no spacing exceeds
      // (end − start) − (n − 2) µs.
      if (n < 2 || static_cast<double>((end - start) - (n - 2)) <= threshold_us) continue;
      blob->Reset();
      blob->Bind(1, run_id).Bind(2, start);
      auto b = blob->Step();
      if (!b.ok()) return b.error();
      if (!*b)
        return core::Error{core::ErrorCode::kCorruptBlock, "a block vanished within one snapshot"};
      SD_TRY(Decode(blob->ColumnBlob(1), blob->ColumnInt64(0), recs));
      for (std::size_t i = 1; i < recs.size(); ++i) {
        if (static_cast<double>(recs[i].t_us - recs[i - 1].t_us) > threshold_us &&
            !add(recs[i - 1].t_us, recs[i].t_us)) {
          go = false;
          break;
        }
      }
    }
  }
  if (snapshot) SD_TRY(snapshot->Commit());
  return g;
}

// --- campaigns ------------------------------------------------------------------------

core::Result<AcceptanceProfile> StoreReader::GetProfile(std::string_view model) {
  SD_TRY_STMT(st, *db_,
              "SELECT model, limits_json, updated_at FROM acceptance_profiles WHERE model = ?1");
  st->Bind(1, model);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no acceptance profile for model '" + std::string(model) + "'");
  return AcceptanceProfile{std::string(st->ColumnText(0)), std::string(st->ColumnText(1)),
                           st->ColumnDouble(2)};
}

core::Result<std::vector<AcceptanceProfile>> StoreReader::ListProfiles() {
  SD_TRY_STMT(st, *db_,
              "SELECT model, limits_json, updated_at FROM acceptance_profiles ORDER BY model");
  std::vector<AcceptanceProfile> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    out.push_back(AcceptanceProfile{std::string(st->ColumnText(0)), std::string(st->ColumnText(1)),
                                    st->ColumnDouble(2)});
  }
  return out;
}

core::Result<EffectiveLimits> StoreReader::EffectiveLimitsOf(const RunInfo& run) {
  const auto own = nlohmann::json::parse(run.limits_json, nullptr, /*allow_exceptions=*/false);
  // Only null and {} name no limit. Anything else — limits, or text that is
  // not a JSON object (corrupt) — is the run's own, passed on for the caller's
  // parse to accept or reject: a corrupt row never falls back to defaults.
  if (!own.is_null() && !(own.is_object() && own.empty())) {
    return EffectiveLimits{run.limits_json, "run"};
  }
  if (!run.gyro_model.empty()) {
    auto profile = GetProfile(run.gyro_model);
    if (profile.ok()) return EffectiveLimits{profile->limits_json, "profile"};
    if (profile.error().code != core::ErrorCode::kNotFound) return profile.error();
  }
  return EffectiveLimits{"{}", "default"};
}

core::Result<std::vector<WindowResult>> StoreReader::ListWindowResults(std::int64_t run_id) {
  SD_TRY_STMT(st, *db_,
              "SELECT id, window_key, status, stale, fit_from, fit_to, eval_to, created_at "
              "FROM fits WHERE run_id = ?1 AND current = 1 AND window_key IS NOT NULL "
              "ORDER BY fit_from, window_key");
  st->Bind(1, run_id);
  std::vector<WindowResult> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    WindowResult w;
    w.fit_id = st->ColumnInt64(0);
    w.window_key = st->ColumnText(1);
    w.status = st->ColumnText(2);
    w.stale = st->ColumnInt64(3) != 0;
    w.fit_from = st->ColumnDouble(4);
    w.fit_to = st->ColumnDouble(5);
    w.eval_to = st->ColumnDouble(6);
    w.created_at = st->ColumnDouble(7);
    out.push_back(std::move(w));
  }
  return out;
}

core::Result<std::vector<std::int64_t>> StoreReader::ListRunsToSchedule() {
  SD_TRY_STMT(st, *db_,
              "SELECT r.id FROM runs r WHERE r.deleted_at IS NULL AND (r.status = 'active' "
              "OR NOT EXISTS (SELECT 1 FROM fits f WHERE f.run_id = r.id AND "
              "f.window_key = 'campaign' AND f.current = 1) "
              "OR EXISTS (SELECT 1 FROM fits f WHERE f.run_id = r.id AND "
              "f.window_key IS NOT NULL AND f.current = 1 AND f.stale = 1)) ORDER BY r.id");
  std::vector<std::int64_t> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    out.push_back(st->ColumnInt64(0));
  }
  return out;
}

core::Result<std::int64_t> StoreReader::CountJobs(JobState state) {
  SD_TRY_STMT(st, *db_, "SELECT COUNT(*) FROM jobs WHERE state = ?1");
  st->Bind(1, JobStateName(state));
  auto row = st->Step();
  if (!row.ok()) return row.error();
  return st->ColumnInt64(0);
}

namespace {

// Min/max accumulator of one decimation bucket.
struct Bucket {
  std::int64_t count = 0;
  std::int64_t first_us = 0, last_us = 0;
  double x_min = 0, x_max = 0, y_min = 0, y_max = 0;
  std::int64_t x_min_us = 0, x_max_us = 0, y_min_us = 0, y_max_us = 0;

  void Add(const Summary& s, std::int64_t start_us, std::int64_t end_us) {
    if (count == 0) {
      first_us = start_us;
      x_min = s.x_min, x_max = s.x_max, y_min = s.y_min, y_max = s.y_max;
      x_min_us = s.x_min_us, x_max_us = s.x_max_us, y_min_us = s.y_min_us, y_max_us = s.y_max_us;
    } else {
      if (s.x_min < x_min) x_min = s.x_min, x_min_us = s.x_min_us;
      if (s.x_max > x_max) x_max = s.x_max, x_max_us = s.x_max_us;
      if (s.y_min < y_min) y_min = s.y_min, y_min_us = s.y_min_us;
      if (s.y_max > y_max) y_max = s.y_max, y_max_us = s.y_max_us;
    }
    last_us = end_us;
    count += s.count;
  }
  void Add(const Rec& r) {
    if (count == 0) {
      first_us = r.t_us;
      x_min = x_max = r.x;
      y_min = y_max = r.y;
      x_min_us = x_max_us = y_min_us = y_max_us = r.t_us;
    } else {
      if (r.x < x_min) x_min = r.x, x_min_us = r.t_us;
      if (r.x > x_max) x_max = r.x, x_max_us = r.t_us;
      if (r.y < y_min) y_min = r.y, y_min_us = r.t_us;
      if (r.y > y_max) y_max = r.y, y_max_us = r.t_us;
    }
    last_us = r.t_us;
    ++count;
  }
  void Emit(core::Series& out) {
    if (count == 0) return;
    if (count == 1) {
      out.push_back(UsToSeconds(first_us), x_min, y_min);
    } else {
      const bool x_min_first = x_min_us <= x_max_us;
      const bool y_min_first = y_min_us <= y_max_us;
      out.push_back(UsToSeconds(first_us), x_min_first ? x_min : x_max,
                    y_min_first ? y_min : y_max);
      out.push_back(UsToSeconds(last_us), x_min_first ? x_max : x_min, y_min_first ? y_max : y_min);
    }
    count = 0;
  }
};

}  // namespace

core::Result<DecimatedSeries> StoreReader::Decimated(std::int64_t run_id, const TimeRange& range,
                                                     int max_points) {
  max_points = std::max(max_points, 2);
  auto exists = RunExists(run_id);
  if (!exists.ok()) return exists.error();
  if (!*exists) return NotFound("no run " + std::to_string(run_id));
  DecimatedSeries out;
  const std::int64_t from = BoundKey(range.from_s), to = BoundKey(range.to_s);
  if (from > to) return out;

  // Pass 1: block summaries (no blob reads), exact count for whole blocks.
  std::vector<Block> blocks;
  {
    SD_TRY_STMT(st, *db_,
                std::string("SELECT block_start_us, block_end_us, count, x_min, x_max, y_min, "
                            "y_max, x_min_us, x_max_us, y_min_us, y_max_us ") +
                    kBlocksInRange);
    st->Bind(1, run_id).Bind(2, from).Bind(3, to);
    for (;;) {
      auto row = st->Step();
      if (!row.ok()) return row.error();
      if (!*row) break;
      Block b;
      b.start_us = st->ColumnInt64(0);
      b.end_us = st->ColumnInt64(1);
      b.s.count = st->ColumnInt64(2);
      b.s.x_min = st->ColumnDouble(3);
      b.s.x_max = st->ColumnDouble(4);
      b.s.y_min = st->ColumnDouble(5);
      b.s.y_max = st->ColumnDouble(6);
      b.s.x_min_us = st->ColumnInt64(7);
      b.s.x_max_us = st->ColumnInt64(8);
      b.s.y_min_us = st->ColumnInt64(9);
      b.s.y_max_us = st->ColumnInt64(10);
      blocks.push_back(b);
    }
  }
  if (blocks.empty()) return out;

  SD_TRY_STMT(blob, *db_,
              "SELECT count, data FROM sample_blocks WHERE run_id = ?1 AND block_start_us = ?2");
  auto load = [&](const Block& b, std::vector<Rec>& recs) -> Status {
    blob->Reset();
    blob->Bind(1, run_id).Bind(2, b.start_us);
    auto row = blob->Step();
    if (!row.ok()) return row.error();
    if (!*row)
      return core::Error{core::ErrorCode::kCorruptBlock, "block vanished during the query"};
    auto d = Decode(blob->ColumnBlob(1), blob->ColumnInt64(0), recs);
    if (!d.ok()) return d.error();
    return OkStatus();
  };
  auto inside = [&](const Block& b) { return b.start_us >= from && b.end_us <= to; };

  // Edge blocks only partly inside: decode them once (at most two).
  std::vector<std::vector<Rec>> edge(blocks.size());
  for (std::size_t i : {std::size_t{0}, blocks.size() - 1}) {
    if (!inside(blocks[i]) && edge[i].empty()) {
      SD_TRY(load(blocks[i], edge[i]));
      std::erase_if(edge[i], [&](const Rec& r) { return r.t_us < from || r.t_us > to; });
    }
  }
  std::int64_t n = 0;
  for (std::size_t i = 0; i < blocks.size(); ++i) {
    n += inside(blocks[i]) ? blocks[i].s.count : static_cast<std::int64_t>(edge[i].size());
  }
  out.source_count = n;
  if (n == 0) return out;

  core::Series& pts = out.points;
  std::vector<Rec> recs;
  if (n <= max_points) {
    pts.reserve(static_cast<std::size_t>(n));
    for (std::size_t i = 0; i < blocks.size(); ++i) {
      const std::vector<Rec>* src = &edge[i];
      if (inside(blocks[i])) {
        SD_TRY(load(blocks[i], recs));
        src = &recs;
      }
      for (const Rec& r : *src) pts.push_back(UsToSeconds(r.t_us), r.x, r.y);
    }
    return out;
  }

  // Buckets of ≥ per_bucket samples: at most n / per_bucket closed ones plus a
  // last partial one, i.e. ≤ max_points / 2 buckets of ≤ 2 points.
  out.decimated = true;
  const std::int64_t max_buckets = max_points / 2;
  const std::int64_t per_bucket =
      max_buckets > 1 ? (n + (max_buckets - 1) - 1) / (max_buckets - 1) : n;
  pts.reserve(static_cast<std::size_t>(2 * max_buckets));
  Bucket bucket;
  for (std::size_t i = 0; i < blocks.size(); ++i) {
    const Block& b = blocks[i];
    if (inside(b) && b.s.count <= per_bucket) {
      bucket.Add(b.s, b.start_us, b.end_us);
      if (bucket.count >= per_bucket) bucket.Emit(pts);
      continue;
    }
    const std::vector<Rec>* src = &edge[i];
    if (inside(b)) {
      SD_TRY(load(b, recs));
      src = &recs;
    }
    for (const Rec& r : *src) {
      bucket.Add(r);
      if (bucket.count >= per_bucket) bucket.Emit(pts);
    }
  }
  bucket.Emit(pts);
  return out;
}

namespace {
// The rows of a fit query (kFitColumns …) with `bind` applied.
template <typename Bind>
core::Result<std::vector<FitRecord>> FitRows(Database& db, const std::string& sql, Bind bind) {
  SD_TRY_STMT(st, db, sql);
  bind(*st);
  std::vector<FitRecord> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    out.push_back(ReadFitRow(*st));
  }
  return out;
}
}  // namespace

core::Result<std::vector<FitRecord>> StoreReader::ListFits(std::int64_t run_id) {
  static const std::string kFitsOfRunSql =
      std::string(kFitColumns) + "WHERE run_id = ?1 ORDER BY id";
  return FitRows(*db_, kFitsOfRunSql, [&](Statement& st) { st.Bind(1, run_id); });
}

core::Result<std::vector<FitRecord>> StoreReader::ListGyroFitValues(
    std::string_view serial, RunStatus status, const std::vector<std::string>& json_paths) {
  if (json_paths.size() < 2 || json_paths.size() > 64) {
    return core::Error{core::ErrorCode::kInvalidArgument, "ListGyroFitValues: 2 to 64 JSON paths"};
  }
  // json_extract with several paths parses the text once and answers a JSON
  // array; json_valid guards the statement against a malformed result.
  std::string extract = "CASE WHEN json_valid(f.result_json) THEN json_extract(f.result_json";
  for (std::size_t i = 0; i < json_paths.size(); ++i) extract += ", ?" + std::to_string(i + 3);
  extract += ") END";
  const std::string sql =
      "SELECT f.id, f.run_id, f.method, f.trigger, f.fit_from, f.fit_to, f.eval_from, f.eval_to, " +
      extract +
      ", f.created_at, f.stale, f.window_key, f.status, f.current FROM fits f "
      "JOIN runs r ON r.id = f.run_id JOIN gyros g ON g.id = r.gyro_id "
      "WHERE g.serial = ?1 AND r.status = ?2 ORDER BY f.run_id, f.id";
  return FitRows(*db_, sql, [&](Statement& st) {
    st.Bind(1, serial).Bind(2, RunStatusName(status));
    for (std::size_t i = 0; i < json_paths.size(); ++i) {
      st.Bind(static_cast<int>(i + 3), std::string_view(json_paths[i]));
    }
  });
}

core::Result<FitRecord> StoreReader::GetFit(std::int64_t fit_id) {
  static const std::string kFitByIdSql = std::string(kFitColumns) + "WHERE id = ?1";
  SD_TRY_STMT(st, *db_, kFitByIdSql);
  st->Bind(1, fit_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no fit " + std::to_string(fit_id));
  return ReadFitRow(*st);
}

core::Result<std::string> StoreReader::GetFitSeries(std::int64_t fit_id) {
  SD_TRY_STMT(st, *db_, "SELECT series_json FROM fits WHERE id = ?1");
  st->Bind(1, fit_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no fit " + std::to_string(fit_id));
  return std::string(st->ColumnText(0));
}

core::Result<std::vector<FitRecord>> StoreReader::ListCampaignResultsCreated(double since,
                                                                             double until) {
  static const std::string kSql = std::string(kFitColumns) +
                                  "WHERE window_key = 'campaign' AND current = 1 "
                                  "AND created_at >= ?1 AND created_at < ?2 ORDER BY id";
  return FitRows(*db_, kSql, [&](Statement& st) { st.Bind(1, since).Bind(2, until); });
}

core::Result<std::vector<FitRecord>> StoreReader::ListEarlierCampaigns(std::int64_t gyro_id,
                                                                       std::int64_t before_run_id) {
  static const std::string kSql =
      std::string(kFitColumns) +
      "WHERE run_id IN (SELECT id FROM runs WHERE gyro_id = ?1) AND run_id < ?2 "
      "AND window_key = 'campaign' AND current = 1 AND status = 'ok' "
      "ORDER BY eval_to, run_id, id";
  return FitRows(*db_, kSql, [&](Statement& st) { st.Bind(1, gyro_id).Bind(2, before_run_id); });
}

core::Result<JobRecord> StoreReader::GetJob(std::int64_t job_id) {
  SD_TRY_STMT(st, *db_,
              "SELECT id, run_id, kind, window_from, window_to, payload_json, state, attempts, "
              "result_json, created_at, updated_at, window_key FROM jobs WHERE id = ?1");
  st->Bind(1, job_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no job " + std::to_string(job_id));
  JobRecord j;
  j.id = st->ColumnInt64(0);
  j.run_id = st->ColumnInt64(1);
  j.kind = st->ColumnText(2);
  j.window_from = st->ColumnDouble(3);
  j.window_to = st->ColumnDouble(4);
  j.payload_json = st->ColumnText(5);
  j.state = ParseJobState(st->ColumnText(6));
  j.attempts = static_cast<int>(st->ColumnInt64(7));
  j.result_json = st->ColumnText(8);
  j.created_at = st->ColumnDouble(9);
  j.updated_at = st->ColumnDouble(10);
  if (!st->ColumnIsNull(11)) j.window_key = std::string(st->ColumnText(11));
  return j;
}

core::Result<std::vector<ReportRecord>> StoreReader::ListReports(int limit) {
  SD_TRY_STMT(st, *db_,
              "SELECT id, since, until, created_at, kind, run_id FROM reports "
              "ORDER BY id DESC LIMIT ?1");
  st->Bind(1, std::clamp(limit, 1, 1000));
  std::vector<ReportRecord> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    out.push_back(ReadReportRow(*st));
  }
  return out;
}

core::Result<std::vector<ReportSummaryRow>> StoreReader::ListReportSummaries(int limit) {
  SD_TRY_STMT(st, *db_,
              "SELECT id, since, until, created_at, kind, run_id, "
              "CASE WHEN json_valid(json) THEN json_extract(json, '$.summary') END "
              "FROM reports ORDER BY id DESC LIMIT ?1");
  st->Bind(1, std::clamp(limit, 1, 1000));
  std::vector<ReportSummaryRow> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    ReportSummaryRow r;
    r.record = ReadReportRow(*st);
    if (!st->ColumnIsNull(6)) r.summary_json = std::string(st->ColumnText(6));
    out.push_back(std::move(r));
  }
  return out;
}

core::Result<std::optional<double>> StoreReader::LastNightlyReportUntil() {
  SD_TRY_STMT(st, *db_,
              "SELECT until FROM reports WHERE kind = 'nightly' ORDER BY id DESC LIMIT 1");
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return std::optional<double>();
  return std::optional<double>(st->ColumnDouble(0));
}

namespace {
// The campaigns of a model: finished runs' current "campaign" results.
constexpr const char* kModelCampaignsWhere =
    "FROM gyros g JOIN runs r ON r.gyro_id = g.id "
    "JOIN fits f ON f.run_id = r.id AND f.window_key = 'campaign' AND f.current = 1 "
    "WHERE r.status = 'finished' AND f.status = 'ok' AND f.stale = 0 ";
}  // namespace

core::Result<std::vector<ModelCampaignValues>> StoreReader::ListModelCampaignValues(
    std::string_view model, double since, double until, const std::vector<std::string>& json_paths,
    int limit) {
  if (json_paths.size() < 2 || json_paths.size() > 64) {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "ListModelCampaignValues: 2 to 64 JSON paths"};
  }
  // With several paths json_extract parses the text once and answers an array.
  std::string extract = "CASE WHEN json_valid(f.result_json) THEN json_extract(f.result_json";
  for (std::size_t i = 0; i < json_paths.size(); ++i) {
    extract += ", ?" + std::to_string(i + 5);
  }
  extract += ") END";
  const std::string sql = "SELECT g.serial, f.run_id, f.id, f.fit_from, f.eval_to, " + extract +
                          " " + kModelCampaignsWhere +
                          "AND g.model = ?1 AND f.fit_from >= ?2 AND f.fit_from < ?3 "
                          "ORDER BY f.fit_from, f.run_id LIMIT ?4";
  SD_TRY_STMT(st, *db_, sql);
  st->Bind(1, model).Bind(2, since).Bind(3, until).Bind(4, static_cast<std::int64_t>(limit));
  for (std::size_t i = 0; i < json_paths.size(); ++i) {
    st->Bind(static_cast<int>(i + 5), std::string_view(json_paths[i]));
  }
  std::vector<ModelCampaignValues> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    ModelCampaignValues v;
    v.serial = st->ColumnText(0);
    v.run_id = st->ColumnInt64(1);
    v.fit_id = st->ColumnInt64(2);
    v.fit_from = st->ColumnDouble(3);
    v.eval_to = st->ColumnDouble(4);
    if (!st->ColumnIsNull(5)) v.values_json = st->ColumnText(5);
    out.push_back(std::move(v));
  }
  return out;
}

core::Result<std::vector<ModelCount>> StoreReader::ListModels() {
  static const std::string kSql =
      std::string(
          "SELECT m.model, (SELECT COUNT(*) FROM gyros WHERE model = m.model), "
          "(SELECT COUNT(*) ") +
      kModelCampaignsWhere +
      "AND g.model = m.model), "
      "EXISTS (SELECT 1 FROM acceptance_profiles p WHERE p.model = m.model) "
      "FROM (SELECT DISTINCT model FROM gyros WHERE model != '') m ORDER BY m.model";
  SD_TRY_STMT(st, *db_, kSql);
  std::vector<ModelCount> out;
  for (;;) {
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) break;
    ModelCount m;
    m.model = st->ColumnText(0);
    m.gyros = st->ColumnInt64(1);
    m.campaigns = st->ColumnInt64(2);
    m.has_profile = st->ColumnInt64(3) != 0;
    out.push_back(std::move(m));
  }
  return out;
}

core::Result<ReportRecord> StoreReader::GetReport(std::int64_t report_id) {
  SD_TRY_STMT(st, *db_,
              "SELECT id, since, until, json, html, created_at, kind, run_id FROM reports "
              "WHERE id = ?1");
  st->Bind(1, report_id);
  auto row = st->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no report " + std::to_string(report_id));
  ReportRecord r;
  r.id = st->ColumnInt64(0);
  r.since = st->ColumnDouble(1);
  r.until = st->ColumnDouble(2);
  r.json = st->ColumnText(3);
  r.html = st->ColumnText(4);
  r.created_at = st->ColumnDouble(5);
  r.kind = st->ColumnText(6);
  if (!st->ColumnIsNull(7)) r.run_id = st->ColumnInt64(7);
  return r;
}

// ===================================================================================
// Store

// The newest block of a run, decoded, mirroring its row. `recs` empty means
// the run has no samples yet.
struct Store::Tail {
  std::vector<Rec> recs;
  double deg_per_unit = 1;  // the run's angle unit in degrees (RunSpec::angle_unit)
};

namespace {
// Degrees per unit of an angle unit.
double DegreesPer(AngleUnit u) {
  switch (u) {
    case AngleUnit::kRad:
      return 180.0 / std::numbers::pi;
    case AngleUnit::kArcsec:
      return 1.0 / 3600.0;
    case AngleUnit::kDeg:
      break;
  }
  return 1.0;
}
}  // namespace

// A sample of the batch being inserted, with its position in the batch.
struct Item {
  std::int64_t t_us;
  double x, y;
  std::size_t index;
};

struct Store::Impl {
  // Writes `recs` (sorted, unique keys, non-empty) as one block row.
  static Status WriteBlock(Store& store, std::int64_t run_id, std::span<const Rec> recs,
                           std::vector<std::byte>& buf) {
    SD_TRY_STMT(st, store.db_,
                "INSERT INTO sample_blocks(run_id, block_start_us, block_end_us, count, x_min, "
                "x_max, x_mean, y_min, y_max, y_mean, x_min_us, x_max_us, y_min_us, y_max_us, "
                "data) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15) "
                "ON CONFLICT(run_id, block_start_us) DO UPDATE SET "
                "block_end_us = excluded.block_end_us, count = excluded.count, "
                "x_min = excluded.x_min, x_max = excluded.x_max, x_mean = excluded.x_mean, "
                "y_min = excluded.y_min, y_max = excluded.y_max, y_mean = excluded.y_mean, "
                "x_min_us = excluded.x_min_us, x_max_us = excluded.x_max_us, "
                "y_min_us = excluded.y_min_us, y_max_us = excluded.y_max_us, "
                "data = excluded.data");
    const Summary s = Summarize(recs);
    Encode(recs, buf);
    st->Bind(1, run_id)
        .Bind(2, recs.front().t_us)
        .Bind(3, recs.back().t_us)
        .Bind(4, s.count)
        .Bind(5, s.x_min)
        .Bind(6, s.x_max)
        .Bind(7, s.x_mean)
        .Bind(8, s.y_min)
        .Bind(9, s.y_max)
        .Bind(10, s.y_mean)
        .Bind(11, s.x_min_us)
        .Bind(12, s.x_max_us)
        .Bind(13, s.y_min_us)
        .Bind(14, s.y_max_us)
        .BindBlob(15, buf);
    return st->Run();
  }

  // Writes merged block content, split into chunks of at most max_block.
  // `fill` packs full chunks first (the run's tail: the remainder stays the
  // open tail); otherwise chunks are of equal size. Returns the last chunk.
  static core::Result<std::vector<Rec>> WriteSplit(Store& store, std::int64_t run_id,
                                                   std::vector<Rec> merged, bool fill,
                                                   std::vector<std::byte>& buf) {
    const std::size_t max = static_cast<std::size_t>(store.max_block_);
    const std::size_t n = merged.size();
    const std::size_t chunks = (n + max - 1) / max;
    const std::size_t size = fill ? max : (n + chunks - 1) / chunks;
    std::size_t begin = 0;
    for (std::size_t c = 0; c < chunks; ++c) {
      const std::size_t end = c + 1 == chunks ? n : std::min(n, begin + size);
      SD_TRY(
          WriteBlock(store, run_id, std::span<const Rec>(merged).subspan(begin, end - begin), buf));
      if (c + 1 < chunks) begin = end;
    }
    merged.erase(merged.begin(), merged.begin() + static_cast<std::ptrdiff_t>(begin));
    return merged;
  }

  // Merges `items` (sorted by key then index, all belonging to this block)
  // into `existing` (sorted, unique). Returns whether anything was added.
  static bool Merge(const std::vector<Rec>& existing, std::span<const Item> items,
                    std::vector<Rec>& out, InsertResult& result, std::int64_t& min_us,
                    std::int64_t& max_us, std::int64_t& newest_us) {
    out.clear();
    out.reserve(existing.size() + items.size());
    std::size_t e = 0;
    bool changed = false;
    for (const Item& it : items) {
      while (e < existing.size() && existing[e].t_us < it.t_us) out.push_back(existing[e++]);
      if (e < existing.size() && existing[e].t_us == it.t_us) out.push_back(existing[e++]);
      if (!out.empty() && out.back().t_us == it.t_us) {
        if (out.back().x == it.x && out.back().y == it.y) {
          ++result.duplicates;
          newest_us = std::max(newest_us, it.t_us);
        } else {
          result.conflicts.push_back(RejectedSample{
              it.index, UsToSeconds(it.t_us), "conflict: a different sample is stored at this t"});
        }
        continue;
      }
      out.push_back(Rec{it.t_us, it.x, it.y});
      ++result.accepted;
      changed = true;
      min_us = std::min(min_us, it.t_us);
      max_us = std::max(max_us, it.t_us);
      newest_us = std::max(newest_us, it.t_us);
    }
    while (e < existing.size()) out.push_back(existing[e++]);
    return changed;
  }

  static core::Result<InsertResult> Insert(Store& store, std::int64_t run_id,
                                           std::span<const Sample> samples, double now_s) {
    InsertResult result;
    Tail* tail = nullptr;
    SD_TRY_STMT(status, store.db_, "SELECT status, angle_unit FROM runs WHERE id = ?1");
    if (auto it = store.tails_.find(run_id); it != store.tails_.end()) {
      tail = it->second.get();
    } else {
      status->Bind(1, run_id);
      auto row = status->Step();
      if (!row.ok()) return row.error();
      if (!*row) return NotFound("no run " + std::to_string(run_id));
      if (status->ColumnText(0) != "active") {
        return core::Error{
            core::ErrorCode::kRunNotActive,
            "run " + std::to_string(run_id) + " is " + std::string(status->ColumnText(0))};
      }
      auto t = std::make_unique<Tail>();
      if (auto unit = ParseAngleUnit(status->ColumnText(1))) t->deg_per_unit = DegreesPer(*unit);
      SD_TRY_STMT(last, store.db_,
                  "SELECT count, data FROM sample_blocks WHERE run_id = ?1 "
                  "ORDER BY block_start_us DESC LIMIT 1");
      last->Bind(1, run_id);
      auto lrow = last->Step();
      if (!lrow.ok()) return lrow.error();
      if (*lrow) SD_TRY(Decode(last->ColumnBlob(1), last->ColumnInt64(0), t->recs));
      tail = t.get();
      store.tails_.emplace(run_id, std::move(t));
    }

    // Degrees from here on: the run's unit is converted before validation.
    const double scale = tail->deg_per_unit;
    std::vector<Item> items;
    items.reserve(samples.size());
    for (std::size_t i = 0; i < samples.size(); ++i) {
      const Sample& s = samples[i];
      const double x = s.theta_x_deg * scale, y = s.theta_y_deg * scale;
      if (auto why = ValidateSample(s.t_s, x, y, now_s)) {
        result.invalid.push_back(RejectedSample{i, s.t_s, std::move(*why)});
        continue;
      }
      items.push_back(Item{TimeKeyUs(s.t_s), x, y, i});
    }
    auto by_key = [](const Item& a, const Item& b) {
      return a.t_us < b.t_us || (a.t_us == b.t_us && a.index < b.index);
    };
    if (!std::is_sorted(items.begin(), items.end(), by_key)) {
      std::sort(items.begin(), items.end(), by_key);
    }
    if (items.empty()) return result;

    SD_TRY_STMT(find_a, store.db_,
                "SELECT block_start_us, count, data FROM sample_blocks WHERE run_id = ?1 AND "
                "block_start_us <= ?2 ORDER BY block_start_us DESC LIMIT 1");
    SD_TRY_STMT(find_b, store.db_,
                "SELECT block_start_us FROM sample_blocks WHERE run_id = ?1 AND "
                "block_start_us > ?2 ORDER BY block_start_us LIMIT 1");

    std::int64_t min_us = kMaxKey, max_us = kMinKey, newest_us = kMinKey;
    std::vector<Rec> existing, merged;
    std::vector<std::byte> buf;
    std::size_t i = 0;
    while (i < items.size()) {
      const std::int64_t t = items[i].t_us;
      if (!tail->recs.empty() && t >= tail->recs.front().t_us) {
        // The common case: everything left goes to the tail.
        const auto group = std::span<const Item>(items).subspan(i);
        if (Merge(tail->recs, group, merged, result, min_us, max_us, newest_us)) {
          auto last = WriteSplit(store, run_id, std::move(merged), /*fill=*/true, buf);
          if (!last.ok()) return last.error();
          tail->recs = std::move(last).value();
          merged = {};
        }
        break;
      }
      // Before the tail: the block starting at or before t takes every sample
      // up to the next block's start.
      find_a->Reset();
      find_a->Bind(1, run_id).Bind(2, t);
      auto arow = find_a->Step();
      if (!arow.ok()) return arow.error();
      existing.clear();
      if (*arow) SD_TRY(Decode(find_a->ColumnBlob(2), find_a->ColumnInt64(1), existing));
      find_b->Reset();
      find_b->Bind(1, run_id).Bind(2, t);
      auto brow = find_b->Step();
      if (!brow.ok()) return brow.error();
      const bool has_next = *brow;
      const std::int64_t next_start = has_next ? find_b->ColumnInt64(0) : kMaxKey;
      std::size_t j = i;
      while (j < items.size() && items[j].t_us < next_start) ++j;
      const auto group = std::span<const Item>(items).subspan(i, j - i);
      if (Merge(existing, group, merged, result, min_us, max_us, newest_us)) {
        auto last = WriteSplit(store, run_id, std::move(merged), /*fill=*/!has_next, buf);
        if (!last.ok()) return last.error();
        if (!has_next) tail->recs = std::move(last).value();  // the run's first block
        merged = {};
      }
      i = j;
    }

    if (result.accepted > 0) {
      SD_TRY_STMT(upd, store.db_,
                  "UPDATE runs SET sample_count = sample_count + ?2, "
                  "first_t_us = MIN(COALESCE(first_t_us, ?3), ?3), "
                  "last_t_us = MAX(COALESCE(last_t_us, ?4), ?4), last_ingest_at = ?5 "
                  "WHERE id = ?1");
      upd->Bind(1, run_id).Bind(2, result.accepted).Bind(3, min_us).Bind(4, max_us).Bind(5, now_s);
      SD_TRY(upd->Run());
      SD_TRY_STMT(stale, store.db_,
                  "UPDATE fits SET stale = 1 WHERE run_id = ?1 AND stale = 0 AND "
                  "MIN(fit_from, eval_from) <= ?3 AND MAX(fit_to, eval_to) >= ?2");
      stale->Bind(1, run_id).Bind(2, UsToSeconds(min_us)).Bind(3, UsToSeconds(max_us));
      SD_TRY(stale->Run());
    }
    if (newest_us != kMinKey) result.newest_t_s = UsToSeconds(newest_us);
    std::sort(result.conflicts.begin(), result.conflicts.end(),
              [](const RejectedSample& a, const RejectedSample& b) { return a.index < b.index; });
    return result;
  }
};

Store::Store(WriterLock lock, Database db, const StoreOptions& options)
    : lock_(std::move(lock)),
      db_(std::move(db)),
      max_block_(std::clamp(options.max_block_samples, 16, 65536)) {
  reader_ = std::make_unique<StoreReader>(&db_);
  db_.SetRollbackHook([this] { tails_stale_ = true; });
}

Store::~Store() { db_.SetRollbackHook({}); }

core::Result<std::unique_ptr<Store>> Store::Open(const std::string& path,
                                                 const StoreOptions& options) {
  WriterLock lock;
  if (path != ":memory:" && !path.empty()) {
    auto locked = WriterLock::Acquire(path, options.holder);
    if (!locked.ok()) return locked.error();
    lock = std::move(locked).value();
  }
  return Open(path, options, std::move(lock));
}

core::Result<std::unique_ptr<Store>> Store::Open(const std::string& path,
                                                 const StoreOptions& options, WriterLock lock) {
  DatabaseOptions o;
  o.synchronous = options.synchronous;
  o.busy_timeout_ms = options.busy_timeout_ms;
  o.page_size = options.page_size;
  o.wal_autocheckpoint_pages = options.wal_autocheckpoint_pages;
  o.vfs = options.vfs;
  auto db = Database::Open(path, o);
  if (!db.ok()) return db.error();
  auto applied = ApplyMigrations(db.value());
  if (!applied.ok()) return applied.error();
  return std::unique_ptr<Store>(new Store(std::move(lock), std::move(db).value(), options));
}

void Store::DropTailsIfStale() {
  if (tails_stale_) {
    tails_.clear();
    tails_stale_ = false;
  }
}

core::Result<Transaction> Store::Begin() {
  DropTailsIfStale();
  return db_.Begin();
}

Status Store::Probe() {
  SD_TRY_STMT(st, db_,
              "INSERT INTO writer_probe(id, at) VALUES (1, ?1) "
              "ON CONFLICT(id) DO UPDATE SET at = excluded.at");
  st->Bind(1, NowUnixSeconds());
  return st->Run();
}

core::Result<CreatedTable> Store::CreateTable(std::string_view name, double latitude_deg,
                                              AngleUnit angle_unit) {
  if (auto bad = ValidateName("table name", name))
    return core::Error{core::ErrorCode::kInvalidArgument, *bad};
  if (!(latitude_deg >= -90 && latitude_deg <= 90)) {
    return core::Error{core::ErrorCode::kInvalidArgument, "latitude_deg must be within [-90, 90]"};
  }
  auto token = GenerateToken();
  if (!token.ok()) return token.error();
  SD_TRY_STMT(st, db_,
              "INSERT INTO servo_tables(name, latitude_deg, token_hash, created_at, angle_unit) "
              "VALUES (?1, ?2, ?3, ?4, ?5) ON CONFLICT(name) DO NOTHING");
  const std::string hash = HashToken(*token);
  st->Bind(1, name)
      .Bind(2, latitude_deg)
      .BindBlob(3, std::as_bytes(std::span(hash)))
      .Bind(4, NowUnixSeconds())
      .Bind(5, std::string_view(AngleUnitName(angle_unit)));
  SD_TRY(st->Run());
  if (db_.Changes() == 0) {
    return core::Error{core::ErrorCode::kAlreadyExists,
                       "a servo table named '" + std::string(name) + "' exists"};
  }
  return CreatedTable{db_.LastInsertRowId(), std::string(name), std::move(token).value()};
}

core::Result<std::string> Store::RotateTableToken(std::string_view name) {
  auto token = GenerateToken();
  if (!token.ok()) return token.error();
  SD_TRY_STMT(st, db_, "UPDATE servo_tables SET token_hash = ?1 WHERE name = ?2");
  const std::string hash = HashToken(*token);
  st->BindBlob(1, std::as_bytes(std::span(hash))).Bind(2, name);
  SD_TRY(st->Run());
  if (db_.Changes() == 0) {
    return core::Error{core::ErrorCode::kNotFound,
                       "no servo table named '" + std::string(name) + "'"};
  }
  return std::move(token).value();
}

core::Result<GyroInfo> Store::GetOrCreateGyro(std::string_view serial, std::string_view model) {
  if (auto bad = ValidateName("gyro serial", serial))
    return core::Error{core::ErrorCode::kInvalidArgument, *bad};
  if (!model.empty()) {
    if (auto bad = ValidateName("gyro model", model))
      return core::Error{core::ErrorCode::kInvalidArgument, *bad};
  }
  SD_TRY_STMT(st, db_,
              "INSERT INTO gyros(serial, model) VALUES (?1, ?2) ON CONFLICT(serial) DO UPDATE "
              "SET model = excluded.model WHERE gyros.model = '' AND excluded.model <> ''");
  st->Bind(1, serial).Bind(2, model);
  SD_TRY(st->Run());
  return reader_->GetGyro(serial);
}

core::Result<WriteScope> Store::BeginWrite() {
  DropTailsIfStale();
  // A rollback to the savepoint does not fire the connection's rollback hook:
  // the in-memory tails may hold what was undone, so they are reloaded.
  return WriteScope::Open(db_, [this] { tails_stale_ = true; });
}

core::Result<CreatedRun> Store::CreateRun(const RunSpec& spec) {
  if (auto bad = ValidateName("gyro serial", spec.gyro_serial)) {
    return core::Error{core::ErrorCode::kInvalidArgument, *bad};
  }
  const TestPlan& p = spec.plan;
  if (!(p.warmup_h >= 0 && p.fit_h >= 0 && p.eval_h >= 0) || !std::isfinite(p.warmup_h) ||
      !std::isfinite(p.fit_h) || !std::isfinite(p.eval_h)) {
    return core::Error{core::ErrorCode::kInvalidArgument, "plan durations must be finite and >= 0"};
  }
  if (!(p.min_coverage >= 0 && p.min_coverage <= 1)) {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "plan min_coverage must be within [0, 1]"};
  }
  if (p.warmup_auto && !(p.warmup_max_h > 0 && std::isfinite(p.warmup_max_h))) {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "plan warmup_max_h must be finite and > 0"};
  }
  if (auto bad = ValidateMetadata(spec.metadata_json))
    return core::Error{core::ErrorCode::kInvalidArgument, *bad};
  DropTailsIfStale();
  auto scope = WriteScope::Open(db_);
  if (!scope.ok()) return scope.error();
  auto table = reader_->GetTable(spec.table_name);
  if (!table.ok()) return table.error();
  auto gyro = GetOrCreateGyro(spec.gyro_serial, spec.gyro_model);
  if (!gyro.ok()) return gyro.error();
  auto token = GenerateToken();
  if (!token.ok()) return token.error();
  const std::string hash = HashToken(*token);
  SD_TRY_STMT(st, db_,
              "INSERT INTO runs(gyro_id, table_id, plan_json, limits_json, status, token_hash, "
              "metadata_json, created_at, angle_unit) "
              "VALUES (?1, ?2, ?3, ?4, 'active', ?5, ?6, ?7, ?8)");
  st->Bind(1, gyro->id)
      .Bind(2, table->id)
      .Bind(3, PlanJson(p))
      .Bind(4, spec.limits_json.empty() ? std::string("{}") : spec.limits_json)
      .BindBlob(5, std::as_bytes(std::span(hash)))
      .Bind(6, spec.metadata_json.empty() ? std::string("{}") : spec.metadata_json)
      .Bind(7, NowUnixSeconds())
      .Bind(8, std::string_view(AngleUnitName(spec.angle_unit.value_or(table->angle_unit))));
  SD_TRY(st->Run());
  const std::int64_t id = db_.LastInsertRowId();
  SD_TRY(scope.value().Commit());
  return CreatedRun{id, std::move(token).value()};
}

Status Store::FinishRun(std::int64_t run_id, RunStatus status, const RunChange& change) {
  if (status == RunStatus::kActive) {
    return core::Error{core::ErrorCode::kInvalidArgument, "FinishRun needs finished or aborted"};
  }
  SD_TRY_STMT(st, db_,
              "UPDATE runs SET status = ?2, finished_at = ?3, finish_reason = ?4, "
              "finished_by = ?5 WHERE id = ?1 AND status = 'active'");
  st->Bind(1, run_id)
      .Bind(2, RunStatusName(status))
      .Bind(3, change.at_s.value_or(NowUnixSeconds()))
      .Bind(4, change.reason.empty() ? std::optional<std::string>() : change.reason)
      .Bind(5, change.by.empty() ? std::optional<std::string>() : change.by);
  SD_TRY(st->Run());
  if (db_.Changes() == 0) {
    auto exists = reader_->RunExists(run_id);
    if (!exists.ok()) return exists.error();
    if (!*exists) return NotFound("no run " + std::to_string(run_id));
    return core::Error{core::ErrorCode::kRunNotActive,
                       "run " + std::to_string(run_id) + " is not active"};
  }
  tails_.erase(run_id);
  return OkStatus();
}

void Store::ForgetTail(std::int64_t run_id) { tails_.erase(run_id); }

// The lifecycle's other actions are in store_lifecycle.cc; this one shares
// ValidateMetadata with CreateRun.
Status Store::UpdateRunMetadata(std::int64_t run_id, std::string_view metadata_json,
                                const RunChange& change) {
  if (auto bad = ValidateMetadata(metadata_json)) {
    return core::Error{core::ErrorCode::kInvalidArgument, *bad};
  }
  SD_TRY_STMT(state, db_, "SELECT deleted_at FROM runs WHERE id = ?1");
  state->Bind(1, run_id);
  auto row = state->Step();
  if (!row.ok()) return row.error();
  if (!*row) return NotFound("no run " + std::to_string(run_id));
  if (!state->ColumnIsNull(0)) {
    return core::Error{core::ErrorCode::kRunDeleted,
                       "run " + std::to_string(run_id) + " is deleted; restore it first"};
  }
  SD_TRY_STMT(st, db_,
              "UPDATE runs SET metadata_json = ?2, metadata_updated_at = ?3, "
              "metadata_updated_by = ?4 WHERE id = ?1");
  st->Bind(1, run_id)
      .Bind(2, metadata_json.empty() ? std::string_view("{}") : metadata_json)
      .Bind(3, change.at_s.value_or(NowUnixSeconds()))
      .Bind(4, change.by.empty() ? std::optional<std::string>() : change.by);
  return st->Run();
}

core::Result<std::int64_t> Store::OpenOrResumeRun(std::string_view table_name,
                                                  std::string_view gyro_serial, bool* created) {
  if (created != nullptr) *created = false;
  auto id = reader_->ActiveRunForTable(table_name, gyro_serial);
  if (id.ok() || id.error().code != core::ErrorCode::kNotFound) return id;
  RunSpec spec;
  spec.table_name = table_name;
  spec.gyro_serial = gyro_serial;
  auto run = CreateRun(spec);
  if (!run.ok()) return run.error();
  if (created != nullptr) *created = true;
  return run->id;
}

core::Result<InsertResult> Store::InsertSamples(std::int64_t run_id,
                                                std::span<const Sample> samples,
                                                std::optional<double> now_s) {
  DropTailsIfStale();
  auto scope = WriteScope::Open(db_);
  if (!scope.ok()) return scope.error();
  auto result = Impl::Insert(*this, run_id, samples, now_s.value_or(NowUnixSeconds()));
  if (result.ok()) {
    auto s = scope.value().Commit();
    if (s.ok()) {
      if (result->accepted > 0) stored_samples_.push_back({run_id, result->accepted});
      return result;
    }
    result = s.error();
  }
  // Undo this batch (scope's destructor) and forget the run's cached tail,
  // which may hold part of it.
  { auto undo = std::move(scope).value(); }
  tails_.erase(run_id);
  DropTailsIfStale();
  return result;
}

core::Result<std::int64_t> Store::SaveFit(const FitSpec& fit) {
  auto id = InsertFit(fit, /*stale=*/false, std::nullopt, "ok");
  if (!id && id.error().code == core::ErrorCode::kSqliteConstraint) {
    return NotFound("no run " + std::to_string(fit.run_id));
  }
  return id;
}

// The one INSERT of a fit row: manual fits (no window key) and scheduled
// window results (SaveWindowResult) alike; current = 1.
core::Result<std::int64_t> Store::InsertFit(const FitSpec& fit, bool stale,
                                            const std::optional<std::string>& window_key,
                                            std::string_view status) {
  SD_TRY_STMT(st, db_,
              "INSERT INTO fits(run_id, method, trigger, fit_from, fit_to, eval_from, eval_to, "
              "result_json, created_at, stale, window_key, status, current, series_json) "
              "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, 1, ?13)");
  st->Bind(1, fit.run_id)
      .Bind(2, fit.method)
      .Bind(3, fit.trigger)
      .Bind(4, fit.fit_from)
      .Bind(5, fit.fit_to)
      .Bind(6, fit.eval_from)
      .Bind(7, fit.eval_to)
      .Bind(8, fit.result_json)
      .Bind(9, NowUnixSeconds())
      .Bind(10, std::int64_t{stale ? 1 : 0})
      .Bind(11, window_key)
      .Bind(12, status)
      .Bind(13, fit.series_json);
  SD_TRY(st->Run());
  return db_.LastInsertRowId();
}

core::Result<std::int64_t> Store::EnqueueJob(std::int64_t run_id, std::string_view kind,
                                             double window_from, double window_to,
                                             std::string_view payload_json) {
  SD_TRY_STMT(st, db_,
              "INSERT INTO jobs(run_id, kind, window_from, window_to, payload_json, created_at, "
              "updated_at) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?6)");
  st->Bind(1, run_id)
      .Bind(2, kind)
      .Bind(3, window_from)
      .Bind(4, window_to)
      .Bind(5, payload_json.empty() ? std::string_view("{}") : payload_json)
      .Bind(6, NowUnixSeconds());
  auto s = st->Run();
  if (!s.ok()) {
    if (s.error().code == core::ErrorCode::kSqliteConstraint)
      return NotFound("no run " + std::to_string(run_id));
    return s.error();
  }
  return db_.LastInsertRowId();
}

core::Result<std::optional<JobRecord>> Store::ClaimJob() {
  std::int64_t id = 0;
  {
    SD_TRY_STMT(st, db_,
                "UPDATE jobs SET state = 'running', attempts = attempts + 1, updated_at = ?1 "
                "WHERE id = (SELECT id FROM jobs WHERE state = 'queued' ORDER BY id LIMIT 1) "
                "RETURNING id");
    st->Bind(1, NowUnixSeconds());
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) return std::optional<JobRecord>();
    id = st->ColumnInt64(0);
    auto done = st->Step();  // finish the statement so the update completes
    if (!done.ok()) return done.error();
  }
  auto job = reader_->GetJob(id);
  if (!job.ok()) return job.error();
  return std::optional<JobRecord>(std::move(job).value());
}

Status Store::CompleteJob(std::int64_t job_id, bool ok, std::string_view result_json) {
  SD_TRY_STMT(st, db_,
              "UPDATE jobs SET state = ?2, result_json = ?3, updated_at = ?4 "
              "WHERE id = ?1 AND state = 'running'");
  st->Bind(1, job_id)
      .Bind(2, JobStateName(ok ? JobState::kDone : JobState::kFailed))
      .Bind(3, result_json)
      .Bind(4, NowUnixSeconds());
  SD_TRY(st->Run());
  if (db_.Changes() == 0) return NotFound("no running job " + std::to_string(job_id));
  return OkStatus();
}

core::Result<std::int64_t> Store::RequeueRunningJobs() {
  SD_TRY_STMT(st, db_, "UPDATE jobs SET state = 'queued', updated_at = ?1 WHERE state = 'running'");
  st->Bind(1, NowUnixSeconds());
  SD_TRY(st->Run());
  return db_.Changes();
}

Status Store::SaveIdempotentResponse(const IdempotentResponse& r, double expired_before) {
  {
    SD_TRY_STMT(del, db_, "DELETE FROM idempotency_keys WHERE created_at < ?1");
    del->Bind(1, expired_before);
    SD_TRY(del->Run());
  }
  SD_TRY_STMT(st, db_,
              "INSERT OR IGNORE INTO idempotency_keys(route, key, body_sha256, status, "
              "content_type, response, created_at) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
  st->Bind(1, r.route)
      .Bind(2, r.key)
      .BindBlob(3, std::as_bytes(std::span<const char>(r.body_sha256)))
      .Bind(4, r.status)
      .Bind(5, r.content_type)
      .Bind(6, r.response)
      .Bind(7, r.created_at);
  SD_TRY(st->Run());
  return OkStatus();
}

core::Result<std::int64_t> Store::SaveReport(double since, double until, std::string_view json,
                                             std::string_view html) {
  SD_TRY_STMT(st, db_,
              "INSERT INTO reports(since, until, json, html, created_at) "
              "VALUES (?1, ?2, ?3, ?4, ?5)");
  st->Bind(1, since).Bind(2, until).Bind(3, json).Bind(4, html).Bind(5, NowUnixSeconds());
  SD_TRY(st->Run());
  return db_.LastInsertRowId();
}

core::Result<std::int64_t> Store::SaveReport(const ReportSpec& report) {
  if (report.kind != "nightly" && report.kind != "on_demand" && report.kind != "run") {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "unknown report kind '" + report.kind + "'"};
  }
  if (report.kind == "run" && !report.run_id) {
    return core::Error{core::ErrorCode::kInvalidArgument, "a run report needs a run_id"};
  }
  SD_TRY_STMT(st, db_,
              "INSERT INTO reports(since, until, json, html, created_at, kind, run_id) "
              "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
  st->Bind(1, report.since)
      .Bind(2, report.until)
      .Bind(3, report.json)
      .Bind(4, report.html)
      .Bind(5, report.created_at.value_or(NowUnixSeconds()))
      .Bind(6, report.kind)
      .Bind(7, report.run_id);
  auto s = st->Run();
  if (!s.ok()) {
    if (s.error().code == core::ErrorCode::kSqliteConstraint && report.run_id) {
      return NotFound("no run " + std::to_string(*report.run_id));
    }
    return s.error();
  }
  return db_.LastInsertRowId();
}

// --- campaigns ------------------------------------------------------------------------

Status Store::SetProfile(std::string_view model, std::string_view limits_json) {
  if (auto bad = ValidateName("gyro model", model))
    return core::Error{core::ErrorCode::kInvalidArgument, *bad};
  const auto j = nlohmann::json::parse(limits_json, nullptr, /*allow_exceptions=*/false);
  if (!j.is_object())
    return core::Error{core::ErrorCode::kInvalidArgument, "limits must be a JSON object"};
  SD_TRY_STMT(st, db_,
              "INSERT INTO acceptance_profiles(model, limits_json, updated_at) VALUES (?1, ?2, ?3) "
              "ON CONFLICT(model) DO UPDATE SET limits_json = excluded.limits_json, "
              "updated_at = excluded.updated_at");
  st->Bind(1, model).Bind(2, j.dump()).Bind(3, NowUnixSeconds());
  return st->Run();
}

core::Result<SavedWindowResult> Store::SaveWindowResult(const WindowResultSpec& spec) {
  if (spec.window_key.empty())
    return core::Error{core::ErrorCode::kInvalidArgument, "window_key is empty"};
  if (spec.status != "ok" && spec.status != "insufficient_data" && spec.status != "failed") {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "unknown result status '" + spec.status + "'"};
  }
  const FitSpec& fit = spec.fit;
  DropTailsIfStale();
  auto scope = WriteScope::Open(db_);
  if (!scope.ok()) return scope.error();
  auto exists = reader_->RunExists(fit.run_id);
  if (!exists.ok()) return exists.error();
  if (!*exists) return NotFound("no run " + std::to_string(fit.run_id));

  SavedWindowResult out;
  if (spec.loaded_samples >= 0) {
    auto now = reader_->CountSamples(fit.run_id, TimeRange{fit.fit_from, fit.eval_to});
    if (!now.ok()) return now.error();
    out.stale = *now != spec.loaded_samples;
  }
  {
    SD_TRY_STMT(retire, db_,
                "UPDATE fits SET current = 0 WHERE run_id = ?1 AND window_key = ?2 AND "
                "current = 1 RETURNING id");
    retire->Bind(1, fit.run_id).Bind(2, spec.window_key);
    auto row = retire->Step();
    if (!row.ok()) return row.error();
    if (*row) {
      out.retired_fit_id = retire->ColumnInt64(0);
      auto done = retire->Step();  // at most one row (unique index); completes the update
      if (!done.ok()) return done.error();
    }
  }
  auto id = InsertFit(fit, out.stale, spec.window_key, spec.status);
  if (!id) return id.error();
  out.fit_id = *id;
  SD_TRY(scope.value().Commit());
  return out;
}

core::Result<std::optional<std::int64_t>> Store::EnqueueWindowJob(std::int64_t run_id,
                                                                  std::string_view window_key,
                                                                  double fit_from, double eval_to,
                                                                  std::string_view payload_json) {
  if (window_key.empty())
    return core::Error{core::ErrorCode::kInvalidArgument, "window_key is empty"};
  auto exists = reader_->RunExists(run_id);
  if (!exists.ok()) return exists.error();
  if (!*exists) return NotFound("no run " + std::to_string(run_id));
  // The "not needed" test runs in the writer's transaction, so a result saved
  // after the planner read its snapshot is taken into account.
  SD_TRY_STMT(st, db_,
              "INSERT INTO jobs(run_id, kind, window_from, window_to, payload_json, created_at, "
              "updated_at, window_key) SELECT ?1, 'window_fit', ?2, ?3, ?4, ?5, ?5, ?6 "
              "WHERE NOT EXISTS (SELECT 1 FROM fits WHERE run_id = ?1 AND window_key = ?6 AND "
              "current = 1 AND stale = 0 AND abs(fit_from - ?2) <= 1e-6 AND "
              "abs(eval_to - ?3) <= 1e-6) "
              "ON CONFLICT DO NOTHING");
  st->Bind(1, run_id)
      .Bind(2, fit_from)
      .Bind(3, eval_to)
      .Bind(4, payload_json.empty() ? std::string_view("{}") : payload_json)
      .Bind(5, NowUnixSeconds())
      .Bind(6, window_key);
  SD_TRY(st->Run());
  if (db_.Changes() == 0) return std::optional<std::int64_t>();
  return std::optional<std::int64_t>(db_.LastInsertRowId());
}

core::Result<std::optional<JobRecord>> Store::ClaimWindowJob() {
  std::int64_t id = 0;
  {
    SD_TRY_STMT(st, db_,
                "UPDATE jobs SET state = 'running', attempts = attempts + 1, updated_at = ?1 "
                "WHERE id = (SELECT id FROM jobs WHERE state = 'queued' AND window_key IS NOT "
                "NULL ORDER BY id LIMIT 1) RETURNING id");
    st->Bind(1, NowUnixSeconds());
    auto row = st->Step();
    if (!row.ok()) return row.error();
    if (!*row) return std::optional<JobRecord>();
    id = st->ColumnInt64(0);
    auto done = st->Step();
    if (!done.ok()) return done.error();
  }
  auto job = reader_->GetJob(id);
  if (!job.ok()) return job.error();
  return std::optional<JobRecord>(std::move(job).value());
}

Status Store::ReleaseJob(std::int64_t job_id) {
  SD_TRY_STMT(st, db_,
              "UPDATE jobs SET state = 'queued', updated_at = ?2 WHERE id = ?1 AND "
              "state = 'running'");
  st->Bind(1, job_id).Bind(2, NowUnixSeconds());
  SD_TRY(st->Run());
  if (db_.Changes() == 0) return NotFound("no running job " + std::to_string(job_id));
  return OkStatus();
}

}  // namespace servodrift::server
