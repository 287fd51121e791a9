// The difference of one coefficient between two campaigns (the comparison of
// runs and gyros, GET /api/v1/compare; core/METHOD.md §11). Pure, no I/O;
// thread-safe.
//
// Two estimates y_ref ± s_ref (the reference campaign) and y ± s of the same
// coefficient, unit U, from two different runs: their errors come from
// disjoint records, so they are taken as independent. Then
//   d   = y − y_ref                       (U)
//   SE  = sqrt(s_ref² + s²)               (U)
//   z   = d / SE                          (dimensionless)
//   p   = P(|Z| ≥ |z|) = erfc(|z| / √2)   (two-sided, Z ~ N(0, 1))
// z and p test "the two campaigns have the same value" against the in-run
// errors only: a run-to-run (turn-on) spread τ (§8) is not in SE, so for two
// turn-ons of one gyro |z| > 2 says "differ by more than their in-run
// errors", not "the gyro changed".
#pragma once

#include <optional>

namespace servodrift::core {

struct EstimateDelta {
  double delta = 0;          // y − y_ref, U; NaN when either value is not finite
  std::optional<double> se;  // sqrt(s_ref² + s²), U: both SEs finite and ≥ 0, sum > 0
  std::optional<double> z;   // delta / se, when se is set and delta finite
  std::optional<double> p;   // two-sided normal p-value of z, when z is set
};

// The delta of `value` (SE `se`, nullopt when unknown) against the reference
// `ref_value` (SE `ref_se`). A negative or non-finite SE counts as unknown;
// two zero SEs give no SE (and no z).
EstimateDelta CompareEstimates(double ref_value, std::optional<double> ref_se, double value,
                               std::optional<double> se);

}  // namespace servodrift::core
