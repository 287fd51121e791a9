// Overlapping Allan deviation, Greenhall EDF, lag-1 noise identification and
// the weighted least-squares noise-term fit (core/METHOD.md §7).
#include "core/allan.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <limits>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "chi_square.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr std::size_t kMinSamples = 8;
// A τ is reported only when at least this many overlapping second
// differences are free of gaps.
constexpr std::size_t kMinClusters = 8;
// Confidence of every interval (two-sided), core/METHOD.md §7.2.
constexpr double kConfidence = 0.95;
// Lag-1 noise identification needs this many averages (Riley & Greenhall;
// allantools' autocorr_noise_id refuses shorter series), §7.3.
constexpr std::size_t kMinNoiseIdAverages = 30;
// ... and differences at most this often (d_max = 2 for the Allan variance).
constexpr int kMaxNoiseIdDifferences = 2;
// The α range of the Allan variance's EDF (α + 2d > 1 with d = 2).
constexpr int kMinAlpha = -2, kMaxAlpha = 2;
// Greenhall's J_max: above it the basic sum is replaced by its asymptotic
// form (tables 2 and 3 of Greenhall & Riley 2003).
constexpr double kGreenhallJMax = 100;
// Noise-term rules, §7.5: a σ²-coefficient must be at least this many of its
// standard errors away from 0, and its term must carry at least this share of
// the fitted Allan variance at some τ of the curve.
constexpr double kMinTermSignificance = 2.0;
constexpr double kMinTermShare = 0.10;
constexpr int kMaxFitIterations = 20;
constexpr double kFitRelTol = 1e-6;
// Samples this close (fraction of a bin) before a bin boundary belong to the
// next bin: absorbs the rounding of Unix-second timestamps (~2e-7 s).
constexpr double kBinBoundaryTol = 1e-4;
// BinUniform refuses grids larger than this (returns an empty series).
constexpr double kMaxBins = 1u << 28;

// ---- Greenhall & Riley (2003) EDF, d = 2 (Allan), F = m, S = m ------------

// Generalised autocovariance of the phase for power-law noise α, eq. (7).
double Sw(double t, int alpha) {
  const double a = std::abs(t);
  switch (alpha) {
    case 2:
      return -a;
    case 1:
      return t == 0.0 ? 0.0 : t * t * std::log(a);
    case 0:
      return a * a * a;
    case -1:
      return t == 0.0 ? 0.0 : t * t * t * t * std::log(a);
    case -2:
      return a * a * a * a * a;
    case -3:
      return t == 0.0 ? 0.0 : std::pow(t, 6) * std::log(a);
    case -4:
      return std::pow(a, 7);
    default:
      return kNaN;
  }
}

// Eq. (8): the F-filtered kernel; F = ∞ is the limit sw(t, α + 2).
double Sx(double t, double f, int alpha) {
  if (std::isinf(f)) return Sw(t, alpha + 2);
  return f * f * (2.0 * Sw(t, alpha) - Sw(t - 1.0 / f, alpha) - Sw(t + 1.0 / f, alpha));
}

// Eq. (9) for d = 2: the second-difference kernel.
double Sz(double t, double f, int alpha) {
  return 6.0 * Sx(t, f, alpha) - 4.0 * Sx(t - 1.0, f, alpha) - 4.0 * Sx(t + 1.0, f, alpha) +
         Sx(t - 2.0, f, alpha) + Sx(t + 2.0, f, alpha);
}

// Eq. (10): the basic sum.
double BasicSum(double j_terms, double m_terms, double s, double f, int alpha) {
  const double z0 = Sz(0.0, f, alpha);
  const double zj = Sz(j_terms / s, f, alpha);
  double sum = z0 * z0 + (1.0 - j_terms / m_terms) * zj * zj;
  const auto jn = static_cast<int>(j_terms);
  for (int j = 1; j < jn; ++j) {
    const double z = Sz(j / s, f, alpha);
    sum += 2.0 * (1.0 - j / m_terms) * z * z;
  }
  return sum;
}

// Table 2 (d = 2 column): the asymptotic 1/edf ≈ (a0 − a1/r)/r.
std::array<double, 2> Table2(int alpha) {
  switch (alpha) {
    case 2:
      return {35.0 / 18.0, 1.0};
    case 1:
      return {790.0, 410.0};
    case 0:
      return {2.0 / 3.0, 1.0 / 3.0};
    case -1:
      return {0.852, 0.375};
    default:
      return {1.079, 0.368};  // α = −2
  }
}

// ---- lag-1 noise identification --------------------------------------------

// Riley & Greenhall's identification on a series of τ-averages x (NaN =
// missing): remove a linear trend, then difference until the lag-1
// autocorrelation r1 gives δ = r1/(1 + r1) < 0.25 (or d = 2);
// α = −round(2δ) − 2d. nullopt: fewer than 30 averages or a constant series.
// The detrended and differenced series are formed on the fly, not stored.
std::optional<int> NoiseIdOfAverages(const double* x, std::size_t len) {
  std::size_t valid = 0;
  double st = 0, sx = 0;
  for (std::size_t i = 0; i < len; ++i) {
    if (!std::isfinite(x[i])) continue;
    ++valid;
    st += static_cast<double>(i);
    sx += x[i];
  }
  if (valid < kMinNoiseIdAverages) return std::nullopt;
  const double tm = st / static_cast<double>(valid), xm = sx / static_cast<double>(valid);
  double stt = 0, stx = 0;
  for (std::size_t i = 0; i < len; ++i) {
    if (!std::isfinite(x[i])) continue;
    const double dt = static_cast<double>(i) - tm;
    stt += dt * dt;
    stx += dt * (x[i] - xm);
  }
  const double slope = stt > 0 ? stx / stt : 0.0;
  for (int d = 0;; ++d) {
    // u_i: the d-th difference of the detrended series, i < len − d.
    const auto u = [&](std::size_t i) {
      switch (d) {
        case 0:
          return x[i] - xm - slope * (static_cast<double>(i) - tm);
        case 1:
          return x[i + 1] - x[i] - slope;
        default:
          return x[i + 2] - 2.0 * x[i + 1] + x[i];
      }
    };
    const std::size_t n = len - static_cast<std::size_t>(d);
    double mu = 0;
    std::size_t count = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const double v = u(i);
      if (std::isfinite(v)) {
        mu += v;
        ++count;
      }
    }
    if (count < 2) return std::nullopt;
    mu /= static_cast<double>(count);
    double num = 0, den = 0;
    double prev = n > 0 ? u(0) - mu : kNaN;
    for (std::size_t i = 0; i < n; ++i) {
      const double a = prev;
      prev = i + 1 < n ? u(i + 1) - mu : kNaN;
      if (!std::isfinite(a)) continue;
      den += a * a;
      if (std::isfinite(prev)) num += a * prev;
    }
    if (!(den > 0.0)) return std::nullopt;
    const double r1 = num / den;
    const double delta = r1 / (1.0 + r1);
    if (delta < 0.25 || d >= kMaxNoiseIdDifferences) {
      // np.round and nearbyint both round half to even.
      return static_cast<int>(-std::nearbyint(2.0 * delta) - 2.0 * d);
    }
  }
}

// ---- the noise model --------------------------------------------------------

// σ²(τ) = Σ c_j f_j(τ), τ in hours, c = (Q², N², B², K², R²) in degrees and
// hours (IEEE Std 952-1997 Annex C), §7.4.
constexpr int kTerms = 5;
enum Term { kQ = 0, kN = 1, kB = 2, kK = 3, kR = 4 };
constexpr std::array<const char*, kTerms> kTermNames = {"white angle (quantisation) noise",
                                                        "angle random walk", "bias instability",
                                                        "rate random walk", "rate ramp"};
// The α a term's noise would give the τ where it dominates.
constexpr std::array<int, kTerms> kTermAlpha = {2, 0, -1, -2, -2};

double Basis(int j, double tau_h) {
  switch (j) {
    case kQ:
      return 3.0 / (tau_h * tau_h);
    case kN:
      return 1.0 / tau_h;
    case kB:
      return 2.0 * std::numbers::ln2 / std::numbers::pi;
    case kK:
      return tau_h / 3.0;
    default:
      return 0.5 * tau_h * tau_h;
  }
}

struct Coefficients {
  std::array<double, kTerms> c{};  // 0 outside the active set
  Eigen::MatrixXd cov;             // over the active set, in its order
  std::vector<int> active;
  double chi2 = 0;
  std::size_t iterations = 0;
};

// ---- correlation of the Allan-variance estimates across τ (§7.4) ----------
//
// σ̂²_i = Σ_k z_{i,k}² / (2 τ_i² M_i) with z_{i,k} = x_{k+2m_i} − 2x_{k+m_i} + x_k
// the phase (angle) second differences. For Gaussian noise with mean d_i of
// z (a rate ramp gives d_i = R τ_i²),
//   Cov(σ̂²_i, σ̂²_j) = Σ_k Σ_l [2 C_ij(l−k)² + 4 d_i d_j C_ij(l−k)] / (4 τ_i² τ_j² M_i M_j),
//   C_ij(h) = Σ_{p,q} a_p a_q R(h + q m_j − p m_i),  a = (1, −2, 1),
// R the generalised autocovariance of the phase of each noise term (time in
// samples τ0): Q² δ(t) (white angle), −N² τ0|t|/2 (white rate), (B²/2π)
// τ0² t² ln|t| (flicker rate), K² τ0³ |t|³/12 (rate random walk); terms are
// independent and add. For a single noise type the diagonal is the variance
// 2σ⁴/ν that Greenhall's ν describes; for a mixture it is the mixture's.

struct PointGeometry {
  double m = 0;         // averaging factor
  double clusters = 0;  // M
  double tau_h = 0;
};

// The smooth part of C_ij(h) (all terms but Q), h real (in samples).
double SmoothKernel(double t, const std::array<double, kTerms>& c, double tau0_h) {
  const double a = std::abs(t);
  double r = -0.5 * c[kN] * tau0_h * a + c[kK] * tau0_h * tau0_h * tau0_h * a * a * a / 12.0;
  if (c[kB] > 0.0 && a > 0.0)
    r += c[kB] / (2.0 * std::numbers::pi) * tau0_h * tau0_h * t * t * std::log(a);
  return r;
}

constexpr std::array<double, 3> kSecondDifference = {1.0, -2.0, 1.0};

double CrossSmooth(double h, const PointGeometry& pi, const PointGeometry& pj,
                   const std::array<double, kTerms>& c, double tau0_h) {
  double s = 0;
  for (int p = 0; p < 3; ++p) {
    for (int q = 0; q < 3; ++q) {
      s += kSecondDifference[p] * kSecondDifference[q] *
           SmoothKernel(h + q * pj.m - p * pi.m, c, tau0_h);
    }
  }
  return s;
}

// Number of pairs (k, l), 0 ≤ k < M_i, 0 ≤ l < M_j, with l − k = h.
double PairCount(double h, const PointGeometry& pi, const PointGeometry& pj) {
  return std::max(0.0, std::min(pi.clusters, pj.clusters - h) - std::max(0.0, -h));
}

// Cov(σ̂²_i, σ̂²_j) under the model c. The sum over integer lags h is split
// at the kernel's breakpoints (h = p m_i − q m_j) and the pair count's kinks;
// short pieces are summed term by term, long ones integrated by 8-point
// Gauss–Legendre with the trapezoid end correction (the kernels are
// polynomials of degree ≤ 3 between breakpoints, so this is near exact). The
// flicker term's tail beyond the breakpoints is integrated over geometric
// pieces out to 64 (m_i + m_j).
double ModelCovariance(const PointGeometry& pi, const PointGeometry& pj,
                       const std::array<double, kTerms>& c, double tau0_h) {
  const double di = std::sqrt(c[kR]) * pi.tau_h * pi.tau_h;
  const double dj = std::sqrt(c[kR]) * pj.tau_h * pj.tau_h;
  const auto f = [&](double h) {
    const double cs = CrossSmooth(h, pi, pj, c, tau0_h);
    return PairCount(h, pi, pj) * (2.0 * cs * cs + 4.0 * di * dj * cs);
  };
  std::vector<double> cut;
  for (int p = 0; p < 3; ++p) {
    for (int q = 0; q < 3; ++q) cut.push_back(p * pi.m - q * pj.m);
  }
  cut.push_back(0.0);
  cut.push_back(pj.clusters - pi.clusters);
  const double lo_support = -2.0 * pj.m, hi_support = 2.0 * pi.m;
  const double h_min = -(pi.clusters - 1), h_max = pj.clusters - 1;
  if (c[kB] > 0.0) {
    const double reach = 64.0 * (pi.m + pj.m);
    for (double step = pi.m + pj.m; step <= reach; step *= 2) {
      cut.push_back(lo_support - step);
      cut.push_back(hi_support + step);
    }
    cut.push_back(lo_support - reach);
    cut.push_back(hi_support + reach);
  }
  const double lo = std::max(h_min, c[kB] > 0.0 ? h_min : lo_support);
  const double hi = std::min(h_max, c[kB] > 0.0 ? h_max : hi_support);
  cut.push_back(lo);
  cut.push_back(hi + 1.0);
  std::sort(cut.begin(), cut.end());
  static constexpr std::array<double, 8> kNode = {
      -0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
      0.1834346424956498,  0.5255324099163290,  0.7966664774136267,  0.9602898564975363};
  static constexpr std::array<double, 8> kWeight = {
      0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
      0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763};
  constexpr double kExactSumLength = 16;
  double total = 0;
  for (std::size_t k = 0; k + 1 < cut.size(); ++k) {
    const double a = std::max(cut[k], lo), b = std::min(cut[k + 1], hi + 1.0);
    if (!(b > a)) continue;
    // Integers h in [a, b).
    const double first = std::ceil(a), end = std::ceil(b);
    if (end - first <= kExactSumLength) {
      for (double h = first; h < end; h += 1.0) total += f(h);
      continue;
    }
    // Σ_{h=first}^{end−1} f(h) ≈ ∫_first^{end} f − (f(end) − f(first))/2.
    const double mid = 0.5 * (first + end), half = 0.5 * (end - first);
    double integral = 0;
    for (std::size_t g = 0; g < kNode.size(); ++g)
      integral += kWeight[g] * f(mid + half * kNode[g]);
    total += half * integral - 0.5 * (f(end) - f(first));
  }
  // White angle noise: C^Q(h) = Q² Σ a_p a_q [h = p m_i − q m_j], exact.
  if (c[kQ] > 0.0) {
    std::array<std::pair<double, double>, 9> spikes;
    int ns = 0;
    for (int p = 0; p < 3; ++p) {
      for (int q = 0; q < 3; ++q) {
        const double h = p * pi.m - q * pj.m;
        const double w = c[kQ] * kSecondDifference[p] * kSecondDifference[q];
        int at = 0;
        while (at < ns && spikes[at].first != h) ++at;
        if (at == ns) spikes[ns++] = {h, 0.0};
        spikes[at].second += w;
      }
    }
    for (int s = 0; s < ns; ++s) {
      const auto [h, cq] = spikes[s];
      const double cs = CrossSmooth(h, pi, pj, c, tau0_h);
      total += PairCount(h, pi, pj) * (2.0 * (cq * cq + 2.0 * cq * cs) + 4.0 * di * dj * cq);
    }
  }
  return total / (4.0 * pi.tau_h * pi.tau_h * pj.tau_h * pj.tau_h * pi.clusters * pj.clusters);
}

// Non-negative generalised least squares of σ̂²_i on the basis. The first
// iteration weighs each point by its Greenhall EDF, V_ii = 2σ̂⁴_i/ν_i, V
// diagonal; the next ones use the covariance of the σ̂² under the model v
// fitted by the previous one (ModelCovariance), scaled to the observed
// level: V_ij = Cov_ij σ̂²_i σ̂²_j / (v_i v_j). Iteratively reweighted. The non-negativity is
// exact: every active set is tried (31 of them) and the best one whose free
// solution is positive wins.
Coefficients FitNoiseModel(const std::vector<double>& tau_h, const std::vector<double>& s2,
                           const std::vector<double>& edf, const std::vector<PointGeometry>& geo,
                           double tau0_h) {
  const auto n = static_cast<Eigen::Index>(tau_h.size());
  Coefficients best;
  std::vector<double> v = s2;
  bool have_model = false;
  for (int iter = 0; iter < kMaxFitIterations; ++iter) {
    Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(n, n);
    for (Eigen::Index i = 0; i < n; ++i) cov(i, i) = 2.0 * v[i] * v[i] / edf[i];
    if (have_model) {
      // The model's covariance, scaled down to the observed level where the
      // model is above it, so that a model inflated where it fits badly
      // cannot buy itself small weights.
      for (Eigen::Index i = 0; i < n; ++i) {
        for (Eigen::Index j = 0; j <= i; ++j) {
          cov(i, j) = cov(j, i) = ModelCovariance(geo[i], geo[j], best.c, tau0_h) *
                                  std::min(1.0, s2[i] / v[i]) * std::min(1.0, s2[j] / v[j]);
        }
      }
    }
    // Whiten with the Cholesky factor (a little ridge when ρ is near 1 at
    // every τ, as for pure white angle noise).
    Eigen::LLT<Eigen::MatrixXd> llt(cov);
    for (double ridge = 1e-10; llt.info() != Eigen::Success && ridge < 1; ridge *= 10) {
      Eigen::MatrixXd c2 = cov;
      for (Eigen::Index i = 0; i < n; ++i) c2(i, i) *= 1.0 + ridge;
      llt.compute(c2);
    }
    Eigen::MatrixXd a(n, kTerms);
    Eigen::VectorXd b(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      for (int j = 0; j < kTerms; ++j) a(i, j) = Basis(j, tau_h[i]);
      b(i) = s2[i];
    }
    a = llt.matrixL().solve(a);
    b = llt.matrixL().solve(b);
    Eigen::VectorXd scale = a.colwise().norm().transpose();
    for (int j = 0; j < kTerms; ++j) {
      if (!(scale(j) > 0)) scale(j) = 1;
      a.col(j) /= scale(j);
    }
    Coefficients round;
    round.chi2 = b.squaredNorm();  // the empty set
    for (unsigned mask = 1; mask < (1u << kTerms); ++mask) {
      const int k = std::popcount(mask);
      if (k > n) continue;
      std::vector<int> idx;
      for (int j = 0; j < kTerms; ++j) {
        if (mask & (1u << j)) idx.push_back(j);
      }
      Eigen::MatrixXd as(n, k);
      for (int q = 0; q < k; ++q) as.col(q) = a.col(idx[q]);
      Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(as);
      if (qr.rank() < k) continue;
      const Eigen::VectorXd x = qr.solve(b);
      if ((x.array() <= 0.0).any()) continue;
      const double cost = (as * x - b).squaredNorm();
      if (cost >= round.chi2) continue;
      round.chi2 = cost;
      round.active = idx;
      round.c.fill(0.0);
      const Eigen::MatrixXd inv = (as.transpose() * as).inverse();
      round.cov.resize(k, k);
      for (int p = 0; p < k; ++p) {
        round.c[idx[p]] = x(p) / scale(idx[p]);
        for (int q = 0; q < k; ++q) round.cov(p, q) = inv(p, q) / (scale(idx[p]) * scale(idx[q]));
      }
    }
    round.iterations = static_cast<std::size_t>(iter) + 1;
    // Reweight with the model; stop once it no longer moves.
    double change = 0;
    bool positive = true;
    std::vector<double> next(tau_h.size());
    for (std::size_t i = 0; i < tau_h.size(); ++i) {
      double model = 0;
      for (int j = 0; j < kTerms; ++j) model += round.c[j] * Basis(j, tau_h[i]);
      next[i] = model;
      positive = positive && model > 0.0;
      change = std::max(change, std::abs(model - v[i]) / std::max(model, v[i]));
    }
    best = std::move(round);
    if (!positive || (have_model && change < kFitRelTol)) break;
    have_model = true;
    v = std::move(next);
  }
  return best;
}

std::string Format(const char* fmt, double a, double b = 0) {
  char buf[160];
  std::snprintf(buf, sizeof buf, fmt, a, b);
  return buf;
}

}  // namespace

const char* NoiseIdSourceName(NoiseIdSource s) {
  return s == NoiseIdSource::kLag1Acf ? "lag1_acf" : "fitted_model";
}

double GreenhallEdf(int alpha, std::size_t m_factor, double n_phase) {
  if (alpha < kMinAlpha || alpha > kMaxAlpha || m_factor == 0) return kNaN;
  const auto m = static_cast<double>(m_factor);
  constexpr double d = 2;
  // L = m/F + m d, M = 1 + ⌊S (N − L)/m⌋, J = min(M, (d + 1) S), r = M/S.
  const double big_m = 1.0 + std::floor(m * (n_phase - 1.0 - 2.0 * m) / m);
  if (!(big_m >= 1.0)) return kNaN;
  const double j = std::min(big_m, (d + 1.0) * m);
  const double r = big_m / m;
  double inv = kNaN;
  if (alpha <= 0) {
    if (j <= kGreenhallJMax) {
      const double mp = m * (d + 1.0) <= kGreenhallJMax ? m : kInf;
      const double z0 = Sz(0.0, mp, alpha);
      inv = BasicSum(j, big_m, m, mp, alpha) / (z0 * z0 * big_m);
    } else if (r > d + 1.0) {
      const auto [a0, a1] = Table2(alpha);
      inv = (a0 - a1 / r) / r;
    } else {
      const double mp = kGreenhallJMax / r;
      const double z0 = Sz(0.0, kInf, alpha);
      inv = BasicSum(kGreenhallJMax, kGreenhallJMax, mp, kInf, alpha) / (z0 * z0 * kGreenhallJMax);
    }
  } else if (alpha == 1) {
    // Table 3 (d = 2): sz(0, m, 1) ≈ b0 + b1 ln m.
    constexpr double b0 = 15.23, b1 = 12.0;
    if (j <= kGreenhallJMax) {
      const double z0 = Sz(0.0, m, 1);
      inv = BasicSum(j, big_m, m, m, 1) / (z0 * z0 * big_m);
    } else if (r > d + 1.0) {
      const auto [a0, a1] = Table2(1);
      const double z0 = b0 + b1 * std::log(m);
      inv = (a0 - a1 / r) / (z0 * z0 * r);
    } else {
      const double mp = kGreenhallJMax / r;
      const double z0 = b0 + b1 * std::log(m);
      inv = BasicSum(kGreenhallJMax, kGreenhallJMax, mp, mp, 1) / (z0 * z0 * kGreenhallJMax);
    }
  } else {
    // α = 2: 1/edf = (a0 − a1/r)/M, a0 = C(4d, 2d)/C(2d, d)², a1 = d/2. The
    // paper's separate form for ⌈r⌉ ≤ d never arises on a gap-free octave
    // grid (m ≤ N/4 gives r > 2); a gapped curve uses this one too.
    const auto [a0, a1] = Table2(2);
    inv = (a0 - a1 / r) / big_m;
  }
  return inv > 0.0 ? 1.0 / inv : kNaN;
}

std::optional<int> Lag1NoiseId(const std::vector<double>& rate, std::size_t m) {
  if (m == 0) return std::nullopt;
  const std::size_t blocks = rate.size() / m;
  std::vector<double> x(blocks);
  for (std::size_t b = 0; b < blocks; ++b) {
    double sum = 0;
    for (std::size_t i = b * m; i < (b + 1) * m; ++i) sum += rate[i];  // NaN propagates
    x[b] = sum / static_cast<double>(m);
  }
  return NoiseIdOfAverages(x.data(), x.size());
}

Result<AllanResult> OverlappingAllan(const std::vector<double>& rate_deg_per_h, double tau0_s) {
  if (!(tau0_s > 0.0) || !std::isfinite(tau0_s)) {
    return Error{
        ErrorCode::kBadInterval,
        "Allan deviation: sample interval tau0 must be > 0 s, got " + std::to_string(tau0_s)};
  }
  const std::size_t n = rate_deg_per_h.size();
  if (n < kMinSamples) {
    return Error{ErrorCode::kTooShort, "Allan deviation needs at least " +
                                           std::to_string(kMinSamples) + " rate samples, got " +
                                           std::to_string(n)};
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
  const bool gap_free = valid == n;

  // σ²(τ) = Σ_k (x_{k+2m} − 2x_{k+m} + x_k)² / (2 τ² M), τ = mτ0, with the
  // phase x_k = τ0 Σ_{i<k} y_i (IEEE Std 952 Annex C, overlapping form), over
  // the M clusters k whose span y_k … y_{k+2m−1} has no missing sample.
  // The second difference equals τ0 (B_k − A_k) with the window sums
  // A_k = Σ_{i=k}^{k+m−1} y_i, B_k = Σ_{i=k+m}^{k+2m−1} y_i, so
  //   σ²(τ) = Σ_k (B_k − A_k)² / (2 m² M).
  // A, B and the count of missing samples in the span are slid along k: O(n)
  // per τ and no O(n) scratch arrays per τ (on long records the page faults
  // of fresh arrays cost more than the arithmetic). Missing samples enter the
  // sums as 0 and mark their clusters invalid; the rounding of the sliding
  // sums grows like √n·ε·|y − ȳ|, far below the statistical error.
  const auto value = [&](std::size_t i) {
    const double y = rate_deg_per_h[i];
    return std::isfinite(y) ? y - mean : 0.0;
  };
  const auto missing = [&](std::size_t i) -> std::size_t {
    return std::isfinite(rate_deg_per_h[i]) ? 0 : 1;
  };
  // Non-overlapping τ-averages for the noise identification (the input itself
  // at m = 1), halved in place from one octave to the next (NaN marks an
  // average with a missing sample).
  std::vector<double> averages;
  AllanResult out;
  out.confidence = kConfidence;
  std::vector<double> avar;
  std::vector<std::optional<int>> acf_alpha;
  std::size_t level = 1;  // averaging factor of `averages`
  for (std::size_t m = 1; m <= n / 4; m *= 2) {
    while (level < m) {
      const double* from = level == 1 ? rate_deg_per_h.data() : averages.data();
      const std::size_t half = (level == 1 ? n : averages.size()) / 2;
      if (level == 1) averages.resize(half);
      for (std::size_t j = 0; j < half; ++j) averages[j] = 0.5 * (from[2 * j] + from[2 * j + 1]);
      averages.resize(half);
      level *= 2;
    }
    double a = 0, b = 0;
    double acc = 0;
    std::size_t clusters = 0;
    if (gap_free) {
      // The same sums in the same order, without the missing-sample
      // bookkeeping: every value is y − ȳ and every cluster counts.
      const double* y = rate_deg_per_h.data();
      for (std::size_t i = 0; i < m; ++i) {
        a += y[i] - mean;
        b += y[i + m] - mean;
      }
      for (std::size_t k = 0;; ++k) {
        const double d = b - a;
        acc += d * d;
        if (k + 2 * m == n) break;
        const double mid = y[k + m] - mean;
        a += mid - (y[k] - mean);
        b += (y[k + 2 * m] - mean) - mid;
      }
      clusters = n - 2 * m + 1;
    } else {
      std::size_t bad = 0;
      for (std::size_t i = 0; i < m; ++i) {
        a += value(i);
        b += value(i + m);
        bad += missing(i) + missing(i + m);
      }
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
    }
    if (clusters < kMinClusters) continue;
    const double md = static_cast<double>(m);
    AllanPoint p;
    p.tau_s = md * tau0_s;
    avar.push_back(acc / (2.0 * md * md * static_cast<double>(clusters)));
    p.adev_deg_per_h = std::sqrt(avar.back());
    p.clusters = clusters;
    acf_alpha.push_back(m == 1 ? NoiseIdOfAverages(rate_deg_per_h.data(), n)
                               : NoiseIdOfAverages(averages.data(), averages.size()));
    out.points.push_back(p);
  }
  if (out.points.empty()) {
    return Error{ErrorCode::kTooShort, "Allan deviation: no averaging time has " +
                                           std::to_string(kMinClusters) +
                                           " gap-free clusters (record too short or too gapped)"};
  }
  std::vector<AllanPoint>& pts = out.points;
  const std::size_t np = pts.size();

  // Noise type per τ (§7.3): the lag-1 identification where it has enough
  // averages; elsewhere first the nearest identified τ's type, then, after a
  // first fit, the type of the model term that dominates σ²(τ) there.
  int fallback = 0;  // white rate noise when nothing could be identified
  for (std::size_t i = 0; i < np; ++i) {
    if (acf_alpha[i]) fallback = std::clamp(*acf_alpha[i], kMinAlpha, kMaxAlpha);
    pts[i].alpha = acf_alpha[i] ? std::clamp(*acf_alpha[i], kMinAlpha, kMaxAlpha) : fallback;
    pts[i].noise_id = acf_alpha[i] ? NoiseIdSource::kLag1Acf : NoiseIdSource::kFittedModel;
  }
  const auto set_edf = [&] {
    for (AllanPoint& p : pts) {
      const auto m = static_cast<std::size_t>(std::llround(p.tau_s / tau0_s));
      const double edf = GreenhallEdf(p.alpha, m, static_cast<double>(p.clusters + 2 * m));
      p.edf = std::isfinite(edf) ? std::max(edf, 1.0) : 1.0;
    }
  };
  set_edf();

  // Noise-term fit on the points with a positive variance.
  std::vector<double> tau_h, s2, edf;
  std::vector<PointGeometry> geo;
  std::vector<std::size_t> used;
  const double tau0_h = tau0_s / kSecondsPerHour;
  const auto collect = [&] {
    tau_h.clear(), s2.clear(), edf.clear(), geo.clear(), used.clear();
    for (std::size_t i = 0; i < np; ++i) {
      if (!(avar[i] > 0.0)) continue;
      tau_h.push_back(pts[i].tau_s / kSecondsPerHour);
      s2.push_back(avar[i]);
      edf.push_back(pts[i].edf);
      geo.push_back(
          {std::round(pts[i].tau_s / tau0_s), static_cast<double>(pts[i].clusters), tau_h.back()});
      used.push_back(i);
    }
  };
  collect();
  Coefficients fit;
  if (!used.empty()) {
    fit = FitNoiseModel(tau_h, s2, edf, geo, tau0_h);
    bool changed = false;
    for (std::size_t i = 0; i < np; ++i) {
      if (pts[i].noise_id != NoiseIdSource::kFittedModel) continue;
      const double th = pts[i].tau_s / kSecondsPerHour;
      int dom = -1;
      double best = 0;
      for (int j = 0; j < kTerms; ++j) {
        const double share = fit.c[j] * Basis(j, th);
        if (share > best) best = share, dom = j;
      }
      if (dom >= 0 && kTermAlpha[dom] != pts[i].alpha) {
        pts[i].alpha = kTermAlpha[dom];
        changed = true;
      }
    }
    if (changed) {
      set_edf();
      collect();
      fit = FitNoiseModel(tau_h, s2, edf, geo, tau0_h);
    }
  }

  // Intervals at the stated confidence: σ²ν/σ̂² ~ χ²_ν.
  const double lower_tail = 0.5 * (1.0 - kConfidence), upper_tail = 1.0 - lower_tail;
  for (AllanPoint& p : pts) {
    const double nu = p.edf;
    p.ci_low_deg_per_h =
        p.adev_deg_per_h * std::sqrt(nu / internal::ChiSquareQuantile(upper_tail, nu));
    p.ci_high_deg_per_h =
        p.adev_deg_per_h * std::sqrt(nu / internal::ChiSquareQuantile(lower_tail, nu));
  }

  // The curve's minimum, and whether it is inside the τ range (§7.5).
  std::size_t i_min = 0;
  for (std::size_t i = 1; i < np; ++i) {
    if (pts[i].adev_deg_per_h < pts[i_min].adev_deg_per_h) i_min = i;
  }
  const bool interior_min = np >= 3 && i_min > 0 && i_min + 1 < np;
  if (interior_min) out.bias_instability_tau_s = pts[i_min].tau_s;

  out.fit.points = used.size();
  out.fit.terms = fit.active.size();
  out.fit.chi2 = fit.chi2;
  out.fit.iterations = fit.iterations;

  // Each term: value = √c (× unit), SE by the delta method, or the reason it
  // is not reported.
  // A curve the model does not describe (χ² above its degrees of freedom)
  // widens every SE by the Birge ratio √(χ²/dof).
  const double dof =
      std::max(1.0, static_cast<double>(used.size()) - static_cast<double>(fit.active.size()));
  const double birge = std::sqrt(std::max(1.0, fit.chi2 / dof));
  std::array<NoiseTerm*, kTerms> terms = {&out.quantisation_arcsec, &out.arw_deg_per_sqrt_h,
                                          &out.bias_instability_deg_per_h,
                                          &out.rrw_deg_per_h_per_sqrt_h, &out.rate_ramp_deg_per_h2};
  const std::array<double, kTerms> unit = {kArcsecPerDeg, 1, 1, 1, 1};
  for (int j = 0; j < kTerms; ++j) {
    NoiseTerm& t = *terms[j];
    const std::string name = kTermNames[j];
    if (used.empty()) {
      t.reason = "the Allan deviation is zero at every τ (constant rate)";
      continue;
    }
    if (j == kB && !interior_min) {
      t.reason = i_min == 0 ? "the curve has no minimum inside the τ range (it rises from the "
                              "shortest τ): no flicker floor to read"
                            : "the curve has no minimum inside the τ range (it is still falling "
                              "at the longest τ): no flicker floor to read";
      continue;
    }
    const auto pos = std::find(fit.active.begin(), fit.active.end(), j);
    if (pos == fit.active.end()) {
      t.reason = "the non-negative fit puts the " + name +
                 " at 0: the curve shows none above the other terms";
      continue;
    }
    const auto q = static_cast<Eigen::Index>(pos - fit.active.begin());
    const double c = fit.c[j];
    const double se_c = std::sqrt(std::max(fit.cov(q, q), 0.0)) * birge;
    if (c < kMinTermSignificance * se_c) {
      // The σ²-coefficient within 2 SE of 0 ⇔ the term within 4 of its own
      // (delta-method) SEs.
      t.reason = "not significant: its Allan-variance coefficient " +
                 Format("%.3g ± %.3g", c, se_c) + " is less than 2 standard errors from 0";
      continue;
    }
    double share = 0;
    for (std::size_t i = 0; i < tau_h.size(); ++i) {
      double model = 0;
      for (int k = 0; k < kTerms; ++k) model += fit.c[k] * Basis(k, tau_h[i]);
      share = std::max(share, c * Basis(j, tau_h[i]) / model);
    }
    if (share < kMinTermShare) {
      t.reason = "outside the sensitivity of this τ range: at most " +
                 Format("%.0f %%", 100 * share) + " of the Allan variance at any τ";
      continue;
    }
    const double v = std::sqrt(c);
    t.value = v * unit[j];
    t.se = se_c / (2.0 * v) * unit[j];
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
  // Ascending times fill the bins in order: one pass, each bin summed in
  // sample order and written once (no per-bin sum and count arrays, whose
  // pages cost more than the arithmetic on a long record). A time out of
  // order falls through to the general pass below, with the same result.
  {
    std::vector<double> out;
    out.reserve(bins);
    double sum = 0;
    std::size_t count = 0;
    const auto close_until = [&](std::size_t k) {
      while (out.size() < k) {
        out.push_back(count > 0 ? sum / static_cast<double>(count)
                                : std::numeric_limits<double>::quiet_NaN());
        sum = 0;
        count = 0;
      }
    };
    bool in_order = true;
    for (std::size_t i = 0; i < n; ++i) {
      if (!std::isfinite(t_s[i]) || !std::isfinite(rate[i])) continue;
      const double pos = std::floor((t_s[i] - t0) / tau0_s + kBinBoundaryTol);
      if (pos < 0.0 || pos >= bins_d) continue;
      const auto k = static_cast<std::size_t>(pos);
      if (k < out.size()) {
        in_order = false;
        break;
      }
      close_until(k);
      sum += rate[i];
      ++count;
    }
    if (in_order) {
      close_until(bins);
      return out;
    }
  }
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
