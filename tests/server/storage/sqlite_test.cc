// Tests of the SQLite RAII layer (server/storage/sqlite.cc) and of the embedded
// migrations (server/storage/migrations.cc), on ":memory:" and on real files.
#include "storage/sqlite.h"

#include <gtest/gtest.h>
#include <stdlib.h>

#include <chrono>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "storage/migrations.h"
#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

namespace fs = std::filesystem;

using servodrift::test_support::TempDir;

Database OpenOrDie(const std::string& path, const DatabaseOptions& options = {}) {
  auto db = Database::Open(path, options);
  if (!db.ok())
    throw std::runtime_error(std::string(db.error().name()) + ": " + db.error().message);
  return std::move(db).value();
}

std::int64_t Count(Database& db, const std::string& table) {
  auto st = db.Prepare("SELECT COUNT(*) FROM " + table);
  EXPECT_TRUE(st.ok());
  auto row = st.value().Step();
  EXPECT_TRUE(row.ok() && *row);
  return st.value().ColumnInt64(0);
}

std::string PragmaText(Database& db, const std::string& pragma) {
  auto st = db.Prepare("PRAGMA " + pragma);
  EXPECT_TRUE(st.ok());
  auto row = st.value().Step();
  EXPECT_TRUE(row.ok() && *row);
  return std::string(st.value().ColumnText(0));
}

TEST(SqliteError, MapsPrimaryAndExtendedCodesToNames) {
  EXPECT_EQ(SqliteError(5).name(), "sqlite_busy");
  EXPECT_EQ(SqliteError(19).name(), "sqlite_constraint");
  EXPECT_EQ(SqliteError(2067).name(), "sqlite_constraint");  // SQLITE_CONSTRAINT_UNIQUE
  EXPECT_EQ(SqliteError(14, "x").name(), "sqlite_cantopen");
  EXPECT_EQ(SqliteError(14, "x").message, "x");
  EXPECT_FALSE(SqliteError(11).message.empty());  // SQLite's own text
  EXPECT_EQ(SqliteError(11).name(), "sqlite_corrupt");
}

TEST(Database, BindsAndReadsEveryTypeByIndexAndName) {
  Database db = OpenOrDie(":memory:");
  ASSERT_TRUE(db.Exec("CREATE TABLE t(i INTEGER, d REAL, s TEXT, b BLOB, n)").ok());
  auto ins = db.Prepare("INSERT INTO t VALUES (?1, ?2, ?3, ?4, ?5)");
  ASSERT_TRUE(ins.ok());
  const std::vector<std::byte> blob{std::byte{0}, std::byte{1}, std::byte{0xff}};
  ins.value().Bind(1, std::int64_t{1} << 40).Bind(2, 2.5).Bind(3, "héllo").BindBlob(4, blob);
  ins.value().BindNull(5);
  ASSERT_TRUE(ins.value().Run().ok());
  EXPECT_EQ(db.Changes(), 1);
  EXPECT_EQ(db.LastInsertRowId(), 1);

  auto named = db.Prepare("INSERT INTO t VALUES (:i, :d, :s, :b, :n)");
  ASSERT_TRUE(named.ok());
  named.value()
      .Bind(":i", 7)
      .Bind(":d", 0.125f)
      .Bind(":s", std::string("x"))
      .BindBlob(":b", {})
      .Bind(":n", std::optional<int>());
  ASSERT_TRUE(named.value().Run().ok());

  auto sel = db.Prepare("SELECT i, d, s, b, n FROM t ORDER BY rowid");
  ASSERT_TRUE(sel.ok());
  Statement& st = sel.value();
  auto row = st.Step();
  ASSERT_TRUE(row.ok() && *row);
  EXPECT_EQ(st.ColumnCount(), 5);
  EXPECT_EQ(st.ColumnInt64(0), std::int64_t{1} << 40);
  EXPECT_EQ(st.ColumnDouble(1), 2.5);
  EXPECT_EQ(st.ColumnText(2), "héllo");
  const auto b = st.ColumnBlob(3);
  ASSERT_EQ(b.size(), 3u);
  EXPECT_EQ(b[2], std::byte{0xff});
  EXPECT_TRUE(st.ColumnIsNull(4));
  row = st.Step();
  ASSERT_TRUE(row.ok() && *row);
  EXPECT_EQ(st.ColumnInt64(0), 7);
  EXPECT_EQ(st.ColumnDouble(1), 0.125);
  EXPECT_EQ(st.ColumnText(2), "x");
  EXPECT_FALSE(st.ColumnIsNull(3));  // zero-length blob, not NULL
  EXPECT_TRUE(st.ColumnBlob(3).empty());
  EXPECT_TRUE(st.ColumnIsNull(4));
  row = st.Step();
  ASSERT_TRUE(row.ok());
  EXPECT_FALSE(*row);

  // Reset lets the statement run again from the start.
  st.Reset();
  row = st.Step();
  ASSERT_TRUE(row.ok() && *row);
  EXPECT_EQ(st.ColumnInt64(0), std::int64_t{1} << 40);
}

TEST(Database, ErrorsCarrySqliteCodes) {
  Database db = OpenOrDie(":memory:");
  ASSERT_TRUE(db.Exec("CREATE TABLE t(k INTEGER PRIMARY KEY, v TEXT NOT NULL UNIQUE)").ok());
  auto bad = db.Prepare("SELEC nonsense");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().name(), "sqlite_error");

  auto ins = db.Prepare("INSERT INTO t(v) VALUES (?1)");
  ASSERT_TRUE(ins.ok());
  ins.value().Bind(1, "a");
  ASSERT_TRUE(ins.value().Run().ok());
  ins.value().Reset();
  ins.value().Bind(1, "a");
  auto dup = ins.value().Run();
  ASSERT_FALSE(dup.ok());
  EXPECT_EQ(dup.error().name(), "sqlite_constraint");
  EXPECT_NE(dup.error().message.find("UNIQUE"), std::string::npos) << dup.error().message;

  // An unknown parameter name is reported by the next step, not silently ignored.
  ins.value().Reset();
  ins.value().Bind(":nope", 1);
  auto range = ins.value().Step();
  ASSERT_FALSE(range.ok());
  EXPECT_EQ(range.error().name(), "sqlite_range");
}

TEST(Database, CachedStatementsArePreparedOnceAndResetByTheHandle) {
  Database db = OpenOrDie(":memory:");
  ASSERT_TRUE(db.Exec("CREATE TABLE t(v INTEGER); INSERT INTO t VALUES (1), (2), (3)").ok());
  const Statement* first = nullptr;
  {
    auto st = db.Cached("SELECT v FROM t ORDER BY v");
    ASSERT_TRUE(st.ok());
    first = &*st.value();
    auto row = st.value()->Step();
    ASSERT_TRUE(row.ok() && *row);
    EXPECT_EQ(st.value()->ColumnInt64(0), 1);
    // Left mid-result: the handle's destructor resets it.
  }
  auto st = db.Cached("SELECT v FROM t ORDER BY v");
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(&*st.value(), first);
  auto row = st.value()->Step();
  ASSERT_TRUE(row.ok() && *row);
  EXPECT_EQ(st.value()->ColumnInt64(0), 1);  // from the start again
}

TEST(Transaction, RollsBackOnEarlyReturnAndException) {
  Database db = OpenOrDie(":memory:");
  ASSERT_TRUE(db.Exec("CREATE TABLE t(v INTEGER)").ok());
  auto insert_then_return = [&]() -> Status {
    auto tx = db.Begin();
    if (!tx.ok()) return tx.error();
    if (auto s = db.Exec("INSERT INTO t VALUES (1)"); !s.ok()) return s.error();
    EXPECT_TRUE(db.InTransaction());
    return core::Error{core::ErrorCode::kInternal, "return before commit"};
  };
  EXPECT_FALSE(insert_then_return().ok());
  EXPECT_FALSE(db.InTransaction());
  EXPECT_EQ(Count(db, "t"), 0);

  EXPECT_THROW(
      {
        auto tx = db.Begin();
        ASSERT_TRUE(tx.ok());
        ASSERT_TRUE(db.Exec("INSERT INTO t VALUES (2)").ok());
        throw std::runtime_error("boom");
      },
      std::runtime_error);
  EXPECT_FALSE(db.InTransaction());
  EXPECT_EQ(Count(db, "t"), 0);

  {
    auto tx = db.Begin();
    ASSERT_TRUE(tx.ok());
    ASSERT_TRUE(db.Exec("INSERT INTO t VALUES (3)").ok());
    ASSERT_TRUE(tx.value().Commit().ok());
    EXPECT_FALSE(tx.value().active());
    EXPECT_FALSE(tx.value().Commit().ok());  // already closed
  }
  EXPECT_EQ(Count(db, "t"), 1);

  {
    auto tx = db.Begin();
    ASSERT_TRUE(tx.ok());
    ASSERT_TRUE(db.Exec("INSERT INTO t VALUES (4)").ok());
    tx.value().Rollback();
    EXPECT_FALSE(tx.value().active());
  }
  EXPECT_EQ(Count(db, "t"), 1);
}

TEST(Database, RollbackHookFiresOnRollbackOnly) {
  Database db = OpenOrDie(":memory:");
  ASSERT_TRUE(db.Exec("CREATE TABLE t(v INTEGER)").ok());
  int rollbacks = 0;
  db.SetRollbackHook([&] { ++rollbacks; });
  {
    auto tx = db.Begin();
    ASSERT_TRUE(tx.ok());
    ASSERT_TRUE(tx.value().Commit().ok());
  }
  EXPECT_EQ(rollbacks, 0);
  { auto tx = db.Begin(); }
  EXPECT_EQ(rollbacks, 1);
  db.SetRollbackHook({});
  { auto tx = db.Begin(); }
  EXPECT_EQ(rollbacks, 1);
}

TEST(Database, FileOpensInWalWithRequestedSynchronousAndForeignKeys) {
  TempDir dir("servodrift_sqlite_");
  {
    Database db = OpenOrDie(dir.file("a.db"));
    EXPECT_EQ(PragmaText(db, "journal_mode"), "wal");
    EXPECT_EQ(PragmaText(db, "synchronous"), "2");  // FULL
    EXPECT_EQ(PragmaText(db, "foreign_keys"), "1");
  }
  DatabaseOptions normal;
  normal.synchronous = Synchronous::kNormal;
  Database db = OpenOrDie(dir.file("a.db"), normal);
  EXPECT_EQ(PragmaText(db, "synchronous"), "1");
  EXPECT_EQ(db.path(), dir.file("a.db"));

  DatabaseOptions no_create;
  no_create.create = false;
  auto missing = Database::Open(dir.file("missing.db"), no_create);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().name(), "sqlite_cantopen");
}

TEST(Database, QueryOnlyConnectionRefusesWrites) {
  TempDir dir("servodrift_sqlite_");
  Database writer = OpenOrDie(dir.file("q.db"));
  ASSERT_TRUE(writer.Exec("CREATE TABLE t(v INTEGER)").ok());
  DatabaseOptions ro;
  ro.query_only = true;
  ro.wal = false;
  Database reader = OpenOrDie(dir.file("q.db"), ro);
  auto s = reader.Exec("INSERT INTO t VALUES (1)");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().name(), "sqlite_readonly");
}

TEST(Database, WalReaderSeesCommittedDataAndNeverBlocksTheWriter) {
  TempDir dir("servodrift_sqlite_");
  Database writer = OpenOrDie(dir.file("w.db"));
  ASSERT_TRUE(writer.Exec("CREATE TABLE t(v INTEGER); INSERT INTO t VALUES (1)").ok());
  DatabaseOptions ro;
  ro.query_only = true;
  ro.wal = false;
  ro.busy_timeout_ms = 0;  // any lock wait would fail at once
  Database reader = OpenOrDie(dir.file("w.db"), ro);

  auto tx = writer.Begin();
  ASSERT_TRUE(tx.ok());
  ASSERT_TRUE(writer.Exec("INSERT INTO t VALUES (2)").ok());
  // The writer holds the write lock with uncommitted data; the reader is not
  // blocked and sees the committed state only.
  EXPECT_EQ(Count(reader, "t"), 1);

  // A reader holding an open read transaction does not block the commit.
  auto read_tx = reader.Begin(/*immediate=*/false);
  ASSERT_TRUE(read_tx.ok());
  EXPECT_EQ(Count(reader, "t"), 1);
  ASSERT_TRUE(tx.value().Commit().ok());
  EXPECT_EQ(Count(reader, "t"), 1);  // its snapshot
  read_tx.value().Rollback();
  EXPECT_EQ(Count(reader, "t"), 2);  // a new snapshot sees the commit
}

// --- migrations -------------------------------------------------------------------

TEST(Migrations, AreEmbeddedInOrder) {
  const auto m = EmbeddedMigrations();
  ASSERT_FALSE(m.empty());
  EXPECT_EQ(m.front().version, 1);
  EXPECT_EQ(m.front().name, "0001_initial.sql");
  EXPECT_NE(m.front().sql.find("CREATE TABLE sample_blocks"), std::string_view::npos);
  for (std::size_t i = 1; i < m.size(); ++i) EXPECT_LT(m[i - 1].version, m[i].version);
  EXPECT_EQ(LatestSchemaVersion(), m.back().version);
}

void ExpectFreshDatabaseMigratesOnceThenNever(const std::string& path, const std::string& reopen) {
  {
    Database db = OpenOrDie(path);
    auto v0 = CurrentSchemaVersion(db);
    ASSERT_TRUE(v0.ok());
    EXPECT_EQ(*v0, 0);
    auto applied = ApplyMigrations(db);
    ASSERT_TRUE(applied.ok()) << applied.error().message;
    EXPECT_EQ(*applied, static_cast<int>(EmbeddedMigrations().size()));
    auto v1 = CurrentSchemaVersion(db);
    ASSERT_TRUE(v1.ok());
    EXPECT_EQ(*v1, LatestSchemaVersion());
    EXPECT_EQ(Count(db, "schema_migrations"),
              static_cast<std::int64_t>(EmbeddedMigrations().size()));
    for (const char* table :
         {"servo_tables", "gyros", "runs", "sample_blocks", "fits", "jobs", "reports"}) {
      EXPECT_EQ(Count(db, table), 0) << table;
    }
    auto again = ApplyMigrations(db);
    ASSERT_TRUE(again.ok());
    EXPECT_EQ(*again, 0);
  }
  if (reopen.empty()) return;
  Database db = OpenOrDie(reopen);
  auto applied = ApplyMigrations(db);
  ASSERT_TRUE(applied.ok());
  EXPECT_EQ(*applied, 0);
  EXPECT_EQ(Count(db, "schema_migrations"), static_cast<std::int64_t>(EmbeddedMigrations().size()));
}

TEST(Migrations, FreshMemoryDatabaseReachesLatestVersion) {
  ExpectFreshDatabaseMigratesOnceThenNever(":memory:", "");
}

TEST(Migrations, FileDatabaseReachesLatestVersionAndReopeningAppliesNothing) {
  TempDir dir("servodrift_sqlite_");
  ExpectFreshDatabaseMigratesOnceThenNever(dir.file("m.db"), dir.file("m.db"));
}

TEST(Migrations, RefusesADatabaseFromTheFuture) {
  Database db = OpenOrDie(":memory:");
  ASSERT_TRUE(ApplyMigrations(db).ok());
  auto st = db.Prepare("INSERT INTO schema_migrations VALUES (?1, 'future.sql', 0)");
  ASSERT_TRUE(st.ok());
  st.value().Bind(1, LatestSchemaVersion() + 1);
  ASSERT_TRUE(st.value().Run().ok());
  auto r = ApplyMigrations(db);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "schema_too_new");
}

}  // namespace
}  // namespace servodrift::server
