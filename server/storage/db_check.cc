// Corruption checks of the service database (see storage/db_check.h).
#include "storage/db_check.h"

#include <sqlite3.h>

#include <condition_variable>
#include <mutex>
#include <thread>
#include <utility>

#include "storage/sqlite.h"

namespace servodrift::server {

core::Result<CheckReport> CheckDatabase(const std::string& path, CheckDepth depth,
                                        std::chrono::milliseconds budget, int max_problems) {
  const auto t0 = std::chrono::steady_clock::now();
  DatabaseOptions o;
  o.read_only = true;
  o.create = false;
  auto opened = Database::Open(path, o);
  if (!opened) return opened.error();
  Database db = std::move(opened).value();
  // The time budget: a watchdog interrupts the check (sqlite3_interrupt is
  // safe from another thread; the b-tree walk of quick_check is one VM step,
  // so a progress handler would not be called inside it).
  std::mutex mu;
  std::condition_variable cv;
  bool finished = false;
  std::thread watchdog;
  if (budget.count() > 0) {
    watchdog = std::thread([&] {
      std::unique_lock lock(mu);
      if (!cv.wait_for(lock, budget, [&] { return finished; })) sqlite3_interrupt(db.handle());
    });
  }
  struct StopWatchdog {
    std::mutex& mu;
    std::condition_variable& cv;
    bool& finished;
    std::thread& t;
    ~StopWatchdog() {
      {
        std::lock_guard lock(mu);
        finished = true;
      }
      cv.notify_all();
      if (t.joinable()) t.join();
    }
  } stop{mu, cv, finished, watchdog};
  const std::string sql =
      std::string(depth == CheckDepth::kFull ? "PRAGMA integrity_check(" : "PRAGMA quick_check(") +
      std::to_string(max_problems) + ")";
  auto prepared = db.Prepare(sql);
  if (!prepared) return prepared.error();
  Statement st = std::move(prepared).value();
  CheckReport report;
  for (;;) {
    auto row = st.Step();
    if (!row) {
      if (row.error().code == core::ErrorCode::kSqliteInterrupt) break;  // out of time
      return row.error();
    }
    if (!*row) {
      report.completed = true;
      break;
    }
    const std::string line(st.ColumnText(0));
    if (line != "ok") report.problems.push_back(line);
  }
  report.ok = report.completed && report.problems.empty();
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return report;
}

}  // namespace servodrift::server
