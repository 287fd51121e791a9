// Corruption checks of the service database: `servodrift check` and the
// start-up check of `servodrift serve`. SQLite's PRAGMA quick_check (every
// page and b-tree, O(N)) or integrity_check (also every index entry against
// its row, slower), on a read-only connection, so they run beside a live
// server. A time budget bounds the start-up check: when it runs out the
// check stops, is reported incomplete, and the server starts anyway.
#pragma once

#include <chrono>
#include <string>
#include <vector>

#include "core/result.h"

namespace servodrift::server {

enum class CheckDepth { kQuick, kFull };

struct CheckReport {
  bool ok = false;                    // completed and found nothing
  bool completed = false;             // false: the time budget ran out first
  std::vector<std::string> problems;  // SQLite's lines, at most max_problems
  double seconds = 0;
};

// Checks the database at `path` (which must exist). `budget` ≤ 0: no limit.
// Errors: "sqlite_*" when it cannot be opened or read at all (a file that is
// not a database, a corrupt header).
core::Result<CheckReport> CheckDatabase(const std::string& path, CheckDepth depth,
                                        std::chrono::milliseconds budget = {},
                                        int max_problems = 100);

}  // namespace servodrift::server
