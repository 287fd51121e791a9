// The angle unit at fit time (see campaigns/angle_unit.h).
#include "campaigns/angle_unit.h"

#include <cstdio>
#include <vector>

#include "reports/fit_format.h"

namespace servodrift::server {

std::optional<core::Warning> RadianWarning(const core::Series& samples, AngleUnit declared) {
  if (declared != AngleUnit::kDeg) return std::nullopt;
  const std::optional<RadianSigns> r = LooksLikeRadians(samples);
  if (!r) return std::nullopt;
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "the angles look like radians, not degrees: every |angle| ≤ π (largest %.3g), "
                "the day-scale range is %.3g / %.3g (inner / outer; a cone of up to 10° in "
                "radians) and the noise read as degrees is %.3g″ / %.3g″, below any servo-table "
                "encoder; if the feed sends radians, create the run with \"angle_unit\": \"rad\"",
                r->max_abs, r->range_x, r->range_y, r->noise_x_arcsec, r->noise_y_arcsec);
  return MakeInputWarning("angle_unit", buf);
}

void AddAngleUnitInput(nlohmann::json& stored, const core::Series& samples, AngleUnit declared) {
  stored["input"]["angle_unit"] = AngleUnitName(declared);
  std::optional<core::Warning> w = RadianWarning(samples, declared);
  if (!w) return;
  nlohmann::json& warnings = stored["warnings"];
  if (!warnings.is_array()) warnings = nlohmann::json::array();
  warnings.insert(warnings.begin(), WarningsToJson(std::vector<core::Warning>{*w}).at(0));
}

}  // namespace servodrift::server
