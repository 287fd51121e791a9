// Evaluation of a fitted model over the evaluation window (DOMAIN.md §4).
#include "core/evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "chi_square.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

// Two-sided 95 % interval of the standard deviation.
constexpr double kCiLowerTail = 0.025;
constexpr double kCiUpperTail = 0.975;

}  // namespace

DriftRateSeries ResidualRates(const Evaluation& e) {
  DriftRateSeries r;
  const std::size_t n = e.t_s.size();
  if (n < 2) return r;
  r.t_s.reserve(n - 1);
  r.x_deg_per_h.reserve(n - 1);
  r.y_deg_per_h.reserve(n - 1);
  for (std::size_t i = 1; i < n; ++i) {
    // arcsec / s → °/h: × 3600 s/h / 3600 ″/° = × 1.
    const double dt_s = e.t_s[i] - e.t_s[i - 1];
    r.t_s.push_back(0.5 * (e.t_s[i] + e.t_s[i - 1]));
    r.x_deg_per_h.push_back((e.inner_arcsec[i] - e.inner_arcsec[i - 1]) / dt_s);
    r.y_deg_per_h.push_back((e.outer_arcsec[i] - e.outer_arcsec[i - 1]) / dt_s);
  }
  return r;
}

Evaluation Evaluate(const ModelFit& fit, const Series& window) {
  Evaluation out;
  const std::size_t n = window.size();
  out.t_s = window.t_s;
  out.inner_arcsec.resize(n);
  out.outer_arcsec.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    // Residual = measured − nominal curve (degrees), reported in arcsec.
    const AnglePair nominal = EvaluateModel(fit, window.t_s[i]);
    out.inner_arcsec[i] = (window.theta_x_deg[i] - nominal.theta_x_deg) * kArcsecPerDeg;
    out.outer_arcsec[i] = (window.theta_y_deg[i] - nominal.theta_y_deg) * kArcsecPerDeg;
  }
  out.inner = ComputeResidualStats(out.inner_arcsec);
  out.outer = ComputeResidualStats(out.outer_arcsec);
  return out;
}

ResidualStats ComputeResidualStats(const std::vector<double>& r) {
  ResidualStats s;
  s.n = r.size();
  if (s.n == 0) return s;
  const double n = static_cast<double>(s.n);

  // Two-pass mean and variance with the compensating term of Chan, Golub &
  // LeVeque (1983): var = (Σd² − (Σd)²/n)/(n − 1), d = r − mean, where the
  // second term removes the rounding error of the first-pass mean.
  double sum = 0;
  for (double v : r) sum += v;
  const double mean = sum / n;
  double sum_d = 0, sum_d2 = 0, sum_lag = 0, max_abs = 0;
  for (std::size_t i = 0; i < s.n; ++i) {
    const double d = r[i] - mean;
    sum_d += d;
    sum_d2 += d * d;
    if (i + 1 < s.n) sum_lag += d * (r[i + 1] - mean);
    max_abs = std::max(max_abs, std::abs(r[i]));
  }
  s.mean_arcsec = mean + sum_d / n;
  s.max_abs_arcsec = max_abs;
  if (s.n < 2) {
    // One sample: no spread, no interval.
    s.n_effective = n;
    return s;
  }
  const double ss = std::max(0.0, sum_d2 - sum_d * sum_d / n);
  s.std_arcsec = std::sqrt(ss / (n - 1.0));

  // Lag-1 autocorrelation ρ = Σ d_i d_{i+1} / Σ d_i², and the effective
  // sample size of an AR(1) series n_eff = n (1 − ρ)/(1 + ρ) (e.g. Bretherton
  // et al., J. Climate 12, 1999, eq. 31), clamped to [2, n].
  const double rho = sum_d2 > 0 ? sum_lag / sum_d2 : 0.0;
  double n_eff = rho > -1.0 ? n * (1.0 - rho) / (1.0 + rho) : n;
  if (!std::isfinite(n_eff)) n_eff = n;
  s.n_effective = std::clamp(n_eff, 2.0, n);

  // 95 % interval of σ from (ν s²/σ²) ~ χ²_ν with ν = n_eff − 1:
  //   [s √(ν/χ²_{0.975,ν}), s √(ν/χ²_{0.025,ν})].
  const double nu = s.n_effective - 1.0;
  s.std_ci_low_arcsec =
      s.std_arcsec * std::sqrt(nu / internal::ChiSquareQuantile(kCiUpperTail, nu));
  s.std_ci_high_arcsec =
      s.std_arcsec * std::sqrt(nu / internal::ChiSquareQuantile(kCiLowerTail, nu));
  return s;
}

}  // namespace servodrift::core
