// The angle unit of a run at fit time. A run's samples arrive in its angle
// unit (RunSpec::angle_unit: deg, rad or arcsec) and are stored in degrees
// (Store::InsertSamples converts them); what a fit still checks is that a run
// declared in degrees does not look like radians, as `servodrift fit` does.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>

#include "core/series.h"
#include "core/warnings.h"
#include "wire/csv.h"

namespace servodrift::server {

// The "angle_unit" warning for samples of a run declared in degrees that look
// like radians (LooksLikeRadians, wire/csv.h: every |angle| ≤ π, each axis
// spanning ≤ 0.35, the quieter axis's noise below 0.1″); nullopt for any
// other unit or when a sign is missing. A warning, never a conversion.
std::optional<core::Warning> RadianWarning(const core::Series& samples, AngleUnit declared);

// Adds to a stored fit result `"input": {"angle_unit"}` (the run's declared
// unit, as `servodrift fit` reports the unit it read) and, first in
// "warnings", the RadianWarning of the window's samples if any.
void AddAngleUnitInput(nlohmann::json& stored, const core::Series& samples, AngleUnit declared);

}  // namespace servodrift::server
