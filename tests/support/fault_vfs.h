// A fault-injecting SQLite VFS for storage tests, in the manner of LevelDB's
// fault-injection Env and SQLite's own crash tests: it wraps the default VFS
// and can
//  * make the disk full: a write that would grow the main database or its WAL
//    fails with SQLITE_FULL (writes inside the file's size still succeed, as
//    on a real full disk);
//  * cut the power: after a chosen number of write/sync/truncate operations
//    (or at Freeze()) every later write, sync, truncate and delete is
//    silently dropped, as if the machine had stopped; Recover() then undoes,
//    in every file, what was written since that file's last sync — all of it,
//    or a random subset (a torn write: some unsynced writes reached the
//    platter, others did not) — and removes the WAL index (-shm), which is
//    shared memory, not durable state.
// Granularity: one xWrite call (SQLite writes whole pages and WAL frames),
// which matches the unix VFS's powersafe-overwrite assumption.
//
// Use: StoreOptions::vfs = FaultVfs::Get().name(). Thread-safe (the writer
// thread and the test thread both call in). Test-only; never linked into the
// product.
#pragma once

#include <sqlite3.h>
#include <unistd.h>

#include <cstdint>
#include <cstring>
#include <map>
#include <mutex>
#include <random>
#include <string>
#include <vector>

namespace servodrift::testing {

class FaultVfs {
 public:
  // The process's instance, registered (not as the default) on first use.
  static FaultVfs& Get() {
    static FaultVfs* vfs = new FaultVfs();  // never destroyed: SQLite keeps a pointer
    return *vfs;
  }

  const char* name() const { return "servodrift-fault"; }

  void SetDiskFull(bool full) {
    std::lock_guard lock(mu_);
    full_ = full;
  }

  // Cuts the power after `ops` more write/sync/truncate operations on
  // tracked files (0: at the next one).
  void CrashAfter(std::uint64_t ops) {
    std::lock_guard lock(mu_);
    crash_countdown_ = static_cast<std::int64_t>(ops);
  }
  void Freeze() {
    std::lock_guard lock(mu_);
    frozen_ = true;
  }
  bool frozen() const {
    std::lock_guard lock(mu_);
    return frozen_;
  }
  std::uint64_t ops() const {
    std::lock_guard lock(mu_);
    return ops_;
  }

  // After the power cut, with every connection to the files closed: undoes
  // the unsynced writes (each kept with probability keep_probability, drawn
  // from `rng`; 0 drops them all), removes *-shm files, powers on again.
  // Returns how many unsynced writes were undone.
  std::size_t Recover(std::mt19937_64& rng, double keep_probability = 0) {
    std::lock_guard lock(mu_);
    std::size_t undone = 0;
    std::bernoulli_distribution keep(keep_probability);
    for (auto& [path, state] : files_) {
      FILE* f = std::fopen(path.c_str(), "r+b");
      if (f == nullptr) {
        state.undo.clear();
        continue;
      }
      for (auto it = state.undo.rbegin(); it != state.undo.rend(); ++it) {
        if (keep_probability > 0 && keep(rng)) continue;
        const Undo& u = *it;
        if (!u.old_bytes.empty()) {
          std::fseek(f, static_cast<long>(u.offset), SEEK_SET);
          std::fwrite(u.old_bytes.data(), 1, u.old_bytes.size(), f);
        }
        std::fflush(f);
        if (::truncate(path.c_str(), static_cast<off_t>(u.old_size)) != 0) {
          // A file that cannot be truncated keeps its tail: still a state a
          // disk could be in after a crash.
        }
        ++undone;
      }
      std::fclose(f);
      state.undo.clear();
    }
    // The WAL index lives in <db>-shm, mapped by the unix VFS without xOpen.
    for (const auto& [path, state] : files_) std::remove((path + "-shm").c_str());
    files_.clear();
    frozen_ = false;
    crash_countdown_ = -1;
    return undone;
  }

 private:
  struct Undo {
    std::int64_t offset = 0;
    std::string old_bytes;  // content of [offset, offset + n) before, within old_size
    std::int64_t old_size = 0;
  };
  struct FileState {
    std::vector<Undo> undo;  // since the last sync, in order
  };
  struct File {
    sqlite3_file base;  // pMethods = our methods
    FaultVfs* owner;
    std::string* path;  // tracked main db / WAL; null for temp files
    bool grows_fail;    // main db or WAL: subject to the full disk
    sqlite3_file* real() { return reinterpret_cast<sqlite3_file*>(this + 1); }
  };

  FaultVfs() {
    base_ = sqlite3_vfs_find(nullptr);
    vfs_ = *base_;
    vfs_.iVersion = base_->iVersion;
    vfs_.szOsFile = static_cast<int>(sizeof(File)) + base_->szOsFile;
    vfs_.pNext = nullptr;
    vfs_.zName = "servodrift-fault";
    vfs_.pAppData = this;
    vfs_.xOpen = &FaultVfs::Open;
    vfs_.xDelete = &FaultVfs::Delete;
    methods_ = sqlite3_io_methods{};
    methods_.iVersion = 2;  // shm, no mmap: every write goes through xWrite
    methods_.xClose = &FaultVfs::Close;
    methods_.xRead = [](sqlite3_file* f, void* buf, int n, sqlite3_int64 off) {
      return Real(f)->pMethods->xRead(Real(f), buf, n, off);
    };
    methods_.xWrite = &FaultVfs::Write;
    methods_.xTruncate = &FaultVfs::Truncate;
    methods_.xSync = &FaultVfs::Sync;
    methods_.xFileSize = [](sqlite3_file* f, sqlite3_int64* size) {
      return Real(f)->pMethods->xFileSize(Real(f), size);
    };
    methods_.xLock = [](sqlite3_file* f, int l) { return Real(f)->pMethods->xLock(Real(f), l); };
    methods_.xUnlock = [](sqlite3_file* f, int l) {
      return Real(f)->pMethods->xUnlock(Real(f), l);
    };
    methods_.xCheckReservedLock = [](sqlite3_file* f, int* out) {
      return Real(f)->pMethods->xCheckReservedLock(Real(f), out);
    };
    methods_.xFileControl = [](sqlite3_file* f, int op, void* arg) {
      return Real(f)->pMethods->xFileControl(Real(f), op, arg);
    };
    methods_.xSectorSize = [](sqlite3_file* f) { return Real(f)->pMethods->xSectorSize(Real(f)); };
    methods_.xDeviceCharacteristics = [](sqlite3_file* f) {
      return Real(f)->pMethods->xDeviceCharacteristics(Real(f));
    };
    methods_.xShmMap = [](sqlite3_file* f, int page, int size, int extend, void volatile** p) {
      return Real(f)->pMethods->xShmMap(Real(f), page, size, extend, p);
    };
    methods_.xShmLock = [](sqlite3_file* f, int offset, int n, int flags) {
      return Real(f)->pMethods->xShmLock(Real(f), offset, n, flags);
    };
    methods_.xShmBarrier = [](sqlite3_file* f) { Real(f)->pMethods->xShmBarrier(Real(f)); };
    methods_.xShmUnmap = [](sqlite3_file* f, int del) {
      return Real(f)->pMethods->xShmUnmap(Real(f), del);
    };
    sqlite3_vfs_register(&vfs_, 0);
  }

  static FaultVfs* Self(sqlite3_vfs* v) { return static_cast<FaultVfs*>(v->pAppData); }
  static File* AsFile(sqlite3_file* f) { return reinterpret_cast<File*>(f); }
  static sqlite3_file* Real(sqlite3_file* f) { return AsFile(f)->real(); }

  // Counts one mutating operation; true when the power is off for it.
  bool PowerOff() {  // mu_ held
    if (frozen_) return true;
    ++ops_;
    if (crash_countdown_ >= 0 && crash_countdown_-- == 0) frozen_ = true;
    return frozen_;
  }

  static int Open(sqlite3_vfs* v, const char* name, sqlite3_file* f, int flags, int* out_flags) {
    FaultVfs* self = Self(v);
    File* file = AsFile(f);
    file->base.pMethods = nullptr;
    file->owner = self;
    file->path = nullptr;
    file->grows_fail = (flags & (SQLITE_OPEN_MAIN_DB | SQLITE_OPEN_WAL)) != 0;
    const int rc = self->base_->xOpen(self->base_, name, file->real(), flags, out_flags);
    if (rc != SQLITE_OK) return rc;
    file->base.pMethods = &self->methods_;
    if (name != nullptr) {
      std::lock_guard lock(self->mu_);
      file->path = new std::string(name);
      self->files_[*file->path];  // tracked from now on
    }
    return SQLITE_OK;
  }

  static int Delete(sqlite3_vfs* v, const char* name, int sync_dir) {
    FaultVfs* self = Self(v);
    {
      std::lock_guard lock(self->mu_);
      if (self->frozen_) return SQLITE_OK;  // the power is off: nothing happens
      self->files_.erase(name);
    }
    return self->base_->xDelete(self->base_, name, sync_dir);
  }

  static int Close(sqlite3_file* f) {
    File* file = AsFile(f);
    const int rc = Real(f)->pMethods != nullptr ? Real(f)->pMethods->xClose(Real(f)) : SQLITE_OK;
    delete file->path;
    file->path = nullptr;
    return rc;
  }

  static int Write(sqlite3_file* f, const void* buf, int n, sqlite3_int64 off) {
    File* file = AsFile(f);
    FaultVfs* self = file->owner;
    std::lock_guard lock(self->mu_);
    sqlite3_int64 size = 0;
    if (Real(f)->pMethods->xFileSize(Real(f), &size) != SQLITE_OK) size = 0;
    if (self->full_ && file->grows_fail && off + n > size) return SQLITE_FULL;
    if (file->path != nullptr) {
      if (self->PowerOff()) return SQLITE_OK;
      Undo u;
      u.offset = off;
      u.old_size = size;
      if (off < size) {
        u.old_bytes.resize(static_cast<std::size_t>(std::min<sqlite3_int64>(n, size - off)));
        Real(f)->pMethods->xRead(Real(f), u.old_bytes.data(), static_cast<int>(u.old_bytes.size()),
                                 off);
      }
      self->files_[*file->path].undo.push_back(std::move(u));
    }
    return Real(f)->pMethods->xWrite(Real(f), buf, n, off);
  }

  static int Truncate(sqlite3_file* f, sqlite3_int64 new_size) {
    File* file = AsFile(f);
    FaultVfs* self = file->owner;
    std::lock_guard lock(self->mu_);
    if (file->path != nullptr) {
      if (self->PowerOff()) return SQLITE_OK;
      sqlite3_int64 size = 0;
      Real(f)->pMethods->xFileSize(Real(f), &size);
      if (new_size < size) {
        Undo u;
        u.offset = new_size;
        u.old_size = size;
        u.old_bytes.resize(static_cast<std::size_t>(size - new_size));
        Real(f)->pMethods->xRead(Real(f), u.old_bytes.data(), static_cast<int>(u.old_bytes.size()),
                                 new_size);
        self->files_[*file->path].undo.push_back(std::move(u));
      }
    }
    return Real(f)->pMethods->xTruncate(Real(f), new_size);
  }

  static int Sync(sqlite3_file* f, int flags) {
    File* file = AsFile(f);
    FaultVfs* self = file->owner;
    {
      std::lock_guard lock(self->mu_);
      if (file->path != nullptr) {
        if (self->PowerOff()) return SQLITE_OK;
        self->files_[*file->path].undo.clear();  // durable from here on
      }
    }
    return Real(f)->pMethods->xSync(Real(f), flags);
  }

  sqlite3_vfs* base_;
  sqlite3_vfs vfs_;
  sqlite3_io_methods methods_;
  mutable std::mutex mu_;
  bool full_ = false;
  bool frozen_ = false;
  std::int64_t crash_countdown_ = -1;
  std::uint64_t ops_ = 0;
  std::map<std::string, FileState> files_;  // by path
};

}  // namespace servodrift::testing
