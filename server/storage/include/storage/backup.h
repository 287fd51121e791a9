// `servodrift backup`: a consistent copy of a live database with
// SQLite's online backup API, safe while `servodrift serve` writes to it.
//
// The copy is one sqlite3_backup_step(-1): every page is read inside a single
// read transaction, so it is the snapshot of one commit — a stepwise backup
// would restart at every commit of a busy ingest and might never finish. In
// WAL mode that read transaction does not block the writer (it only holds
// back checkpoints while it lasts). The copy is written to DEST.tmp, checked
// with PRAGMA quick_check, fsynced and renamed to DEST, so DEST is either the
// previous file or a complete, checked copy.
//
// Restore: stop the server, replace the database file with the backup and
// remove the old -wal and -shm files beside it, start the server.
#pragma once

#include <cstdint>
#include <string>

#include "core/result.h"

namespace servodrift::server {

struct BackupStats {
  std::int64_t pages = 0;
  std::int64_t bytes = 0;
  double seconds = 0;
};

// Errors: "sqlite_<name>" by storage/sqlite.h SqliteError ("sqlite_cantopen":
// cannot open the source or DEST.tmp; "sqlite_busy", ...: the copy failed),
// "backup_check_failed" (quick_check of the copy did not answer "ok"), "io"
// (cannot write or rename DEST).
core::Result<BackupStats> BackupDatabase(const std::string& source_path,
                                         const std::string& dest_path);

}  // namespace servodrift::server
