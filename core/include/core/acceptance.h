// Acceptance against a gyro model's limits (core/METHOD.md §5.3).
//
// Verdict per check: pass when the estimate's whole confidence interval is
// inside the limit, fail when it is wholly outside, marginal when the limit
// lies inside the interval. The run's verdict is the worst of its checks.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "core/evaluation.h"
#include "core/identification.h"

namespace servodrift::core {

enum class Verdict { kPass, kMarginal, kFail };
const char* VerdictName(Verdict v);  // "pass" / "marginal" / "fail"

struct Limits {
  double residual_std_inner_arcsec = 8.64;
  double residual_std_outer_arcsec = 8.64;
  std::optional<double> trend_inner_abs_deg_per_h;  // |α1| limit
  std::optional<double> trend_outer_abs_deg_per_h;  // |β1| limit
  std::optional<double> a0_abs_deg_per_h;
  std::optional<double> b0_abs_deg_per_h;
};

struct Check {
  std::string name;  // e.g. "residual_std_inner_arcsec"
  double value = 0;  // the estimate
  double low = 0;    // its confidence interval
  double high = 0;
  double limit = 0;  // upper bound on |value|
  Verdict verdict = Verdict::kPass;
};

struct Acceptance {
  Verdict verdict = Verdict::kPass;
  std::vector<Check> checks;
  // Why the verdict is what it is beyond the checks (a cause named by the
  // robustness stages, core/METHOD.md §6.5); empty for a clean record.
  std::vector<std::string> reasons;
};

// Judges residual stds (CI from ResidualStats) and, where limits are set, the
// trends (±2 SE) and drift constants (±2 SE), every interval from the noise
// model identified from the record (core/METHOD.md §4, §5.3).
Acceptance Judge(const Limits& limits, const Evaluation& eval, const ModelFit& fit,
                 const DriftFit* drift);

}  // namespace servodrift::core
