// Online backup of the service database (see storage/backup.h).
#include "storage/backup.h"

#include <fcntl.h>
#include <sqlite3.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "storage/sqlite.h"

namespace servodrift::server {
namespace {

struct DbCloser {
  void operator()(sqlite3* db) const { sqlite3_close_v2(db); }
};
using DbPtr = std::unique_ptr<sqlite3, DbCloser>;

// The one SQLite error mapping (storage/sqlite.h SqliteError: "sqlite_cantopen",
// "sqlite_busy", ...), with the connection's message when there is one.
core::Error BackupError(sqlite3* db, int rc, const std::string& what) {
  return SqliteError(rc, what + ": " + (db != nullptr ? sqlite3_errmsg(db) : sqlite3_errstr(rc)));
}

core::Result<DbPtr> Open(const std::string& path, int flags) {
  sqlite3* raw = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &raw, flags, nullptr);
  DbPtr db(raw);
  if (rc != SQLITE_OK) return BackupError(raw, rc, "cannot open " + path);
  sqlite3_busy_timeout(raw, 10'000);
  return db;
}

bool FsyncPath(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  ::close(fd);
  return ok;
}

}  // namespace

core::Result<BackupStats> BackupDatabase(const std::string& source_path,
                                         const std::string& dest_path) {
  const auto t0 = std::chrono::steady_clock::now();
  auto src = Open(source_path, SQLITE_OPEN_READONLY);
  if (!src) return src.error();
  const std::string tmp = dest_path + ".tmp";
  std::error_code ec;
  std::filesystem::remove(tmp, ec);
  BackupStats stats;
  {
    auto dst = Open(tmp, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE);
    if (!dst) return dst.error();
    sqlite3_backup* b = sqlite3_backup_init(dst->get(), "main", src->get(), "main");
    if (b == nullptr) {
      return BackupError(dst->get(), sqlite3_errcode(dst->get()), "backup of " + source_path);
    }
    int rc = SQLITE_OK;
    // One step copies every page in one read transaction (one snapshot);
    // retried while the source is locked (e.g. a checkpoint in progress).
    for (int attempt = 0; attempt < 100; ++attempt) {
      rc = sqlite3_backup_step(b, -1);
      if (rc != SQLITE_BUSY && rc != SQLITE_LOCKED) break;
      sqlite3_sleep(50);
    }
    stats.pages = sqlite3_backup_pagecount(b);
    sqlite3_backup_finish(b);
    if (rc != SQLITE_DONE) {
      std::filesystem::remove(tmp, ec);
      return BackupError(nullptr, rc, "backup of " + source_path);
    }
    // The copy keeps the source's journal mode (WAL); make it one file.
    sqlite3_exec(dst->get(), "PRAGMA journal_mode=DELETE", nullptr, nullptr, nullptr);
    sqlite3_stmt* st = nullptr;
    std::string check;
    if (sqlite3_prepare_v2(dst->get(), "PRAGMA quick_check", -1, &st, nullptr) == SQLITE_OK &&
        sqlite3_step(st) == SQLITE_ROW) {
      check = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
    }
    sqlite3_finalize(st);
    if (check != "ok") {
      std::filesystem::remove(tmp, ec);
      return core::Error{core::ErrorCode::kBackupCheckFailed, "quick_check of the copy: " + check};
    }
  }
  if (!FsyncPath(tmp)) return core::Error{core::ErrorCode::kIo, "cannot fsync " + tmp};
  std::filesystem::rename(tmp, dest_path, ec);
  if (ec)
    return core::Error{core::ErrorCode::kIo,
                       "cannot rename " + tmp + " to " + dest_path + ": " + ec.message()};
  const std::filesystem::path parent = std::filesystem::path(dest_path).parent_path();
  FsyncPath(parent.empty() ? "." : parent.string());
  stats.bytes = static_cast<std::int64_t>(std::filesystem::file_size(dest_path, ec));
  stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return stats;
}

}  // namespace servodrift::server
