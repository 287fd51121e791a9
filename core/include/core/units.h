// Physical constants and unit conversions (core/METHOD.md §1).
#pragma once

#include <numbers>

namespace servodrift::core {

// Earth rotation rate, rad/s (core/METHOD.md §1).
inline constexpr double kEarthRateRadPerS = 7.2921150e-5;
// One sidereal day, s (2π / ωe).
inline constexpr double kSiderealDayS = 2.0 * std::numbers::pi / kEarthRateRadPerS;

inline constexpr double kDegPerRad = 180.0 / std::numbers::pi;
inline constexpr double kRadPerDeg = std::numbers::pi / 180.0;
inline constexpr double kArcsecPerDeg = 3600.0;
inline constexpr double kSecondsPerHour = 3600.0;
inline constexpr double kSecondsPerDay = 86400.0;

// Earth rate in °/h (15.04107 °/h) and in rad/h (per hour, the unit of a1…b2).
inline constexpr double kEarthRateDegPerH = kEarthRateRadPerS * kDegPerRad * kSecondsPerHour;
inline constexpr double kEarthRatePerH = kEarthRateRadPerS * kSecondsPerHour;

// The paper's acceptance bar: 1e-4 °/h of random drift integrated over 24 h.
inline constexpr double kDefaultResidualStdLimitArcsec = 8.64;

}  // namespace servodrift::core
