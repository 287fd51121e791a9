// The storage room's private statement helpers, shared by the .cc files that
// implement Store and StoreReader (store.cc, store_lifecycle.cc). Not a public
// header: it lives beside the sources, outside include/.
#pragma once

#include <utility>

#include "storage/sqlite.h"

// A cached statement of `db` for `sql` in `var`, or return its error.
#define SD_TRY_STMT(var, db, sql)            \
  auto var##_r = (db).Cached(sql);           \
  if (!var##_r.ok()) return var##_r.error(); \
  CachedStatement var = std::move(var##_r).value()

// Evaluates a Status/Result expression and returns its error, if any.
#define SD_TRY(expr)                     \
  do {                                   \
    auto sd_s = (expr);                  \
    if (!sd_s.ok()) return sd_s.error(); \
  } while (0)
