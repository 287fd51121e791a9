// GET /api/v1/gyros/{serial}/history: per coefficient of the stored fits,
// the gyro's campaign points, their run-to-run repeatability and aging trend
// (core/history.h, core/METHOD.md §8). A function of a StoreReader, so tests
// and benchmarks call it without the HTTP layer.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "core/history.h"
#include "core/result.h"

namespace servodrift::server {

class StoreReader;

struct GyroHistoryOptions {
  double alpha = 0.05;  // level of the tests; intervals at 1 − α
  // Aging alarm limits by coefficient key ("a0_deg_per_h", …), in its unit
  // (per 30 days for slopes), from the query: each given limit replaces the
  // gyro model's profile limit (reports/aging_limits.h) for that key.
  std::map<std::string, core::AgingLimits> limits;
};

// The coefficient keys, in the order the answer lists them: the drift
// coefficients, ωd, the day-3 residual std per axis and warmup_h, the
// settling time of the campaigns whose plan has warmup_h "auto" (the
// fit-window start it chose, SE 0.6 h: core/METHOD.md §9.4).
const std::vector<std::string>& GyroHistoryKeys();

// Options from the query parameters `alpha`, `slope_limit` and
// `jump_limit` (each `KEY:VALUE[,KEY:VALUE…]`, VALUE in the coefficient's
// unit, per 30 days for slopes). Error "bad_param" naming the parameter.
core::Result<GyroHistoryOptions> ParseGyroHistoryQuery(
    const std::map<std::string, std::string>& query);

// The history of `serial`: every finished run's final fit (the newest
// current, not stale, "ok" result of its "campaign" window, else its newest
// such manual fit; runs without one are listed under "skipped_runs") and its
// current "ok" rolling day-k fits as in-run estimates. Aging alarms: per
// coefficient the limits of the gyro model's acceptance profile ("aging",
// reports/aging_limits.h) with the query's `options.limits` in their place
// where given; each aging object's "limits" says the value and source
// ("profile" | "query" | "none") of both, and "alarms" lists every slope
// and jump over its limit. Error "not_found" for an unknown serial,
// "corrupt_limits" when the stored profile's aging limits do not parse,
// storage errors as returned by the reader.
// Not thread-safe on `reader` (one thread at a time, as StoreReader).
core::Result<nlohmann::json> GyroHistoryJson(StoreReader& reader, std::string_view serial,
                                             const GyroHistoryOptions& options);

}  // namespace servodrift::server
