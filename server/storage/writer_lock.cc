// One writer per database file (see storage/writer_lock.h).
#include "storage/writer_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <utility>

#include "wire/json_util.h"

namespace servodrift::server {
namespace {

// The holder line of an open lock file ("" when unreadable or empty).
std::string ReadHolder(int fd) {
  char buf[512];
  const ssize_t n = pread(fd, buf, sizeof buf - 1, 0);
  if (n <= 0) return {};
  std::string s(buf, static_cast<std::size_t>(n));
  while (!s.empty() && (s.back() == '\n' || s.back() == '\0')) s.pop_back();
  return s;
}

}  // namespace

std::string WriterLock::LockPathOf(const std::string& db_path) {
  std::error_code ec;
  std::filesystem::path p = std::filesystem::weakly_canonical(db_path, ec);
  if (ec) p = std::filesystem::absolute(db_path, ec);
  return p.string() + "-writer.lock";
}

core::Result<WriterLock> WriterLock::Acquire(const std::string& db_path,
                                             const std::string& holder) {
  const std::string lock_path = LockPathOf(db_path);
  const int fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    return core::Error{core::ErrorCode::kIo,
                       "cannot create the writer lock " + lock_path + ": " + std::strerror(errno)};
  }
  WriterLock lock(fd);
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    if (err != EWOULDBLOCK) {
      return core::Error{core::ErrorCode::kIo,
                         "cannot lock " + lock_path + ": " + std::strerror(err)};
    }
    std::string who = ReadHolder(fd);
    if (who.empty()) who = "another process";
    return core::Error{core::ErrorCode::kDatabaseInUse,
                       "database " + db_path + " is already open for writing by " + who +
                           " (lock " + lock_path +
                           "); one writer per database: stop that process first (readers and "
                           "`servodrift backup` work beside it)"};
  }
  const std::string line = "pid " + std::to_string(::getpid()) + " (" + holder + ", since " +
                           UtcIso8601(static_cast<double>(std::time(nullptr))) + ")\n";
  // Best effort: the lock is what matters, the line only names the holder.
  if (::ftruncate(fd, 0) == 0) (void)!::pwrite(fd, line.data(), line.size(), 0);
  return lock;
}

WriterLock::WriterLock(WriterLock&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}

WriterLock& WriterLock::operator=(WriterLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

WriterLock::~WriterLock() {
  if (fd_ >= 0) ::close(fd_);  // closing the last descriptor releases flock
}

}  // namespace servodrift::server
