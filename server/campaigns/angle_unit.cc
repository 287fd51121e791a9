// The angle unit at fit time (see campaigns/angle_unit.h).
#include "campaigns/angle_unit.h"

#include <vector>

#include "reports/fit_format.h"

namespace servodrift::server {

std::optional<core::Warning> RadianWarning(const core::Series& samples, AngleUnit declared) {
  if (declared != AngleUnit::kDeg) return std::nullopt;
  return RadiansWarning(samples,
                        "if the feed sends radians, create the run with "
                        "\"angle_unit\": \"rad\"");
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
