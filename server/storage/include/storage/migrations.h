// Schema migrations: the numbered SQL files in schema/ (NNNN_name.sql), embedded
// into the binary at build time, applied in order, each in its own
// transaction, and recorded in schema_migrations(version, name, applied_at).
#pragma once

#include <span>
#include <string_view>

#include "core/result.h"
#include "storage/sqlite.h"

namespace servodrift::server {

struct Migration {
  int version = 0;        // NNNN from the file name, strictly increasing
  std::string_view name;  // file name, e.g. "0001_initial.sql"
  std::string_view sql;   // the file's text
};

// The embedded migrations, sorted by version.
std::span<const Migration> EmbeddedMigrations();

// The highest embedded version (0 when there are none).
int LatestSchemaVersion();

// The highest version recorded in schema_migrations, 0 for a fresh database
// (no table yet).
core::Result<int> CurrentSchemaVersion(Database& db);

// Applies every embedded migration newer than CurrentSchemaVersion, each in a
// BEGIN IMMEDIATE transaction together with its schema_migrations row; stops
// at the first failure (that migration rolled back, earlier ones kept).
// Returns the number applied (0 when already up to date). Idempotent.
// Errors: "schema_too_new" if the database has a version this binary does not
// know; "migration_failed" (message names the file and SQLite's error).
// Precondition: no transaction open on `db`; `db` writable.
core::Result<int> ApplyMigrations(Database& db);

}  // namespace servodrift::server
