// GET /api/v1/compare: two or more runs or gyros side by side — each
// member's decisive fit (coefficients with SEs, verdict), its angles, day-3
// residuals and Allan curves on time since the run's start, and a
// coefficient table with each member's delta against the first member (the
// reference), the delta's combined SE and z (core/estimate_delta.h,
// core/METHOD.md §11). A function of a StoreReader, so tests call it without
// the HTTP layer (as api/gyro_history.h).
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/result.h"

namespace servodrift::server {

class StoreReader;

inline constexpr std::size_t kCompareMinMembers = 2;
inline constexpr std::size_t kCompareMaxMembers = 8;
// Points per series at most (angles, residuals), whatever max_points asks.
inline constexpr int kCompareMaxPoints = 20000;

// One member as asked for: a run id, or a gyro serial (its latest run with a
// decisive fit).
struct CompareSelector {
  std::int64_t run_id = 0;  // set when gyro is empty
  std::string gyro;
};

struct CompareRequest {
  // The runs= ids in their order, then the gyros= serials in theirs; the
  // first is the reference.
  std::vector<CompareSelector> members;
  int max_points = 2000;  // per series, 2 … kCompareMaxPoints
};

// The coefficient keys of the table, in its order: a0_deg_per_h … b2_per_h,
// omega_d_rad_s, residual_std_inner_arcsec, residual_std_outer_arcsec.
const std::vector<std::string>& CompareCoefficientKeys();

// The members from the query: runs=ID,ID… (positive integers) and/or
// gyros=SERIAL,SERIAL… (comma-separated, so a serial holding a comma is
// named by a run id instead), kCompareMinMembers … kCompareMaxMembers in
// all; `max_points` (already parsed, ≥ 2) is capped at kCompareMaxPoints.
// Error "bad_param" naming the parameter and the item: an empty or
// malformed item, the same run id twice, too few or too many members.
core::Result<CompareRequest> ParseCompareQuery(const std::map<std::string, std::string>& query,
                                               int max_points);

// The comparison. A member's decisive fit is the run's current, not stale,
// "ok" result of its "campaign" window, else its newest such manual fit (as
// the gyro history, api/gyro_history.h); a run without one is a member with
// "fit": null and "fit_reason", its angles still shown. A gyro selects its
// newest run (by id; archived runs included, deleted ones not) that has a
// decisive fit. Errors: "not_found" naming the unknown or deleted run, the
// unknown serial, or the gyro without a fitted run; "bad_param" when two
// selectors name the same run; storage errors as the reader returns them.
// Not thread-safe on `reader` (one thread at a time, as StoreReader).
core::Result<nlohmann::json> CompareJson(StoreReader& reader, const CompareRequest& request);

}  // namespace servodrift::server
