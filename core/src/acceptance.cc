// Acceptance against a gyro model's limits (core/METHOD.md §5.3).
#include "core/acceptance.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

namespace servodrift::core {
namespace {

// Coverage factor of the ±k·SE interval used for trends and drift constants
// (≈ 95 % for a normal estimate). The SEs are those of the identified noise
// model (core/METHOD.md §4.2), so the interval holds the random drift's
// contribution, not only the white noise's.
constexpr double kSeCoverage = 2.0;

// Pass when the whole interval is within the limit, fail when wholly above
// it, marginal when the limit lies inside (or the interval is not a number).
Verdict Classify(double low, double high, double limit) {
  if (high <= limit) return Verdict::kPass;
  if (low > limit) return Verdict::kFail;
  return Verdict::kMarginal;
}

Verdict Worse(Verdict a, Verdict b) { return static_cast<int>(a) >= static_cast<int>(b) ? a : b; }

// Check of a residual standard deviation against its limit, using the 95 %
// interval of ResidualStats (the law of s² under the residuals' own noise
// model, core/METHOD.md §5.2). Fewer than 2 residuals cannot show
// the std is within the limit: marginal.
Check StdCheck(std::string name, const ResidualStats& s, double limit) {
  Check c;
  c.name = std::move(name);
  c.value = s.std_arcsec;
  c.low = s.std_ci_low_arcsec;
  c.high = s.std_ci_high_arcsec;
  c.limit = limit;
  c.verdict = s.n < 2 ? Verdict::kMarginal : Classify(c.low, c.high, limit);
  return c;
}

// Check of |value| against a limit, from the interval value ± 2·SE mapped
// through |·|: [min |v ± 2se|, max |v ± 2se|], with low = 0 when the interval
// contains zero.
Check AbsCheck(std::string name, const Estimate& e, double limit) {
  const double half = kSeCoverage * std::abs(e.se);
  const double lo = e.value - half;
  const double hi = e.value + half;
  Check c;
  c.name = std::move(name);
  c.value = std::abs(e.value);
  c.low = (lo <= 0.0 && hi >= 0.0) ? 0.0 : std::min(std::abs(lo), std::abs(hi));
  c.high = std::max(std::abs(lo), std::abs(hi));
  c.limit = limit;
  c.verdict = Classify(c.low, c.high, limit);
  return c;
}

}  // namespace

const char* VerdictName(Verdict v) {
  switch (v) {
    case Verdict::kPass:
      return "pass";
    case Verdict::kMarginal:
      return "marginal";
    case Verdict::kFail:
      return "fail";
  }
  return "marginal";
}

Acceptance Judge(const Limits& limits, const Evaluation& eval, const ModelFit& fit,
                 const DriftFit* drift) {
  Acceptance a;
  a.checks.push_back(
      StdCheck("residual_std_inner_arcsec", eval.inner, limits.residual_std_inner_arcsec));
  a.checks.push_back(
      StdCheck("residual_std_outer_arcsec", eval.outer, limits.residual_std_outer_arcsec));
  if (limits.trend_inner_abs_deg_per_h) {
    a.checks.push_back(AbsCheck("trend_inner_abs_deg_per_h", fit.inner.trend_deg_per_h,
                                *limits.trend_inner_abs_deg_per_h));
  }
  if (limits.trend_outer_abs_deg_per_h) {
    a.checks.push_back(AbsCheck("trend_outer_abs_deg_per_h", fit.outer.trend_deg_per_h,
                                *limits.trend_outer_abs_deg_per_h));
  }
  // Drift-constant limits need a drift fit; without one the check cannot be
  // confirmed and is recorded as marginal (value and interval 0), never
  // silently dropped.
  const auto drift_check = [&](const char* name, const Estimate* e, double limit) {
    if (e != nullptr) return AbsCheck(name, *e, limit);
    Check c;
    c.name = name;
    c.limit = limit;
    c.verdict = Verdict::kMarginal;
    return c;
  };
  if (limits.a0_abs_deg_per_h) {
    a.checks.push_back(drift_check("a0_abs_deg_per_h",
                                   drift != nullptr ? &drift->a0_deg_per_h : nullptr,
                                   *limits.a0_abs_deg_per_h));
  }
  if (limits.b0_abs_deg_per_h) {
    a.checks.push_back(drift_check("b0_abs_deg_per_h",
                                   drift != nullptr ? &drift->b0_deg_per_h : nullptr,
                                   *limits.b0_abs_deg_per_h));
  }
  a.verdict = Verdict::kPass;
  for (const Check& c : a.checks) a.verdict = Worse(a.verdict, c.verdict);
  return a;
}

}  // namespace servodrift::core
