// Aging alarm limits of an acceptance profile (reports/aging_limits.h).
#include "reports/aging_limits.h"

#include <cmath>
#include <string>

#include "reports/history_values.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

constexpr char kSlopeKey[] = "max_slope_per_30d";
constexpr char kJumpKey[] = "max_jump";

core::Error Invalid(const std::string& message) {
  return core::Error{core::ErrorCode::kInvalidArgument, message};
}

std::string CoefficientList() {
  std::string out;
  for (const HistoryCoefficient& c : HistoryCoefficients()) {
    if (!out.empty()) out += ", ";
    out += c.key;
  }
  return out;
}

}  // namespace

core::Result<AgingLimitsByKey> ParseAgingLimits(const json& aging) {
  AgingLimitsByKey out;
  if (aging.is_null()) return out;
  if (!aging.is_object()) {
    return Invalid(std::string("limits.aging must be an object {coefficient: {") + kSlopeKey +
                   ", " + kJumpKey + "}}");
  }
  for (auto it = aging.begin(); it != aging.end(); ++it) {
    const std::string path = "limits.aging." + it.key();
    if (FindHistoryCoefficient(it.key()) == nullptr) {
      return Invalid("unknown aging coefficient '" + it.key() +
                     "' in limits.aging; valid: " + CoefficientList());
    }
    if (!it->is_object()) {
      return Invalid(path + " must be an object with " + kSlopeKey + " and/or " + kJumpKey);
    }
    core::AgingLimits l;
    for (auto jt = it->begin(); jt != it->end(); ++jt) {
      const bool slope = jt.key() == kSlopeKey;
      if (!slope && jt.key() != kJumpKey) {
        return Invalid("unknown aging limit '" + jt.key() + "' in " + path +
                       "; valid: " + kSlopeKey + ", " + kJumpKey);
      }
      if (!jt->is_number() || !std::isfinite(jt->get<double>()) || jt->get<double>() < 0) {
        return Invalid(path + "." + jt.key() + " must be a number >= 0");
      }
      (slope ? l.max_abs_slope_per_30d : l.max_abs_jump) = jt->get<double>();
    }
    out[it.key()] = l;
  }
  return out;
}

core::Result<AgingLimitsByKey> ProfileAgingLimits(std::string_view limits_json) {
  const json j = json::parse(limits_json, nullptr, false);
  if (j.is_discarded() || !(j.is_object() || j.is_null())) {
    return core::Error{core::ErrorCode::kCorruptLimits, "the stored profile limits do not parse"};
  }
  if (!j.is_object() || !j.contains("aging")) return AgingLimitsByKey{};
  auto parsed = ParseAgingLimits(j["aging"]);
  if (!parsed) {
    return core::Error{core::ErrorCode::kCorruptLimits,
                       "the stored profile's aging limits: " + parsed.error().message};
  }
  return parsed;
}

core::AgingLimits MergeAgingLimits(const core::AgingLimits* profile, const core::AgingLimits* query,
                                   AgingLimitSources* sources) {
  core::AgingLimits out;
  AgingLimitSources src;
  if (profile != nullptr) {
    out = *profile;
    if (out.max_abs_slope_per_30d) src.slope = "profile";
    if (out.max_abs_jump) src.jump = "profile";
  }
  if (query != nullptr) {
    if (query->max_abs_slope_per_30d) {
      out.max_abs_slope_per_30d = query->max_abs_slope_per_30d;
      src.slope = "query";
    }
    if (query->max_abs_jump) {
      out.max_abs_jump = query->max_abs_jump;
      src.jump = "query";
    }
  }
  if (sources != nullptr) *sources = src;
  return out;
}

}  // namespace servodrift::server
