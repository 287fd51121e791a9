// core/estimate_delta.h: the difference of two independent estimates
// (core/METHOD.md §11).
#include "core/estimate_delta.h"

#include <cmath>
#include <limits>

namespace servodrift::core {
namespace {

bool UsableSe(const std::optional<double>& s) { return s && std::isfinite(*s) && *s >= 0; }

}  // namespace

EstimateDelta CompareEstimates(double ref_value, std::optional<double> ref_se, double value,
                               std::optional<double> se) {
  EstimateDelta d;
  const bool finite = std::isfinite(ref_value) && std::isfinite(value);
  d.delta = finite ? value - ref_value : std::numeric_limits<double>::quiet_NaN();
  if (!UsableSe(ref_se) || !UsableSe(se)) return d;
  // hypot: no overflow or underflow in the squares.
  const double combined = std::hypot(*ref_se, *se);
  if (!(combined > 0) || !std::isfinite(combined)) return d;
  d.se = combined;
  if (!finite) return d;
  d.z = d.delta / combined;
  d.p = std::erfc(std::abs(*d.z) / std::sqrt(2.0));
  return d;
}

}  // namespace servodrift::core
