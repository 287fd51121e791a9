#include "storage/migrations.h"

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstddef>
#include <string>
#include <vector>

namespace servodrift::server {
namespace generated {
// Defined in the build tree's generated/schema_sql.cc (see CMakeLists.txt).
struct SchemaFile {
  const char* name;
  const char* sql;
};
extern const SchemaFile kSchemaFiles[];
extern const std::size_t kSchemaFileCount;
}  // namespace generated

namespace {

std::vector<Migration> BuildMigrations() {
  std::vector<Migration> out;
  for (std::size_t i = 0; i < generated::kSchemaFileCount; ++i) {
    const std::string_view name = generated::kSchemaFiles[i].name;
    int version = 0;
    const auto [p, ec] = std::from_chars(name.data(), name.data() + name.size(), version);
    if (ec != std::errc() || p == name.data() || version <= 0) continue;  // not NNNN_*.sql
    out.push_back(Migration{version, name, generated::kSchemaFiles[i].sql});
  }
  std::sort(out.begin(), out.end(),
            [](const Migration& a, const Migration& b) { return a.version < b.version; });
  return out;
}

double Now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

}  // namespace

std::span<const Migration> EmbeddedMigrations() {
  static const std::vector<Migration> migrations = BuildMigrations();
  return migrations;
}

int LatestSchemaVersion() {
  const auto m = EmbeddedMigrations();
  return m.empty() ? 0 : m.back().version;
}

core::Result<int> CurrentSchemaVersion(Database& db) {
  auto exists =
      db.Prepare("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_migrations'");
  if (!exists.ok()) return exists.error();
  auto row = exists.value().Step();
  if (!row.ok()) return row.error();
  if (!*row) return 0;
  auto st = db.Prepare("SELECT COALESCE(MAX(version), 0) FROM schema_migrations");
  if (!st.ok()) return st.error();
  row = st.value().Step();
  if (!row.ok()) return row.error();
  return static_cast<int>(st.value().ColumnInt64(0));
}

core::Result<int> ApplyMigrations(Database& db) {
  auto current = CurrentSchemaVersion(db);
  if (!current.ok()) return current.error();
  if (*current > LatestSchemaVersion()) {
    return core::Error{core::ErrorCode::kSchemaTooNew,
                       "database schema version " + std::to_string(*current) +
                           " is newer than this binary's " + std::to_string(LatestSchemaVersion())};
  }
  int applied = 0;
  for (const Migration& m : EmbeddedMigrations()) {
    if (m.version <= *current) continue;
    auto fail = [&](const core::Error& e) {
      return core::Error{core::ErrorCode::kMigrationFailed,
                         std::string(m.name) + ": " + std::string(e.name()) + ": " + e.message};
    };
    auto tx = db.Begin();
    if (!tx.ok()) return fail(tx.error());
    // Re-check under the write lock: another process may have migrated.
    auto again = CurrentSchemaVersion(db);
    if (!again.ok()) return fail(again.error());
    if (*again >= m.version) continue;
    if (auto s = db.Exec(m.sql); !s.ok()) return fail(s.error());
    auto st =
        db.Prepare("INSERT INTO schema_migrations(version, name, applied_at) VALUES (?1, ?2, ?3)");
    if (!st.ok()) return fail(st.error());
    st.value().Bind(1, m.version).Bind(2, m.name).Bind(3, Now());
    if (auto s = st.value().Run(); !s.ok()) return fail(s.error());
    if (auto s = tx.value().Commit(); !s.ok()) return fail(s.error());
    ++applied;
  }
  return applied;
}

}  // namespace servodrift::server
