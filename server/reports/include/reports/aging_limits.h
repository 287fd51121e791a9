// Aging alarm limits of an acceptance profile (README "Acceptance
// profiles"): the profile's limits object may hold
//   "aging": {"<coefficient>": {"max_slope_per_30d": S, "max_jump": J}, ...}
// with <coefficient> a key of the gyro history (reports/history_values.h:
// a0_deg_per_h, …, warmup_h), S the largest allowed |aging slope| in the
// coefficient's unit per 30 days and J the largest allowed |change| between
// consecutive campaigns in its unit (core/METHOD.md §8.4). Either may be
// left out. The gyro history and the reports' history sections judge the
// gyro's trend with its model's profile; the history route's query
// parameters override it per limit. Pure; thread-safe.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "core/history.h"
#include "core/result.h"

namespace servodrift::server {

// By coefficient key.
using AgingLimitsByKey = std::map<std::string, core::AgingLimits>;

// The limits object's "aging" member (null: none). Error "invalid_argument"
// naming the path for a non-object, an unknown coefficient or limit key
// (listing the valid ones) or a value that is not a number ≥ 0.
core::Result<AgingLimitsByKey> ParseAgingLimits(const nlohmann::json& aging);

// The aging limits of a stored profile's limits JSON text (its "aging"
// member; none when it has none). Error "corrupt_limits" when the text does
// not parse or its aging member is invalid.
core::Result<AgingLimitsByKey> ProfileAgingLimits(std::string_view limits_json);

// Where a limit of an answer came from: "profile", "query" or "none".
struct AgingLimitSources {
  const char* slope = "none";
  const char* jump = "none";
};

// The limits of one coefficient: the profile's, each replaced by the
// query's where the query gives one.
core::AgingLimits MergeAgingLimits(const core::AgingLimits* profile, const core::AgingLimits* query,
                                   AgingLimitSources* sources);

}  // namespace servodrift::server
