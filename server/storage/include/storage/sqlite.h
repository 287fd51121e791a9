// RAII owners for an SQLite connection, a prepared statement and a
// transaction. <sqlite3.h> stays out of this header: the library types are only
// forward-declared and never dereferenced here.
//
// Threading: a Database and every Statement/Transaction made from it belong to
// one thread at a time (SQLite's "multi-thread" mode; the connection is not
// shared). Use one writer connection and separate reader connections; with WAL
// readers never block the writer and the writer never blocks readers.
//
// Errors: every failing call returns a core::Error whose code is SQLite's
// primary result code (core::ErrorCode::kSqliteBusy, on the wire
// "sqlite_busy"; "sqlite_constraint", "sqlite_corrupt", ...), built by
// SqliteError(), the one SQLite error mapping.
#pragma once

#include <concepts>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <unordered_map>
#include <variant>

#include "core/result.h"

struct sqlite3;
struct sqlite3_stmt;

namespace servodrift::server {

// Success-or-error for operations without a value.
using Status = core::Result<std::monostate>;
inline Status OkStatus() { return std::monostate{}; }

// Maps an SQLite result code (primary or extended) to the error of its
// primary code ("sqlite_<primary name>", core/error_code.h) with `message`. An empty message is
// replaced by SQLite's own description of the code (sqlite3_errstr).
core::Error SqliteError(int result_code, std::string_view message = {});

// True for a failure of the store itself, which says nothing about the write
// that met it: "sqlite_" full, ioerr, busy, locked, nomem, readonly,
// cantopen, protocol (transient: the same write may succeed later), corrupt
// and notadb (the database needs an operator). Callers never turn it into a
// final rejection, but into a retryable answer (storage/ingest_writer.h).
// Other SQLite codes (constraint, misuse, ...) are errors of the caller.
bool IsStorageFailure(const core::Error& e);

// The kind of a storage failure for metrics and /readyz: SQLite's primary
// code name ("full", "ioerr", "busy", "corrupt", ...); "" for other errors.
std::string_view StorageFailureKind(const core::Error& e);

// Storage failures (IsStorageFailure) made by SqliteError on the calling thread since it
// started: how many, and the latest. The writer thread compares the count
// before and after a group transaction, so that a failure met by any write
// of the group is seen even when the caller handled it and COMMIT succeeded.
struct StorageFailureTally {
  std::uint64_t count = 0;
  core::Error last;
};
const StorageFailureTally& ThreadStorageFailures();

// PRAGMA synchronous for a write connection. kFull (default) makes every
// COMMIT durable across power loss; kNormal in WAL mode may lose the last
// commits on power loss but never corrupts.
enum class Synchronous { kFull, kNormal, kOff };

struct DatabaseOptions {
  // Open with SQLITE_OPEN_READONLY (the file must exist). PRAGMAs that write
  // (journal_mode) are skipped.
  bool read_only = false;
  // Create the file if missing (ignored when read_only).
  bool create = true;
  // PRAGMA query_only=ON: a writable connection that refuses writes (reader
  // connections; unlike read_only it works on a WAL file whose -shm does not
  // exist yet).
  bool query_only = false;
  // journal_mode=WAL (ignored for ":memory:", where SQLite uses "memory").
  bool wal = true;
  Synchronous synchronous = Synchronous::kFull;
  // PRAGMA busy_timeout: how long a call waits on a lock before sqlite_busy.
  int busy_timeout_ms = 5000;
  // PRAGMA page_size for a database created by this open (a power of two in
  // [512, 65536]); 0 keeps SQLite's default (4096). No effect on an existing
  // file.
  int page_size = 0;
  // PRAGMA wal_autocheckpoint in pages; 0 keeps SQLite's default (1000).
  int wal_autocheckpoint_pages = 0;
  // Name of a registered SQLite VFS to open the file through ("" = the
  // default). Tests use a fault-injecting one (tests/support/fault_vfs.h).
  std::string vfs;
};

class Database;

// A prepared statement. Binding calls never fail by themselves: the first
// binding error is remembered and returned by the next Step()/Run(), so calls
// can be chained: `st.Bind(1, id).Bind(2, name); auto r = st.Step();`.
// Indices are 1-based (SQLite's convention) for Bind*, 0-based for Column*.
// Values returned by ColumnText/ColumnBlob stay valid until the next
// Step/Reset/destruction.
class Statement {
 public:
  Statement() = default;
  Statement(Statement&& other) noexcept;
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  ~Statement();  // finalizes

  // True when this object holds a prepared statement.
  bool valid() const { return stmt_ != nullptr; }

  Statement& BindInt64(int index, std::int64_t value);
  Statement& BindDouble(int index, double value);
  // The text is copied by SQLite (SQLITE_TRANSIENT).
  Statement& BindText(int index, std::string_view text);
  // The bytes are copied by SQLite. An empty span binds a zero-length blob
  // (not NULL).
  Statement& BindBlob(int index, std::span<const std::byte> bytes);
  Statement& BindNull(int index);

  // Overloads by value type: integers (and bool) as INTEGER, floating point as
  // REAL, anything convertible to std::string_view as TEXT, std::nullopt or an
  // empty std::optional as NULL.
  template <std::integral I>
  Statement& Bind(int index, I value) {
    return BindInt64(index, static_cast<std::int64_t>(value));
  }
  template <std::floating_point F>
  Statement& Bind(int index, F value) {
    return BindDouble(index, static_cast<double>(value));
  }
  Statement& Bind(int index, std::string_view text) { return BindText(index, text); }
  template <typename T>
  Statement& Bind(int index, const std::optional<T>& value) {
    return value ? Bind(index, *value) : BindNull(index);
  }
  Statement& Bind(int index, std::nullopt_t) { return BindNull(index); }

  // Binding by parameter name, including its prefix (":name", "@name",
  // "$name"). An unknown name is a binding error ("sqlite_range").
  template <typename T>
  Statement& Bind(std::string_view name, T&& value) {
    return Bind(ParameterIndex(name), std::forward<T>(value));
  }
  Statement& BindBlob(std::string_view name, std::span<const std::byte> bytes) {
    return BindBlob(ParameterIndex(name), bytes);
  }
  Statement& BindNull(std::string_view name) { return BindNull(ParameterIndex(name)); }

  // Advances: true when a row is available, false when done. After an error
  // the statement must be Reset() before reuse.
  core::Result<bool> Step();
  // Steps until done (for statements that return no rows or whose rows are
  // not needed) and resets, keeping the bindings.
  Status Run();
  // Resets the statement so it can be stepped again, and clears the bindings
  // (all parameters become NULL) and any remembered binding error.
  void Reset();

  int ColumnCount() const;
  bool ColumnIsNull(int col) const;
  std::int64_t ColumnInt64(int col) const;
  double ColumnDouble(int col) const;
  std::string_view ColumnText(int col) const;            // "" for NULL
  std::span<const std::byte> ColumnBlob(int col) const;  // empty for NULL

  // The SQL text this statement was prepared from.
  std::string_view sql() const;

 private:
  friend class Database;
  Statement(sqlite3_stmt* stmt, sqlite3* db) : stmt_(stmt), db_(db) {}
  int ParameterIndex(std::string_view name);
  void NoteBind(int rc);

  sqlite3_stmt* stmt_ = nullptr;
  sqlite3* db_ = nullptr;
  int bind_error_ = 0;  // first failing bind's result code, 0 if none
};

// A borrowed statement from Database::Cached(). It is Reset() (bindings
// cleared) when the handle is destroyed, so an unfinished SELECT never keeps a
// read snapshot open. Must not outlive the Database.
class CachedStatement {
 public:
  explicit CachedStatement(Statement* stmt) : stmt_(stmt) {}
  CachedStatement(CachedStatement&& other) noexcept : stmt_(other.stmt_) { other.stmt_ = nullptr; }
  CachedStatement& operator=(CachedStatement&&) = delete;
  CachedStatement(const CachedStatement&) = delete;
  CachedStatement& operator=(const CachedStatement&) = delete;
  ~CachedStatement() {
    if (stmt_ != nullptr) stmt_->Reset();
  }
  Statement* operator->() const { return stmt_; }
  Statement& operator*() const { return *stmt_; }

 private:
  Statement* stmt_;
};

class Transaction;

// One SQLite connection. Movable, not copyable; closing happens in the
// destructor (after finalizing the cached statements).
class Database {
 public:
  // Opens `path` (a file path, or ":memory:" for a private in-memory
  // database) and applies the options: journal_mode=WAL, synchronous,
  // busy_timeout, foreign_keys=ON. Errors: sqlite_cantopen, sqlite_notadb, ...
  static core::Result<Database> Open(const std::string& path, const DatabaseOptions& options = {});

  Database(Database&& other) noexcept;
  Database& operator=(Database&& other) noexcept;
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;
  ~Database();

  // Runs one or more ';'-separated statements without parameters (schema
  // scripts, PRAGMAs). Never use it with data from outside: use Prepare/Bind.
  Status Exec(std::string_view sql);

  // Prepares a statement owned by the caller.
  core::Result<Statement> Prepare(std::string_view sql);

  // Prepares `sql` on first use and returns the same statement afterwards
  // (keyed by the exact SQL text), reset with bindings cleared. The handle
  // resets it again when destroyed. Statements are finalized with the
  // Database. Nested use of the same SQL text while a handle is alive is a
  // programming error (the statement would be reset under the first user).
  core::Result<CachedStatement> Cached(std::string_view sql);

  // Begins a transaction (BEGIN IMMEDIATE by default: takes the write lock now,
  // so a later write cannot fail with sqlite_busy halfway).
  core::Result<Transaction> Begin(bool immediate = true);

  // True while a transaction is open on this connection (not autocommit).
  bool InTransaction() const;

  std::int64_t LastInsertRowId() const;
  // Rows changed by the most recent INSERT/UPDATE/DELETE.
  std::int64_t Changes() const;
  // Rows changed by every INSERT/UPDATE/DELETE since the connection opened.
  std::int64_t TotalChanges() const;

  // Called after every ROLLBACK of the whole transaction (explicit or
  // automatic), not for ROLLBACK TO a savepoint. Used by caches that must
  // forget uncommitted state. One hook per connection; empty to clear.
  void SetRollbackHook(std::function<void()> hook);

  const std::string& path() const { return path_; }
  bool read_only() const { return read_only_; }

  // The raw handle, for implementation files that include <sqlite3.h>.
  sqlite3* handle() const { return db_; }

 private:
  Database() = default;
  void Close();

  sqlite3* db_ = nullptr;
  std::string path_;
  bool read_only_ = false;
  // Heap-allocated so its address (given to sqlite3_rollback_hook) is stable
  // across moves.
  std::unique_ptr<std::function<void()>> rollback_hook_;
  std::unordered_map<std::string, std::unique_ptr<Statement>> cache_;
};

// An open transaction. The destructor rolls back unless Commit() succeeded,
// so an early return or an exception never leaves half a write behind.
// Must not outlive its Database.
class Transaction {
 public:
  Transaction(Transaction&& other) noexcept : db_(other.db_) { other.db_ = nullptr; }
  Transaction& operator=(Transaction&&) = delete;
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;
  ~Transaction();

  // Commits. On success the transaction is closed. On failure (e.g.
  // sqlite_full, sqlite_ioerr) it is rolled back and closed; the error is
  // returned.
  Status Commit();
  // Rolls back now (also done by the destructor).
  void Rollback();
  // True until Commit() or Rollback().
  bool active() const { return db_ != nullptr; }

 private:
  friend class Database;
  explicit Transaction(Database* db) : db_(db) {}
  Database* db_;
};

}  // namespace servodrift::server
