// QA sign-offs of a campaign's verdict (schema/0006_users_audit.sql,
// signoffs): accept or reject, with a reason, by a named actor. Append-only
// (triggers refuse UPDATE and DELETE): a new sign-off of the run supersedes
// the earlier ones, which stay; the newest is the run's current sign-off.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"
#include "storage/store.h"

namespace servodrift::server {

struct SignoffSpec {
  std::int64_t run_id = 0;
  // The fit signed off; nullopt: the run's current "campaign" window result
  // with status "ok".
  std::optional<std::int64_t> fit_id;
  std::string decision;  // "accept" | "reject"
  std::string reason;    // 1..4096 bytes, not only white space
  std::string actor, role;
  double at = 0;  // Unix seconds
};

struct SignoffRecord {
  std::int64_t id = 0;
  std::int64_t run_id = 0;
  std::int64_t fit_id = 0;
  std::string decision, reason, actor, role;
  std::string verdict;  // the fit's verdict.result when signed off ("unknown" if none)
  double at = 0;
};

inline constexpr std::size_t kMaxSignoffReasonBytes = 4096;

// Stores a sign-off. Errors: "not_found" (run; a fit_id that is not a fit of
// the run; no fit_id and no current ok campaign result), "invalid_argument"
// (decision, reason), sqlite_*.
core::Result<SignoffRecord> AddSignoff(Store& s, const SignoffSpec& spec);

// The run's sign-offs, oldest first ("not_found" is not an error: none).
core::Result<std::vector<SignoffRecord>> ListSignoffs(StoreReader& r, std::int64_t run_id);

// The newest sign-off of each of `run_ids` that has one.
core::Result<std::map<std::int64_t, SignoffRecord>> CurrentSignoffs(
    StoreReader& r, std::span<const std::int64_t> run_ids);

}  // namespace servodrift::server
