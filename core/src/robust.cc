// Detectors of glitches, level shifts, warm-up transients and left-over
// structure (core/METHOD.md §6).
#include "core/robust.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numbers>

#include "core/units.h"
#include "core/window.h"

namespace servodrift::core {
namespace {

// 1.4826 · MAD estimates σ of a normal sample (Rousseeuw & Croux 1993).
constexpr double kMadToSigma = 1.482602218505602;
// At most this many values enter a MAD (a strided subsample beyond).
constexpr std::size_t kMadMaxValues = 50000;
// Floor of the glitch threshold, σ (core/METHOD.md §6.1).
constexpr double kGlitchMinSigma = 5;
// Bin widths of the generalised-least-squares tests (core/METHOD.md §6.3–6.4).
constexpr double kTransientBinS = 1800;
constexpr double kHarmonicBinS = 900;
// Time constants searched for a warm-up transient, hours.
constexpr double kTauMinH = 0.5, kTauMaxH = 24;
constexpr int kTauSteps = 40;

// Robust σ of v: 1.4826 · median |v − median v| over a strided subsample.
double RobustScale(const std::vector<double>& v) {
  if (v.empty()) return 0;
  const std::size_t stride = std::max<std::size_t>(1, v.size() / kMadMaxValues);
  std::vector<double> w;
  w.reserve(v.size() / stride + 1);
  for (std::size_t i = 0; i < v.size(); i += stride) w.push_back(v[i]);
  const auto mid = w.begin() + static_cast<std::ptrdiff_t>(w.size() / 2);
  std::nth_element(w.begin(), mid, w.end());
  const double med = *mid;
  for (double& x : w) x = std::abs(x - med);
  std::nth_element(w.begin(), mid, w.end());
  return kMadToSigma * *mid;
}

// Bin means of r over uniform bins of width bin_s from t.front(): the mean
// time, mean value and count of each non-empty bin.
struct BinMeans {
  std::vector<double> t, m, n;
};
BinMeans MeanBins(const std::vector<double>& t_s, const std::vector<double>& r, double bin_s) {
  BinMeans b;
  if (t_s.empty()) return b;
  const double t0 = t_s.front();
  const auto k_max = static_cast<std::size_t>((t_s.back() - t0) / bin_s) + 1;
  std::vector<double> st(k_max, 0), sr(k_max, 0), sn(k_max, 0);
  for (std::size_t i = 0; i < t_s.size(); ++i) {
    const auto k = std::min(k_max - 1, static_cast<std::size_t>((t_s[i] - t0) / bin_s));
    st[k] += t_s[i];
    sr[k] += r[i];
    sn[k] += 1;
  }
  for (std::size_t k = 0; k < k_max; ++k) {
    if (sn[k] == 0) continue;
    b.t.push_back(st[k] / sn[k]);
    b.m.push_back(sr[k] / sn[k]);
    b.n.push_back(sn[k]);
  }
  return b;
}

// Covariance of bin means under `noise`:
//   Σ_kl = w²/n_k δ_kl + q·(min(t_k, t_l) − t_0),
// q = N²/3600 + 2 (σ_gm/3600)² τ_gm  (arcsec²/s): angle random walk plus the
// long-lag diffusion of the integrated Gauss–Markov rate (core/METHOD.md §6.3),
// the latter only when with_gm.
Eigen::MatrixXd BinCovariance(const BinMeans& b, const AxisNoise& noise, bool with_gm) {
  const auto k = static_cast<Eigen::Index>(b.t.size());
  const double w2 = noise.white_arcsec * noise.white_arcsec;
  const double gm = noise.gm_sigma_arcsec_per_h / kSecondsPerHour;
  const double q = noise.arw_arcsec_per_sqrt_h * noise.arw_arcsec_per_sqrt_h / kSecondsPerHour +
                   (with_gm ? 2 * gm * gm * noise.gm_tau_s : 0.0);
  Eigen::MatrixXd s(k, k);
  double diag_max = 0;
  for (Eigen::Index i = 0; i < k; ++i) {
    for (Eigen::Index j = 0; j < k; ++j) {
      s(i, j) = q * (std::min(b.t[static_cast<std::size_t>(i)], b.t[static_cast<std::size_t>(j)]) -
                     b.t.front());
    }
    s(i, i) += w2 / b.n[static_cast<std::size_t>(i)];
    diag_max = std::max(diag_max, s(i, i));
  }
  // A floor keeps the covariance positive definite when the noise model is
  // null.
  s.diagonal().array() += 1e-9 * std::max(diag_max, 1e-12);
  return s;
}

// White noise w plus a random walk whose level comes from the robust spread
// of second differences of the bin means, Var(m_{k+1} − 2m_k + m_{k−1}) =
// w²(1/n_{k+1} + 4/n_k + 1/n_{k−1}) + q·B (a walk of diffusion q, bins of
// width B): a transient or a harmonic of the cone frequency moves these
// differences little or in a few bins only, which the MAD ignores, while a
// walk identified from the same residuals would absorb them. Only bins
// before walk_until enter (the extrapolation error after the fit window is
// a growing oscillation, not noise). No Gauss–Markov term: on one record a
// decaying transient and a Gauss–Markov drift of similar τ are the same
// shape (core/METHOD.md §6.3).
AxisNoise RobustWalk(const BinMeans& b, double white_arcsec, double walk_until_unix_s,
                     double bin_s) {
  AxisNoise walk;
  walk.white_arcsec = white_arcsec;
  std::vector<double> d;
  double white_part = 0;
  const double w2 = white_arcsec * white_arcsec;
  for (std::size_t i = 1; i + 1 < b.m.size() && b.t[i + 1] < walk_until_unix_s; ++i) {
    d.push_back(b.m[i + 1] - 2 * b.m[i] + b.m[i - 1]);
    white_part += w2 * (1 / b.n[i + 1] + 4 / b.n[i] + 1 / b.n[i - 1]);
  }
  if (d.empty()) return walk;
  const double sd = RobustScale(d);
  white_part /= static_cast<double>(d.size());
  const double q = std::max(0.0, sd * sd - white_part) / bin_s;
  walk.arw_arcsec_per_sqrt_h = std::sqrt(q * kSecondsPerHour);
  return walk;
}

// Covariance of bin means of the correlated part of `noise` (arcsec²),
// started at the first bin (its initial state is the curve's offset):
//   walk: q (min(t_k, t_l) − t_first),  q = N²/3600 arcsec²/s;
//   Gauss–Markov rate (σ in arcsec/s, τ), integrated from t_first,
//     s² τ² (u/τ + v/τ − |u − v|/τ − 1 + e^{−u/τ} + e^{−v/τ} − e^{−|u−v|/τ}),
//     u, v = t_k, t_l − t_first;
// times cos ωd (t_k − t_l) when `rotated` (cone coordinates: a rate
// disturbance reaches the angles through the oscillator, core/METHOD.md
// §4.2; exact for the walk, first order in ωd τ for the Gauss–Markov term).
Eigen::MatrixXd CorrelatedShape(const BinMeans& b, const AxisNoise& noise, double omega_d_rad_s,
                                bool rotated) {
  const auto k = static_cast<Eigen::Index>(b.t.size());
  const double q = noise.arw_arcsec_per_sqrt_h * noise.arw_arcsec_per_sqrt_h / kSecondsPerHour;
  const double s = noise.gm_sigma_arcsec_per_h / kSecondsPerHour;
  const double tau = noise.gm_tau_s;
  const bool gm = s > 0 && tau > 0;
  Eigen::MatrixXd c(k, k);
  for (Eigen::Index i = 0; i < k; ++i) {
    const double u = b.t[static_cast<std::size_t>(i)] - b.t.front();
    for (Eigen::Index j = 0; j <= i; ++j) {
      const double v = b.t[static_cast<std::size_t>(j)] - b.t.front();
      double x = q * std::min(u, v);
      if (gm) {
        const double d = std::abs(u - v);
        x += s * s * tau * tau *
             ((u + v - d) / tau - 1 + std::exp(-u / tau) + std::exp(-v / tau) - std::exp(-d / tau));
      }
      if (rotated) x *= std::cos(omega_d_rad_s * (u - v));
      c(i, j) = c(j, i) = x;
    }
  }
  return c;
}

// The shape of the profiled tests: the axis's own identified correlated
// noise, plus the other axis's when rotated (a rate disturbance reaches both
// angles through the oscillator; one axis's larger white noise can hide it
// from its own identification, core/METHOD.md §4.1 step 7).
Eigen::MatrixXd Shape(const BinMeans& b, const AxisNoise& noise, double omega_d_rad_s, bool rotated,
                      const AxisNoise* other) {
  Eigen::MatrixXd c = CorrelatedShape(b, noise, omega_d_rad_s, rotated);
  if (rotated && other != nullptr) c += CorrelatedShape(b, *other, omega_d_rad_s, rotated);
  return c;
}

// Scales λ of the identified correlated noise searched by the profile
// likelihood (core/METHOD.md §6.3): 0 and 2^j, j = −8 … 0 (the identified level
// is an upper bound: a transient can only have inflated it).
constexpr int kLambdaMinLog2 = -8, kLambdaMaxLog2 = 0;

// The generalised-least-squares test of the columns x1 (each tried alone,
// or all together when `together`) against x0, with the noise of the bin
// means Σ(λ) = base + λ·shape and λ profiled out: for every λ the Gaussian
// log-likelihood −½(SSR + log det Σ) with the regression coefficients at
// their GLS values, maximised over λ under H0 (x0) and under H1 (x0 and the
// column); the statistic is twice the difference of the maxima. `best`
// receives the index of the winning column and its coefficients.
struct ProfiledTest {
  double chi2 = 0;
  int column = -1;
  Eigen::VectorXd beta;
};
ProfiledTest ProfiledLikelihoodRatio(const Eigen::MatrixXd& base, const Eigen::MatrixXd& shape,
                                     const Eigen::MatrixXd& x0,
                                     const std::vector<Eigen::MatrixXd>& x1,
                                     const Eigen::VectorXd& y) {
  ProfiledTest out;
  const bool with_shape = shape.size() > 0 && shape.cwiseAbs().maxCoeff() > 0;
  double best0 = -std::numeric_limits<double>::infinity();
  double best1 = best0;
  for (int e = kLambdaMinLog2 - 1; e <= kLambdaMaxLog2; ++e) {
    if (!with_shape && e >= kLambdaMinLog2) break;
    const double lambda = e < kLambdaMinLog2 ? 0.0 : std::ldexp(1.0, e);
    Eigen::MatrixXd s = base;
    if (lambda > 0) s += lambda * shape;
    const Eigen::LLT<Eigen::MatrixXd> llt(s);
    if (llt.info() != Eigen::Success) continue;
    const Eigen::MatrixXd l = llt.matrixL();
    const double logdet = 2 * l.diagonal().array().log().sum();
    const auto lt = l.triangularView<Eigen::Lower>();
    const Eigen::MatrixXd x0w = lt.solve(x0);
    const Eigen::VectorXd yw = lt.solve(y);
    const Eigen::VectorXd b0 = x0w.colPivHouseholderQr().solve(yw);
    best0 = std::max(best0, -0.5 * ((yw - x0w * b0).squaredNorm() + logdet));
    for (std::size_t c = 0; c < x1.size(); ++c) {
      Eigen::MatrixXd xw(x0.rows(), x0.cols() + x1[c].cols());
      xw.leftCols(x0.cols()) = x0w;
      xw.rightCols(x1[c].cols()) = lt.solve(x1[c]);
      const Eigen::VectorXd b1 = xw.colPivHouseholderQr().solve(yw);
      const double ll = -0.5 * ((yw - xw * b1).squaredNorm() + logdet);
      if (ll > best1) {
        best1 = ll;
        out.column = static_cast<int>(c);
        out.beta = b1;
      }
    }
  }
  if (out.column >= 0) out.chi2 = std::max(0.0, 2 * (best1 - best0));
  return out;
}

}  // namespace

const char* AxisName(Axis a) { return a == Axis::kInner ? "inner" : "outer"; }

double TwoSidedNormalQuantile(double p) {
  // Bisection on erfc(z/√2) = p, z in [0, 40].
  double lo = 0, hi = 40;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (std::erfc(mid / std::numbers::sqrt2) > p) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  return 0.5 * (lo + hi);
}

GlitchScan DetectGlitches(const Series& s, std::size_t begin, std::size_t end,
                          double nominal_interval_s, const RobustOptions& opt) {
  GlitchScan scan;
  end = std::min(end, s.size());
  if (end < begin + 5) return scan;
  const double max_step = kGapFactor * std::max(nominal_interval_s, 0.0);
  // Per sample i: the departures from each neighbour after removing the
  // local slope v = (x_{i+2} − x_{i−2}) / (t_{i+2} − t_{i−2}):
  //   e1 = x_i − x_{i−1} − v (t_i − t_{i−1}),  e2 = x_i − x_{i+1} − v (t_i − t_{i+1}).
  const auto departures = [&](const std::vector<double>& x, std::size_t i, double* e1, double* e2) {
    const double v = (x[i + 2] - x[i - 2]) / (s.t_s[i + 2] - s.t_s[i - 2]);
    *e1 = (x[i] - x[i - 1] - v * (s.t_s[i] - s.t_s[i - 1])) * kArcsecPerDeg;
    *e2 = (x[i] - x[i + 1] - v * (s.t_s[i] - s.t_s[i + 1])) * kArcsecPerDeg;
  };
  const auto testable = [&](std::size_t i) {
    if (max_step <= 0) return true;
    for (std::size_t j = i - 2; j < i + 2; ++j) {
      if (s.t_s[j + 1] - s.t_s[j] > max_step) return false;
    }
    return true;
  };
  // Testable samples (not next to a gap), counted first for the threshold.
  std::vector<char> ok(end - begin, 0);
  for (std::size_t i = begin + 2; i + 2 < end; ++i) {
    if (testable(i)) {
      ok[i - begin] = 1;
      ++scan.tested;
    }
  }
  if (scan.tested == 0) return scan;
  // Bonferroni: P(|Z| > k) = α / m over m = 2 axes × tested samples.
  scan.threshold_sigma =
      std::max(kGlitchMinSigma,
               TwoSidedNormalQuantile(opt.false_alarm / (2.0 * static_cast<double>(scan.tested))));
  const std::size_t stride = std::max<std::size_t>(1, scan.tested / kMadMaxValues);
  std::vector<double> sample;
  sample.reserve(scan.tested / stride + 1);
  for (Axis axis : {Axis::kInner, Axis::kOuter}) {
    const std::vector<double>& x = axis == Axis::kInner ? s.theta_x_deg : s.theta_y_deg;
    double e1 = 0, e2 = 0;
    // Scale from a strided subsample of e1.
    sample.clear();
    std::size_t seen = 0;
    for (std::size_t i = begin + 2; i + 2 < end; ++i) {
      if (!ok[i - begin] || seen++ % stride != 0) continue;
      departures(x, i, &e1, &e2);
      sample.push_back(e1);
    }
    const double scale = RobustScale(sample);
    (axis == Axis::kInner ? scan.scale_inner_arcsec : scan.scale_outer_arcsec) = scale;
    const double limit = scan.threshold_sigma * std::max(scale, 1e-9);
    for (std::size_t i = begin + 2; i + 2 < end; ++i) {
      if (!ok[i - begin]) continue;
      departures(x, i, &e1, &e2);
      if (std::abs(e1) <= limit || std::abs(e2) <= limit || (e1 > 0) != (e2 > 0)) continue;
      scan.glitches.push_back({i, s.t_s[i], axis, 0.5 * (e1 + e2)});
    }
  }
  std::sort(scan.glitches.begin(), scan.glitches.end(), [](const Glitch& a, const Glitch& b) {
    return a.index != b.index ? a.index < b.index : a.axis < b.axis;
  });
  return scan;
}

double MeasureJump(const std::vector<double>& t_s, const std::vector<double>& r, double t_step,
                   double block) {
  const auto at = [&](double t) {
    return static_cast<std::size_t>(std::lower_bound(t_s.begin(), t_s.end(), t) - t_s.begin());
  };
  const std::size_t a = at(t_step - block), m = at(t_step), b = at(t_step + block);
  if (m <= a || b <= m) return 0;
  double before = 0, after = 0;
  for (std::size_t i = a; i < m; ++i) before += r[i];
  for (std::size_t i = m; i < b; ++i) after += r[i];
  return after / static_cast<double>(b - m) - before / static_cast<double>(m - a);
}

std::vector<LevelShift> DetectLevelShifts(const std::vector<double>& t_s,
                                          const std::vector<double>& r, Axis axis,
                                          const RobustOptions& opt) {
  std::vector<LevelShift> out;
  const int w = opt.shift_block_bins;
  if (t_s.size() < 4 || w < 1) return out;
  const double b = opt.shift_bin_s;
  const double t0 = t_s.front();
  const auto k_max = static_cast<std::size_t>((t_s.back() - t0) / b) + 1;
  if (k_max < static_cast<std::size_t>(4 * w)) return out;
  std::vector<double> sr(k_max, 0), sn(k_max, 0);
  for (std::size_t i = 0; i < t_s.size(); ++i) {
    const auto k = std::min(k_max - 1, static_cast<std::size_t>((t_s[i] - t0) / b));
    sr[k] += r[i];
    sn[k] += 1;
  }
  // Prefix sums; D_j = (mean(bins j … j+w−1) − mean(bins j−w … j−1)) /
  // √(1/n1 + 1/n2), n1, n2 the samples of the two blocks.
  std::vector<double> pr(k_max + 1, 0), pn(k_max + 1, 0);
  for (std::size_t k = 0; k < k_max; ++k) {
    pr[k + 1] = pr[k] + sr[k];
    pn[k + 1] = pn[k] + sn[k];
  }
  const auto uw = static_cast<std::size_t>(w);
  std::vector<double> d(k_max + 1, 0);
  std::vector<char> valid(k_max + 1, 0);
  std::vector<double> dv;
  for (std::size_t j = uw; j + uw <= k_max; ++j) {
    const double n1 = pn[j] - pn[j - uw], n2 = pn[j + uw] - pn[j];
    if (n1 < 1 || n2 < 1) continue;
    // Standardised by √(1/n1 + 1/n2): blocks thinned by gaps weigh less.
    d[j] = ((pr[j + uw] - pr[j]) / n2 - (pr[j] - pr[j - uw]) / n1) / std::sqrt(1 / n1 + 1 / n2);
    valid[j] = 1;
    dv.push_back(d[j]);
  }
  const double scale = RobustScale(dv);
  if (!(scale > 0)) return out;
  // Bonferroni over ≈ K / w independent block differences.
  const double m = std::max(1.0, static_cast<double>(k_max) / w);
  const double k_sigma =
      std::max(opt.shift_threshold_sigma, TwoSidedNormalQuantile(opt.false_alarm / m));
  const double limit = k_sigma * scale;
  std::size_t j = uw;
  while (j + uw <= k_max) {
    if (!valid[j] || std::abs(d[j]) <= limit) {
      ++j;
      continue;
    }
    // An excursion: exceedances no more than w bins apart; its peak.
    std::size_t peak = j, last = j;
    for (std::size_t i = j; i + uw <= k_max && i <= last + uw; ++i) {
      if (valid[i] && std::abs(d[i]) > limit) {
        last = i;
        if (std::abs(d[i]) > std::abs(d[peak])) peak = i;
      }
    }
    // The change point inside [peak − w, peak + w) bins: the split of the
    // samples maximising n1 n2 / n · (mean2 − mean1)² (Page 1954; Hinkley 1970).
    const auto at = [&](double t) {
      return static_cast<std::size_t>(std::lower_bound(t_s.begin(), t_s.end(), t) - t_s.begin());
    };
    const std::size_t lo = at(t0 + static_cast<double>(peak - uw) * b);
    const std::size_t hi = at(t0 + static_cast<double>(peak + uw) * b);
    double total = 0;
    for (std::size_t i = lo; i < hi; ++i) total += r[i];
    double best = -1, cum = 0;
    std::size_t split = lo + 1;
    const double n = static_cast<double>(hi - lo);
    for (std::size_t i = lo; i + 1 < hi; ++i) {
      cum += r[i];
      const double n1 = static_cast<double>(i + 1 - lo), n2 = n - n1;
      const double diff = (total - cum) / n2 - cum / n1;
      const double stat = n1 * n2 / n * diff * diff;
      if (stat > best) {
        best = stat;
        split = i + 1;
      }
    }
    LevelShift ls;
    ls.t_s = t_s[std::min(split, t_s.size() - 1)];
    ls.axis = axis;
    ls.size_arcsec = MeasureJump(t_s, r, ls.t_s, b * w);
    ls.z = d[peak] / scale;
    out.push_back(ls);
    j = last + uw + 1;
  }
  return out;
}

Transient DetectTransient(const std::vector<double>& t_s, const std::vector<double>& r,
                          double t0_unix_s, double walk_until_unix_s, double omega_d_rad_s,
                          const AxisNoise& noise, const RobustOptions& opt, bool rotated,
                          const AxisNoise* other) {
  Transient tr;
  const BinMeans b = MeanBins(t_s, r, kTransientBinS);
  const auto k = static_cast<Eigen::Index>(b.t.size());
  if (k < 24) return tr;
  const AxisNoise walk = RobustWalk(b, noise.white_arcsec, walk_until_unix_s, kTransientBinS);
  // The linearised curve model (the paper's six regressors, u in hours from
  // t0): what a refit of the curve could still absorb.
  // Harmonics 2 and 3 of ωd too, so that structure of §6.4 is not taken
  // for a transient.
  constexpr int kBase = 10;
  Eigen::MatrixXd x0(k, kBase);
  Eigen::VectorXd y(k);
  for (Eigen::Index i = 0; i < k; ++i) {
    const double dt = b.t[static_cast<std::size_t>(i)] - t0_unix_s;
    const double u = dt / kSecondsPerHour;
    const double p = omega_d_rad_s * dt;
    const double sn = std::sin(p), cs = std::cos(p);
    x0.row(i) << 1, u, sn, cs, u * sn, u * cs, std::sin(2 * p), std::cos(2 * p), std::sin(3 * p),
        std::cos(3 * p);
    y(i) = b.m[static_cast<std::size_t>(i)];
  }
  // The column e^{−u/τ} (u ≥ 0) for τ on a log grid from kTauMinH to kTauMaxH.
  std::vector<Eigen::MatrixXd> x1(kTauSteps, Eigen::MatrixXd(k, 1));
  std::vector<double> taus(kTauSteps);
  for (int g = 0; g < kTauSteps; ++g) {
    taus[static_cast<std::size_t>(g)] =
        kTauMinH * std::pow(kTauMaxH / kTauMinH, g / (kTauSteps - 1.0));
    for (Eigen::Index i = 0; i < k; ++i) {
      x1[static_cast<std::size_t>(g)](i, 0) =
          std::exp(-std::max(0.0, x0(i, 1)) / taus[static_cast<std::size_t>(g)]);
    }
  }
  // Noise: the robust walk as the floor, plus the identified walk and
  // Gauss–Markov terms scaled by a profiled λ (core/METHOD.md §6.3).
  const ProfiledTest t = ProfiledLikelihoodRatio(
      BinCovariance(b, walk, false), Shape(b, noise, omega_d_rad_s, rotated, other), x0, x1, y);
  if (t.column >= 0) {
    tr.chi2 = t.chi2;
    tr.tau_h = taus[static_cast<std::size_t>(t.column)];
    tr.amplitude_arcsec = t.beta(kBase);
  }
  // Settled once |c| e^{−(t−t0)/τ} < settled_arcsec: a significant transient
  // already below it at t0 is not reported.
  const double a = std::abs(tr.amplitude_arcsec);
  tr.detected = tr.chi2 > opt.transient_chi2 && a > opt.settled_arcsec;
  tr.settled_unix_s = t0_unix_s + (a > opt.settled_arcsec ? tr.tau_h * kSecondsPerHour *
                                                                std::log(a / opt.settled_arcsec)
                                                          : 0.0);
  return tr;
}

Harmonics HarmonicStructure(const std::vector<double>& t_s, const std::vector<double>& r,
                            double omega_d_rad_s, const AxisNoise& noise, bool rotated,
                            const AxisNoise* other) {
  Harmonics h;
  const BinMeans b = MeanBins(t_s, r, kHarmonicBinS);
  const auto k = static_cast<Eigen::Index>(b.t.size());
  if (k < 16 || !(omega_d_rad_s > 0)) return h;
  const AxisNoise walk = RobustWalk(b, noise.white_arcsec, b.t.back() + 1, kHarmonicBinS);
  Eigen::MatrixXd x0(k, 2);
  std::vector<Eigen::MatrixXd> x1(1, Eigen::MatrixXd(k, 6));
  Eigen::VectorXd y(k);
  for (Eigen::Index i = 0; i < k; ++i) {
    const double dt = b.t[static_cast<std::size_t>(i)] - b.t.front();
    x0(i, 0) = 1;
    x0(i, 1) = dt / kSecondsPerHour;
    for (int j = 1; j <= 3; ++j) {
      x1[0](i, 2 * j - 2) = std::sin(j * omega_d_rad_s * dt);
      x1[0](i, 2 * j - 1) = std::cos(j * omega_d_rad_s * dt);
    }
    y(i) = b.m[static_cast<std::size_t>(i)];
  }
  const ProfiledTest t = ProfiledLikelihoodRatio(
      BinCovariance(b, walk, false), Shape(b, noise, omega_d_rad_s, rotated, other), x0, x1, y);
  h.chi2 = t.chi2;
  // rms of the fitted harmonic part: √(Σ_j (s_j² + c_j²)/2).
  if (t.column >= 0) h.rms_arcsec = std::sqrt(0.5 * t.beta.tail(6).squaredNorm());
  return h;
}

}  // namespace servodrift::core
