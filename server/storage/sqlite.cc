#include "storage/sqlite.h"

#include <sqlite3.h>

#include <string>
#include <utility>

namespace servodrift::server {
namespace {

// The code of SQLite's primary result code (the one SQLite error mapping).
core::ErrorCode PrimaryCode(int primary) {
  switch (primary) {
    case SQLITE_OK:
      return core::ErrorCode::kSqliteOk;
    case SQLITE_ERROR:
      return core::ErrorCode::kSqliteError;
    case SQLITE_INTERNAL:
      return core::ErrorCode::kSqliteInternal;
    case SQLITE_PERM:
      return core::ErrorCode::kSqlitePerm;
    case SQLITE_ABORT:
      return core::ErrorCode::kSqliteAbort;
    case SQLITE_BUSY:
      return core::ErrorCode::kSqliteBusy;
    case SQLITE_LOCKED:
      return core::ErrorCode::kSqliteLocked;
    case SQLITE_NOMEM:
      return core::ErrorCode::kSqliteNomem;
    case SQLITE_READONLY:
      return core::ErrorCode::kSqliteReadonly;
    case SQLITE_INTERRUPT:
      return core::ErrorCode::kSqliteInterrupt;
    case SQLITE_IOERR:
      return core::ErrorCode::kSqliteIoerr;
    case SQLITE_CORRUPT:
      return core::ErrorCode::kSqliteCorrupt;
    case SQLITE_NOTFOUND:
      return core::ErrorCode::kSqliteNotfound;
    case SQLITE_FULL:
      return core::ErrorCode::kSqliteFull;
    case SQLITE_CANTOPEN:
      return core::ErrorCode::kSqliteCantopen;
    case SQLITE_PROTOCOL:
      return core::ErrorCode::kSqliteProtocol;
    case SQLITE_EMPTY:
      return core::ErrorCode::kSqliteEmpty;
    case SQLITE_SCHEMA:
      return core::ErrorCode::kSqliteSchema;
    case SQLITE_TOOBIG:
      return core::ErrorCode::kSqliteToobig;
    case SQLITE_CONSTRAINT:
      return core::ErrorCode::kSqliteConstraint;
    case SQLITE_MISMATCH:
      return core::ErrorCode::kSqliteMismatch;
    case SQLITE_MISUSE:
      return core::ErrorCode::kSqliteMisuse;
    case SQLITE_NOLFS:
      return core::ErrorCode::kSqliteNolfs;
    case SQLITE_AUTH:
      return core::ErrorCode::kSqliteAuth;
    case SQLITE_FORMAT:
      return core::ErrorCode::kSqliteFormat;
    case SQLITE_RANGE:
      return core::ErrorCode::kSqliteRange;
    case SQLITE_NOTADB:
      return core::ErrorCode::kSqliteNotadb;
    case SQLITE_NOTICE:
      return core::ErrorCode::kSqliteNotice;
    case SQLITE_WARNING:
      return core::ErrorCode::kSqliteWarning;
    case SQLITE_ROW:
      return core::ErrorCode::kSqliteRow;
    case SQLITE_DONE:
      return core::ErrorCode::kSqliteDone;
    default:
      return core::ErrorCode::kSqliteUnknown;
  }
}

core::Error ConnectionError(sqlite3* db, int rc, std::string_view context) {
  std::string message(context);
  if (!message.empty()) message += ": ";
  message += db != nullptr ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
  return SqliteError(db != nullptr ? sqlite3_extended_errcode(db) : rc, message);
}

}  // namespace

namespace {
thread_local StorageFailureTally t_storage_failures;
}  // namespace

core::Error SqliteError(int result_code, std::string_view message) {
  core::Error e{PrimaryCode(result_code & 0xff),
                message.empty() ? std::string(sqlite3_errstr(result_code)) : std::string(message)};
  if (IsStorageFailure(e)) {
    ++t_storage_failures.count;
    t_storage_failures.last = e;
  }
  return e;
}

bool IsStorageFailure(const core::Error& e) {
  using enum core::ErrorCode;
  switch (e.code) {
    case kSqliteFull:
    case kSqliteIoerr:
    case kSqliteBusy:
    case kSqliteLocked:
    case kSqliteNomem:
    case kSqliteReadonly:
    case kSqliteCantopen:
    case kSqliteProtocol:
    case kSqliteCorrupt:
    case kSqliteNotadb:
      return true;
    default:
      return false;
  }
}

std::string_view StorageFailureKind(const core::Error& e) {
  if (!IsStorageFailure(e)) return {};
  return e.name().substr(std::string_view("sqlite_").size());
}

const StorageFailureTally& ThreadStorageFailures() { return t_storage_failures; }

// --- Statement ---------------------------------------------------------------

Statement::Statement(Statement&& other) noexcept
    : stmt_(std::exchange(other.stmt_, nullptr)),
      db_(std::exchange(other.db_, nullptr)),
      bind_error_(std::exchange(other.bind_error_, 0)) {}

Statement& Statement::operator=(Statement&& other) noexcept {
  if (this != &other) {
    sqlite3_finalize(stmt_);
    stmt_ = std::exchange(other.stmt_, nullptr);
    db_ = std::exchange(other.db_, nullptr);
    bind_error_ = std::exchange(other.bind_error_, 0);
  }
  return *this;
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

void Statement::NoteBind(int rc) {
  if (rc != SQLITE_OK && bind_error_ == 0) bind_error_ = rc;
}

int Statement::ParameterIndex(std::string_view name) {
  const std::string n(name);
  const int index = sqlite3_bind_parameter_index(stmt_, n.c_str());
  if (index == 0) NoteBind(SQLITE_RANGE);
  return index;
}

Statement& Statement::BindInt64(int index, std::int64_t value) {
  NoteBind(sqlite3_bind_int64(stmt_, index, value));
  return *this;
}

Statement& Statement::BindDouble(int index, double value) {
  NoteBind(sqlite3_bind_double(stmt_, index, value));
  return *this;
}

Statement& Statement::BindText(int index, std::string_view text) {
  NoteBind(sqlite3_bind_text64(stmt_, index, text.empty() ? "" : text.data(), text.size(),
                               SQLITE_TRANSIENT, SQLITE_UTF8));
  return *this;
}

Statement& Statement::BindBlob(int index, std::span<const std::byte> bytes) {
  if (bytes.empty()) {
    NoteBind(sqlite3_bind_zeroblob(stmt_, index, 0));
  } else {
    NoteBind(sqlite3_bind_blob64(stmt_, index, bytes.data(), bytes.size(), SQLITE_TRANSIENT));
  }
  return *this;
}

Statement& Statement::BindNull(int index) {
  NoteBind(sqlite3_bind_null(stmt_, index));
  return *this;
}

core::Result<bool> Statement::Step() {
  if (stmt_ == nullptr) return SqliteError(SQLITE_MISUSE, "step on an empty statement");
  if (bind_error_ != 0) {
    return SqliteError(bind_error_, std::string("binding parameters of: ") + sqlite3_sql(stmt_));
  }
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return ConnectionError(db_, rc, {});
}

Status Statement::Run() {
  for (;;) {
    auto r = Step();
    if (!r.ok()) {
      sqlite3_reset(stmt_);
      return r.error();
    }
    if (!*r) break;
  }
  sqlite3_reset(stmt_);
  return OkStatus();
}

void Statement::Reset() {
  if (stmt_ == nullptr) return;
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
  bind_error_ = 0;
}

int Statement::ColumnCount() const { return sqlite3_column_count(stmt_); }

bool Statement::ColumnIsNull(int col) const {
  return sqlite3_column_type(stmt_, col) == SQLITE_NULL;
}

std::int64_t Statement::ColumnInt64(int col) const { return sqlite3_column_int64(stmt_, col); }

double Statement::ColumnDouble(int col) const { return sqlite3_column_double(stmt_, col); }

std::string_view Statement::ColumnText(int col) const {
  const unsigned char* p = sqlite3_column_text(stmt_, col);
  if (p == nullptr) return {};
  const int n = sqlite3_column_bytes(stmt_, col);
  return {reinterpret_cast<const char*>(p), static_cast<std::size_t>(n)};
}

std::span<const std::byte> Statement::ColumnBlob(int col) const {
  const void* p = sqlite3_column_blob(stmt_, col);
  if (p == nullptr) return {};
  const int n = sqlite3_column_bytes(stmt_, col);
  return {static_cast<const std::byte*>(p), static_cast<std::size_t>(n)};
}

std::string_view Statement::sql() const {
  const char* s = stmt_ != nullptr ? sqlite3_sql(stmt_) : nullptr;
  return s != nullptr ? std::string_view(s) : std::string_view();
}

// --- Database ----------------------------------------------------------------

core::Result<Database> Database::Open(const std::string& path, const DatabaseOptions& options) {
  Database db;
  db.path_ = path;
  db.read_only_ = options.read_only;
  int flags = SQLITE_OPEN_NOMUTEX;  // one thread per connection
  if (options.read_only) {
    flags |= SQLITE_OPEN_READONLY;
  } else {
    flags |= SQLITE_OPEN_READWRITE;
    if (options.create) flags |= SQLITE_OPEN_CREATE;
  }
  sqlite3* handle = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &handle, flags,
                                 options.vfs.empty() ? nullptr : options.vfs.c_str());
  db.db_ = handle;  // closed by ~Database even on failure
  if (rc != SQLITE_OK) return ConnectionError(handle, rc, "opening " + path);
  sqlite3_extended_result_codes(handle, 1);
  sqlite3_busy_timeout(handle, options.busy_timeout_ms);

  std::string pragmas;
  // page_size must precede journal_mode=WAL and the first table.
  if (options.page_size > 0 && !options.read_only) {
    pragmas += "PRAGMA page_size=" + std::to_string(options.page_size) + ";";
  }
  pragmas += "PRAGMA foreign_keys=ON;";
  if (options.wal_autocheckpoint_pages > 0) {
    pragmas +=
        "PRAGMA wal_autocheckpoint=" + std::to_string(options.wal_autocheckpoint_pages) + ";";
  }
  if (options.query_only) pragmas += "PRAGMA query_only=ON;";
  const bool memory = path == ":memory:" || path.empty();
  if (options.wal && !memory && !options.read_only) pragmas += "PRAGMA journal_mode=WAL;";
  if (!options.read_only && !options.query_only) {
    switch (options.synchronous) {
      case Synchronous::kFull:
        pragmas += "PRAGMA synchronous=FULL;";
        break;
      case Synchronous::kNormal:
        pragmas += "PRAGMA synchronous=NORMAL;";
        break;
      case Synchronous::kOff:
        pragmas += "PRAGMA synchronous=OFF;";
        break;
    }
  }
  if (auto s = db.Exec(pragmas); !s.ok()) return s.error();
  if (options.wal && !memory && !options.read_only) {
    // journal_mode=WAL silently stays on the old mode if it cannot switch.
    auto st = db.Prepare("PRAGMA journal_mode");
    if (!st.ok()) return st.error();
    auto row = st.value().Step();
    if (!row.ok()) return row.error();
    if (!*row || st.value().ColumnText(0) != "wal") {
      return SqliteError(SQLITE_CANTOPEN, "could not switch " + path + " to WAL");
    }
  }
  return db;
}

Database::Database(Database&& other) noexcept
    : db_(std::exchange(other.db_, nullptr)),
      path_(std::move(other.path_)),
      read_only_(other.read_only_),
      rollback_hook_(std::move(other.rollback_hook_)),
      cache_(std::move(other.cache_)) {}

Database& Database::operator=(Database&& other) noexcept {
  if (this != &other) {
    Close();
    db_ = std::exchange(other.db_, nullptr);
    path_ = std::move(other.path_);
    read_only_ = other.read_only_;
    rollback_hook_ = std::move(other.rollback_hook_);
    cache_ = std::move(other.cache_);
  }
  return *this;
}

Database::~Database() { Close(); }

void Database::Close() {
  cache_.clear();  // finalize before closing
  if (db_ != nullptr) {
    sqlite3_rollback_hook(db_, nullptr, nullptr);
    sqlite3_close_v2(db_);
    db_ = nullptr;
  }
  rollback_hook_.reset();
}

Status Database::Exec(std::string_view sql) {
  const std::string text(sql);
  char* err = nullptr;
  const int rc = sqlite3_exec(db_, text.c_str(), nullptr, nullptr, &err);
  if (rc != SQLITE_OK) {
    std::string message = err != nullptr ? err : sqlite3_errstr(rc);
    sqlite3_free(err);
    return SqliteError(sqlite3_extended_errcode(db_), message);
  }
  return OkStatus();
}

core::Result<Statement> Database::Prepare(std::string_view sql) {
  sqlite3_stmt* stmt = nullptr;
  const int rc = sqlite3_prepare_v3(db_, sql.data(), static_cast<int>(sql.size()),
                                    SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
  if (rc != SQLITE_OK) {
    sqlite3_finalize(stmt);
    return ConnectionError(db_, rc, "preparing \"" + std::string(sql) + "\"");
  }
  if (stmt == nullptr) return SqliteError(SQLITE_MISUSE, "empty SQL");
  return Statement(stmt, db_);
}

core::Result<CachedStatement> Database::Cached(std::string_view sql) {
  auto it = cache_.find(std::string(sql));
  if (it == cache_.end()) {
    auto st = Prepare(sql);
    if (!st.ok()) return st.error();
    it = cache_.emplace(std::string(sql), std::make_unique<Statement>(std::move(st).value())).first;
  } else {
    it->second->Reset();
  }
  return CachedStatement(it->second.get());
}

core::Result<Transaction> Database::Begin(bool immediate) {
  if (auto s = Exec(immediate ? "BEGIN IMMEDIATE" : "BEGIN DEFERRED"); !s.ok()) return s.error();
  return Transaction(this);
}

bool Database::InTransaction() const { return db_ != nullptr && sqlite3_get_autocommit(db_) == 0; }

std::int64_t Database::LastInsertRowId() const { return sqlite3_last_insert_rowid(db_); }

std::int64_t Database::Changes() const { return sqlite3_changes64(db_); }

std::int64_t Database::TotalChanges() const { return sqlite3_total_changes64(db_); }

void Database::SetRollbackHook(std::function<void()> hook) {
  if (!hook) {
    sqlite3_rollback_hook(db_, nullptr, nullptr);
    rollback_hook_.reset();
    return;
  }
  rollback_hook_ = std::make_unique<std::function<void()>>(std::move(hook));
  sqlite3_rollback_hook(
      db_, [](void* p) { (*static_cast<std::function<void()>*>(p))(); }, rollback_hook_.get());
}

// --- Transaction -------------------------------------------------------------

Transaction::~Transaction() { Rollback(); }

Status Transaction::Commit() {
  if (db_ == nullptr) return SqliteError(SQLITE_MISUSE, "commit of a closed transaction");
  Database* db = std::exchange(db_, nullptr);
  auto s = db->Exec("COMMIT");
  if (!s.ok()) {
    // A failed COMMIT (e.g. SQLITE_BUSY) may leave the transaction open.
    if (db->InTransaction()) (void)db->Exec("ROLLBACK");
    return s.error();
  }
  return OkStatus();
}

void Transaction::Rollback() {
  if (db_ == nullptr) return;
  Database* db = std::exchange(db_, nullptr);
  // SQLite may already have rolled back on its own (e.g. after SQLITE_FULL).
  if (db->InTransaction()) (void)db->Exec("ROLLBACK");
}

}  // namespace servodrift::server
