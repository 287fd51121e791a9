// The migrations of server/storage/migrations.h against the files of
// schema/ (read from the source tree): every file embedded and applied in
// order, a database newer than the binary refused untouched, and a failing
// migration rolled back as a whole. (Embedding order, the fresh and reopened
// databases and a refusal after a full migration are in sqlite_test.cc.)
//
// The API takes no injected migration (EmbeddedMigrations is the build's
// schema/), so the rollback test makes a real one fail: 0004_angle_unit.sql
// adds `angle_unit` to servo_tables, then to runs; with runs' column already
// present its second statement fails after its first succeeded.
#include "storage/migrations.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <charconv>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "storage/sqlite.h"
#include "support/temp_dir.h"

namespace servodrift::server {
namespace {

namespace fs = std::filesystem;
using test_support::TempDir;

Database OpenOrDie(const std::string& path) {
  auto db = Database::Open(path);
  if (!db.ok()) throw std::runtime_error(db.error().message);
  return std::move(db).value();
}

// The schema/ files of the source tree, sorted by name (= by version).
std::vector<fs::path> SchemaFiles() {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(fs::path(SERVODRIFT_SOURCE_DIR) / "schema")) {
    if (e.path().extension() == ".sql") out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

int VersionOf(const std::string& name) {
  int v = 0;
  std::from_chars(name.data(), name.data() + name.size(), v);
  return v;
}

// (version, name) rows of schema_migrations, by version.
std::vector<std::pair<int, std::string>> Recorded(Database& db) {
  std::vector<std::pair<int, std::string>> out;
  auto st = db.Prepare("SELECT version, name FROM schema_migrations ORDER BY version");
  EXPECT_TRUE(st.ok());
  if (!st.ok()) return out;
  for (;;) {
    auto row = st.value().Step();
    EXPECT_TRUE(row.ok());
    if (!row.ok() || !*row) break;
    out.emplace_back(static_cast<int>(st.value().ColumnInt64(0)),
                     std::string(st.value().ColumnText(1)));
  }
  return out;
}

bool HasColumn(Database& db, const std::string& table, const std::string& column) {
  auto st = db.Prepare("SELECT COUNT(*) FROM pragma_table_info(?1) WHERE name = ?2");
  EXPECT_TRUE(st.ok());
  if (!st.ok()) return false;
  st.value().Bind(1, table).Bind(2, column);
  auto row = st.value().Step();
  EXPECT_TRUE(row.ok() && *row);
  return st.value().ColumnInt64(0) > 0;
}

bool HasTable(Database& db, const std::string& table) {
  auto st = db.Prepare("SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = ?1");
  EXPECT_TRUE(st.ok());
  if (!st.ok()) return false;
  st.value().Bind(1, table);
  auto row = st.value().Step();
  EXPECT_TRUE(row.ok() && *row);
  return st.value().ColumnInt64(0) > 0;
}

// Guards: the binary embeds exactly the files of schema/ (a file missed by
// the configure-time embedding, or a stale copy of one, fails here).
TEST(MigrationFiles, EmbeddedMigrationsAreTheSchemaDirectoryInOrder) {
  const auto files = SchemaFiles();
  const auto embedded = EmbeddedMigrations();
  ASSERT_FALSE(files.empty());
  ASSERT_EQ(embedded.size(), files.size());
  for (std::size_t i = 0; i < files.size(); ++i) {
    const std::string name = files[i].filename().string();
    EXPECT_EQ(embedded[i].name, name);
    EXPECT_EQ(embedded[i].version, VersionOf(name));
    EXPECT_EQ(embedded[i].version, static_cast<int>(i) + 1) << "numbers are consecutive";
    EXPECT_EQ(embedded[i].sql, ReadFile(files[i])) << name;
  }
  EXPECT_EQ(LatestSchemaVersion(), VersionOf(files.back().filename().string()));
}

// Guards: a fresh database records every file, in order, under its own
// number and name, and ends at the last file's number; a second application
// records nothing more.
TEST(MigrationFiles, AFreshDatabaseRecordsEveryFileInOrder) {
  TempDir dir("servodrift_migrations_");
  Database db = OpenOrDie(dir.file("m.db"));
  auto applied = ApplyMigrations(db);
  ASSERT_TRUE(applied.ok()) << applied.error().message;
  const auto files = SchemaFiles();
  EXPECT_EQ(*applied, static_cast<int>(files.size()));
  const auto rows = Recorded(db);
  ASSERT_EQ(rows.size(), files.size());
  for (std::size_t i = 0; i < files.size(); ++i) {
    EXPECT_EQ(rows[i].first, VersionOf(files[i].filename().string()));
    EXPECT_EQ(rows[i].second, files[i].filename().string());
  }
  auto version = CurrentSchemaVersion(db);
  ASSERT_TRUE(version.ok());
  EXPECT_EQ(*version, VersionOf(files.back().filename().string()));

  auto again = ApplyMigrations(db);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(*again, 0);
  EXPECT_EQ(Recorded(db), rows);
}

// Guards: a database whose version is newer than the binary's is refused
// with kSchemaTooNew before anything is applied to it.
TEST(MigrationFiles, ADatabaseFromANewerBinaryIsRefusedUntouched) {
  TempDir dir("servodrift_migrations_");
  Database db = OpenOrDie(dir.file("m.db"));
  ASSERT_TRUE(db.Exec("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, name TEXT, "
                      "applied_at REAL)")
                  .ok());
  auto st = db.Prepare("INSERT INTO schema_migrations VALUES (?1, 'future.sql', 0)");
  ASSERT_TRUE(st.ok());
  st.value().Bind(1, LatestSchemaVersion() + 1);
  ASSERT_TRUE(st.value().Run().ok());

  auto r = ApplyMigrations(db);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, core::ErrorCode::kSchemaTooNew);
  EXPECT_FALSE(HasTable(db, "servo_tables"));  // not even 0001 was applied
  ASSERT_EQ(Recorded(db).size(), 1u);
}

// Guards: a migration that fails half-way is rolled back as a whole (its
// first statement undone, no schema_migrations row), the earlier ones stay,
// the error is kMigrationFailed naming the file, and once the cause is gone
// the same migration applies.
TEST(MigrationFiles, AFailingMigrationRollsBackWholeAndEarlierOnesStay) {
  constexpr int kVersion = 4;  // 0004_angle_unit.sql, see the top of the file
  ASSERT_GE(LatestSchemaVersion(), kVersion);
  ASSERT_EQ(EmbeddedMigrations()[kVersion - 1].name, "0004_angle_unit.sql");
  TempDir dir("servodrift_migrations_");
  Database db = OpenOrDie(dir.file("m.db"));
  // A database at version 3 (the embedded migrations before 0004, applied
  // by hand) whose runs table already has 0004's second column.
  for (int v = 1; v < kVersion; ++v) {
    const Migration& m = EmbeddedMigrations()[v - 1];
    ASSERT_TRUE(db.Exec(std::string(m.sql)).ok()) << m.name;
    auto st =
        db.Prepare("INSERT INTO schema_migrations(version, name, applied_at) VALUES (?1, ?2, 0)");
    ASSERT_TRUE(st.ok());
    st.value().Bind(1, m.version).Bind(2, std::string(m.name));
    ASSERT_TRUE(st.value().Run().ok());
  }
  ASSERT_TRUE(db.Exec("ALTER TABLE runs ADD COLUMN angle_unit TEXT").ok());

  for (int attempt = 0; attempt < 2; ++attempt) {
    auto r = ApplyMigrations(db);
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().code, core::ErrorCode::kMigrationFailed);
    EXPECT_NE(r.error().message.find("0004_angle_unit.sql"), std::string::npos)
        << r.error().message;
    EXPECT_FALSE(HasColumn(db, "servo_tables", "angle_unit")) << "first statement not undone";
    EXPECT_FALSE(db.InTransaction());
    auto version = CurrentSchemaVersion(db);
    ASSERT_TRUE(version.ok());
    EXPECT_EQ(*version, kVersion - 1);
  }

  ASSERT_TRUE(db.Exec("ALTER TABLE runs DROP COLUMN angle_unit").ok());
  auto r = ApplyMigrations(db);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(*r, LatestSchemaVersion() - kVersion + 1);
  EXPECT_TRUE(HasColumn(db, "servo_tables", "angle_unit"));
  EXPECT_TRUE(HasColumn(db, "runs", "angle_unit"));
  auto version = CurrentSchemaVersion(db);
  ASSERT_TRUE(version.ok());
  EXPECT_EQ(*version, LatestSchemaVersion());
}

}  // namespace
}  // namespace servodrift::server
