// Corruption checks of the service database (see server/db_check.h).
#include "storage/db_check.h"

#include <sqlite3.h>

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
  // The time budget: SQLite calls the handler every 1000 VM steps; a
  // non-zero answer interrupts the statement (SQLITE_INTERRUPT).
  struct Deadline {
    std::chrono::steady_clock::time_point at;
  } deadline{t0 + budget};
  if (budget.count() > 0) {
    sqlite3_progress_handler(
        db.handle(), 1000,
        [](void* p) {
          return std::chrono::steady_clock::now() >= static_cast<Deadline*>(p)->at ? 1 : 0;
        },
        &deadline);
  }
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
      if (row.error().code == "sqlite_interrupt") break;  // out of time
      return row.error();
    }
    if (!*row) {
      report.completed = true;
      break;
    }
    const std::string line(st.ColumnText(0));
    if (line != "ok") report.problems.push_back(line);
  }
  sqlite3_progress_handler(db.handle(), 0, nullptr, nullptr);
  report.ok = report.completed && report.problems.empty();
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return report;
}

}  // namespace servodrift::server
