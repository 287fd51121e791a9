// One writer per database file: an advisory lock held by the process that
// writes it (Store::Open takes it), so that a second `serve` on the same file
// refuses to start instead of interleaving its writes with the first one's.
//
// Why not SQLite's own locking: SQLite takes its write lock per transaction,
// so two processes may both write, one transaction at a time — and the Store
// keeps each run's tail block in memory between transactions, which is only
// correct while it is the sole writer. PRAGMA locking_mode=EXCLUSIVE would
// keep the lock, but in WAL mode it also shuts out every reader process
// (`servodrift backup`, read-only tools). So the writer holds flock(2) on a
// sidecar file `<database>-writer.lock` for its whole life; readers do not
// touch it. The kernel drops the lock when the process exits, kill -9
// included, so a crash never leaves a stale lock. The file holds a line
// naming the holder (pid, what it is, since when) for the error message.
#pragma once

#include <string>

#include "core/result.h"

namespace servodrift::server {

class WriterLock {
 public:
  // Takes the lock for `db_path` (the path is made canonical first, so that
  // two spellings of one file share the lock). `holder` describes this
  // process for a later contender ("servodrift serve"). Errors:
  // "database_in_use" naming the file and the holder; "io" when the lock
  // file cannot be created.
  static core::Result<WriterLock> Acquire(const std::string& db_path, const std::string& holder);

  // The lock file of `db_path`: "<canonical path>-writer.lock".
  static std::string LockPathOf(const std::string& db_path);

  WriterLock() = default;
  WriterLock(WriterLock&& other) noexcept;
  WriterLock& operator=(WriterLock&& other) noexcept;
  WriterLock(const WriterLock&) = delete;
  WriterLock& operator=(const WriterLock&) = delete;
  ~WriterLock();  // releases

  bool held() const { return fd_ >= 0; }

 private:
  explicit WriterLock(int fd) : fd_(fd) {}
  int fd_ = -1;
};

}  // namespace servodrift::server
