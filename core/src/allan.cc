// Overlapping Allan deviation and the noise terms read from it (IEEE Std
// 952-1997 Annex C; IEEE Std 528; W. J. Riley, "Handbook of Frequency
// Stability Analysis", NIST SP 1065, 2008).
#include "core/allan.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "chi_square.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr std::size_t kMinSamples = 8;
// A τ is reported only when at least this many overlapping second
// differences are free of gaps.
constexpr std::size_t kMinClusters = 8;
// ~68 % (±1σ) two-sided interval: Φ(−1) and Φ(+1).
constexpr double kOneSigmaLowerTail = 0.15865525393145707;
constexpr double kOneSigmaUpperTail = 0.84134474606854293;
// Bias instability from the flicker floor: σ_min = B·√(2 ln 2 / π) ≈ 0.664 B
// (IEEE Std 952 Annex C, Table C.1).
constexpr double kFlickerFloorFactor = 0.664;
// Log-log slope windows that identify the −1/2 (ARW) and +1/2 (RRW) regions.
constexpr double kArwSlopeMin = -0.75, kArwSlopeMax = -0.25;
constexpr double kRrwSlopeMin = 0.25, kRrwSlopeMax = 0.75;
// Samples this close (fraction of a bin) before a bin boundary belong to the
// next bin: absorbs the rounding of Unix-second timestamps (~2e-7 s).
constexpr double kBinBoundaryTol = 1e-4;
// BinUniform refuses grids larger than this (returns an empty series).
constexpr double kMaxBins = 1u << 28;

// Equivalent degrees of freedom of the overlapping Allan variance for white
// FM noise (Riley, NIST SP 1065 §5.3.3, "simple approximate formula"):
//   edf = [3(N−1)/(2m) − 2(N−2)/N] · 4m²/(4m²+5),
// N the number of phase points. With gaps, N is taken as clusters + 2m (the
// contiguous record that would give the same number of differences). Used
// for the interval whatever the dominant noise; for random-walk noise it
// overstates the edf (too-narrow interval) at large m.
double WhiteFmEdf(std::size_t clusters, std::size_t m) {
  const double n = static_cast<double>(clusters + 2 * m);
  const double md = static_cast<double>(m);
  const double edf =
      (3.0 * (n - 1.0) / (2.0 * md) - 2.0 * (n - 2.0) / n) * 4.0 * md * md / (4.0 * md * md + 5.0);
  return std::max(edf, 1.0);
}

// Local log-log slope d ln σ / d ln τ at each point (central differences,
// one-sided at the ends).
std::vector<double> LocalSlopes(const std::vector<AllanPoint>& p) {
  const std::size_t n = p.size();
  std::vector<double> slope(n, 0.0);
  if (n < 2) return slope;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t a = i == 0 ? 0 : i - 1;
    const std::size_t b = i + 1 == n ? n - 1 : i + 1;
    slope[i] =
        std::log(p[b].adev_deg_per_h / p[a].adev_deg_per_h) / std::log(p[b].tau_s / p[a].tau_s);
  }
  return slope;
}

// Among the runs of consecutive indices with candidate[i] true, the one with
// the largest total weight; empty if there is no candidate.
std::vector<std::size_t> HeaviestRun(const std::vector<bool>& candidate,
                                     const std::vector<double>& weight) {
  std::vector<std::size_t> best, run;
  double best_w = -1, run_w = 0;
  for (std::size_t i = 0; i <= candidate.size(); ++i) {
    if (i < candidate.size() && candidate[i]) {
      run.push_back(i);
      run_w += weight[i];
      continue;
    }
    if (!run.empty() && run_w > best_w) {
      best = run;
      best_w = run_w;
    }
    run.clear();
    run_w = 0;
  }
  return best;
}

// Weighted least squares of a fixed-slope line ln σ = ln C + s ln τ_h in log
// space: ln C = Σ w (ln σ − s ln τ_h) / Σ w (the weights are edf, ∝ the
// inverse variance of ln σ, which is ≈ 1/(2 edf)).
double FixedSlopeIntercept(const std::vector<AllanPoint>& p, const std::vector<double>& w,
                           const std::vector<std::size_t>& idx, double slope) {
  double num = 0, den = 0;
  for (std::size_t i : idx) {
    const double tau_h = p[i].tau_s / kSecondsPerHour;
    num += w[i] * (std::log(p[i].adev_deg_per_h) - slope * std::log(tau_h));
    den += w[i];
  }
  return std::exp(num / den);
}

}  // namespace

Result<AllanResult> OverlappingAllan(const std::vector<double>& rate_deg_per_h, double tau0_s) {
  if (!(tau0_s > 0.0) || !std::isfinite(tau0_s)) {
    return Error{"bad_interval", "Allan deviation: sample interval tau0 must be > 0 s, got " +
                                     std::to_string(tau0_s)};
  }
  const std::size_t n = rate_deg_per_h.size();
  if (n < kMinSamples) {
    return Error{"too_short", "Allan deviation needs at least " + std::to_string(kMinSamples) +
                                  " rate samples, got " + std::to_string(n)};
  }

  // Mean of the valid samples. Removing it changes no difference B − A below
  // but keeps the sliding sums small, so their rounding stays negligible.
  double sum = 0;
  std::size_t valid = 0;
  for (double y : rate_deg_per_h) {
    if (std::isfinite(y)) {
      sum += y;
      ++valid;
    }
  }
  const double mean = valid > 0 ? sum / static_cast<double>(valid) : 0.0;

  // σ²(τ) = Σ_k (x_{k+2m} − 2x_{k+m} + x_k)² / (2 τ² M), τ = mτ0, with the
  // phase x_k = τ0 Σ_{i<k} y_i (IEEE Std 952 Annex C, overlapping form), over
  // the M clusters k whose span y_k … y_{k+2m−1} has no missing sample.
  // The second difference equals τ0 (B_k − A_k) with the window sums
  // A_k = Σ_{i=k}^{k+m−1} y_i, B_k = Σ_{i=k+m}^{k+2m−1} y_i, so
  //   σ²(τ) = Σ_k (B_k − A_k)² / (2 m² M).
  // A, B and the count of missing samples in the span are slid along k: O(n)
  // per τ and no O(n) scratch arrays (on long records the page faults of
  // fresh arrays cost more than the arithmetic). Missing samples enter the
  // sums as 0 and mark their clusters invalid; the rounding of the sliding
  // sums grows like √n·ε·|y − ȳ|, far below the statistical error.
  const auto value = [&](std::size_t i) {
    const double y = rate_deg_per_h[i];
    return std::isfinite(y) ? y - mean : 0.0;
  };
  const auto missing = [&](std::size_t i) -> std::size_t {
    return std::isfinite(rate_deg_per_h[i]) ? 0 : 1;
  };
  AllanResult out;
  std::vector<double> edf;
  for (std::size_t m = 1; m <= n / 4; m *= 2) {
    double a = 0, b = 0;
    std::size_t bad = 0;
    for (std::size_t i = 0; i < m; ++i) {
      a += value(i);
      b += value(i + m);
      bad += missing(i) + missing(i + m);
    }
    double acc = 0;
    std::size_t clusters = 0;
    for (std::size_t k = 0;; ++k) {
      if (bad == 0) {
        const double d = b - a;
        acc += d * d;
        ++clusters;
      }
      if (k + 2 * m == n) break;
      const double mid = value(k + m);
      a += mid - value(k);
      b += value(k + 2 * m) - mid;
      bad += missing(k + 2 * m);
      bad -= missing(k);
    }
    if (clusters < kMinClusters) continue;
    const double tau = static_cast<double>(m) * tau0_s;
    const double md = static_cast<double>(m);
    const double adev = std::sqrt(acc / (2.0 * md * md * static_cast<double>(clusters)));
    const double nu = WhiteFmEdf(clusters, m);
    AllanPoint p;
    p.tau_s = tau;
    p.adev_deg_per_h = adev;
    // σ²·ν/σ̂² ~ χ²_ν: [σ̂ √(ν/χ²_{0.841,ν}), σ̂ √(ν/χ²_{0.159,ν})].
    p.ci_low_deg_per_h = adev * std::sqrt(nu / internal::ChiSquareQuantile(kOneSigmaUpperTail, nu));
    p.ci_high_deg_per_h =
        adev * std::sqrt(nu / internal::ChiSquareQuantile(kOneSigmaLowerTail, nu));
    p.clusters = clusters;
    out.points.push_back(p);
    edf.push_back(nu);
  }
  if (out.points.empty()) {
    return Error{"too_short", "Allan deviation: no averaging time has " +
                                  std::to_string(kMinClusters) +
                                  " gap-free clusters (record too short or too gapped)"};
  }
  const std::vector<AllanPoint>& p = out.points;
  const std::size_t np = p.size();

  // A curve of zeros (constant input) has no log-log structure to read.
  bool positive = true;
  for (const AllanPoint& q : p) positive = positive && q.adev_deg_per_h > 0.0;

  // Bias instability: the curve's minimum / 0.664, °/h, at its τ.
  std::size_t i_min = 0;
  for (std::size_t i = 1; i < np; ++i) {
    if (p[i].adev_deg_per_h < p[i_min].adev_deg_per_h) i_min = i;
  }
  out.bias_instability_deg_per_h = p[i_min].adev_deg_per_h / kFlickerFloorFactor;
  out.bias_instability_tau_s = p[i_min].tau_s;
  if (!positive) return out;

  const std::vector<double> slope = LocalSlopes(p);

  // Angle random walk: σ(τ) = N/√τ (τ in h, N in °/√h), fitted with slope
  // −1/2 to the heaviest run of points left of the minimum whose local slope
  // is in [−0.75, −0.25], i.e. N = σ(τ = 1 h) of that line. 0 when there is
  // no such region: reading N off a curve dominated by white angle noise
  // (slope −1) or bias instability would report a number that is not ARW.
  std::vector<bool> arw(np, false);
  for (std::size_t i = 0; i <= i_min; ++i) {
    arw[i] = slope[i] >= kArwSlopeMin && slope[i] <= kArwSlopeMax;
  }
  const std::vector<std::size_t> arw_run = HeaviestRun(arw, edf);
  out.arw_deg_per_sqrt_h = arw_run.empty() ? 0.0 : FixedSlopeIntercept(p, edf, arw_run, -0.5);

  // Rate random walk: σ(τ) = K √(τ/3) (τ in h, K in (°/h)/√h), fitted with
  // slope +1/2 to the heaviest run of points right of the minimum whose local
  // slope is in [0.25, 0.75] and which rise significantly above the minimum
  // (1σ interval above the minimum's); K = σ(3 h) of that line. 0 if none.
  std::vector<bool> rrw(np, false);
  for (std::size_t i = i_min + 1; i < np; ++i) {
    rrw[i] = slope[i] >= kRrwSlopeMin && slope[i] <= kRrwSlopeMax &&
             p[i].ci_low_deg_per_h > p[i_min].ci_high_deg_per_h;
  }
  const std::vector<std::size_t> rrw_run = HeaviestRun(rrw, edf);
  if (!rrw_run.empty()) {
    // K = C·√3 where C is the intercept of σ = C √τ_h.
    out.rrw_deg_per_h_per_sqrt_h = FixedSlopeIntercept(p, edf, rrw_run, 0.5) * std::sqrt(3.0);
  }
  return out;
}

std::vector<double> BinUniform(const std::vector<double>& t_s, const std::vector<double>& rate,
                               double tau0_s) {
  const std::size_t n = std::min(t_s.size(), rate.size());
  if (n == 0 || !(tau0_s > 0.0) || !std::isfinite(tau0_s) || !std::isfinite(t_s.front())) {
    return {};
  }
  // Bin k holds the samples with t in [t0 + kτ0, t0 + (k+1)τ0), t0 = t_s[0];
  // its value is their mean rate, NaN when it has none. Non-finite rates
  // count as missing.
  const double t0 = t_s.front();
  double span = 0;
  for (std::size_t i = n; i-- > 0;) {
    if (std::isfinite(t_s[i])) {
      span = t_s[i] - t0;
      break;
    }
  }
  const double bins_d = std::floor(span / tau0_s + kBinBoundaryTol) + 1.0;
  if (!(bins_d >= 1.0) || bins_d > kMaxBins) return {};
  const auto bins = static_cast<std::size_t>(bins_d);
  std::vector<double> sum(bins, 0.0);
  std::vector<std::size_t> count(bins, 0);
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(t_s[i]) || !std::isfinite(rate[i])) continue;
    const double pos = std::floor((t_s[i] - t0) / tau0_s + kBinBoundaryTol);
    if (pos < 0.0 || pos >= bins_d) continue;
    const auto k = static_cast<std::size_t>(pos);
    sum[k] += rate[i];
    ++count[k];
  }
  std::vector<double> out(bins);
  for (std::size_t k = 0; k < bins; ++k) {
    out[k] = count[k] > 0 ? sum[k] / static_cast<double>(count[k])
                          : std::numeric_limits<double>::quiet_NaN();
  }
  return out;
}

}  // namespace servodrift::core
