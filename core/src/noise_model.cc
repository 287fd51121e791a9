// Noise-model identification and score covariance (core/src/noise_model.h,
// core/METHOD.md §4).
#include "core/src/noise_model.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

namespace servodrift::core::internal {

BinnedAxis::BinnedAxis(int params, double origin, double span, int bins)
    : origin_(origin), width_(span > 0 && bins > 0 ? span / bins : 1.0) {
  const int k = std::max(bins, 1);
  count_ = Eigen::VectorXd::Zero(k);
  rsum_ = Eigen::VectorXd::Zero(k);
  r2sum_ = Eigen::VectorXd::Zero(k);
  jsum_ = Eigen::MatrixXd::Zero(params, k);
}

int NoiseBins(std::size_t samples, int max_bins) {
  // At least ~4 samples a bin, so that the within-bin variance sees the
  // white noise, and at most max_bins.
  return static_cast<int>(
      std::clamp<std::size_t>(samples / 4, 1, static_cast<std::size_t>(max_bins)));
}

namespace {

// Fewer bins than this: the structure function has too few lags, only the
// white term is identified.
constexpr Eigen::Index kMinBinsForDrift = 16;
// Lags of the structure function: geometric, ratio √2, up to K/4 bins.
constexpr double kLagRatio = 1.41421356;
constexpr Eigen::Index kMaxLagDivisor = 4;
// Gauss–Markov correlation times tried: 4 bins · 2^j up to max_tau_spans
// of the span (core/METHOD.md §4.1 step 4).
constexpr double kMinTauBins = 4;
// Cost slack of the conservative choice among near-equivalent fits (≈ 2σ
// of a χ² difference).
constexpr double kProfileSlack = 4;
// Cost gain over white noise a drift must show before its amplitude's upper
// end is taken (≈ 3σ of a χ² difference, as the evaluation's gate).
constexpr double kDriftScaleGate = 9;

// One statistic of the residuals and its expectation per unit of each term.
struct Row {
  double observed = 0;
  double white = 0, rw = 0, gm = 0;
  double dof = 1;        // equivalent independent terms, for the weight
  Eigen::Index lag = 0;  // bins; 0 for the within-bin variance
};

// Design of the structure function under one covariance Σ of the bin means,
// with the projection of the fit: for a pair (k, k+m) and d = e_{k+m} − e_k,
// the residual difference is vᵀe with v = d − Aᵀ(x_{k+m} − x_k), so
//   E = dᵀΣd − 2 x_dᵀ (U_{k+m} − U_k) + x_dᵀ V x_d,  U = AΣ, V = AΣAᵀ.
class Projection {
 public:
  Projection(const BinnedAxis& a) : k_(a.bins()) {
    const Eigen::VectorXd& n = a.count();
    std::vector<Eigen::Index> rows;
    for (Eigen::Index r = 0; r < a.jsum().rows(); ++r) {
      if (a.jsum().row(r).squaredNorm() > 0) rows.push_back(r);
    }
    p_ = static_cast<Eigen::Index>(rows.size());
    x_ = Eigen::MatrixXd::Zero(p_, k_);
    for (Eigen::Index i = 0; i < p_; ++i) {
      for (Eigen::Index k = 0; k < k_; ++k) {
        if (n(k) > 0) x_(i, k) = a.jsum()(rows[i], k) / n(k);
      }
    }
    if (p_ == 0) return;
    // Column scaling keeps XᵀNX well conditioned (u up to 24, sinusoids).
    Eigen::VectorXd scale = (x_.array().square().rowwise().sum() / double(k_)).sqrt().matrix();
    for (Eigen::Index i = 0; i < p_; ++i) scale(i) = scale(i) > 0 ? 1 / scale(i) : 1;
    const Eigen::MatrixXd xs = scale.asDiagonal() * x_;
    const Eigen::MatrixXd xn = xs * n.asDiagonal();
    Eigen::MatrixXd m = xn * xs.transpose();
    m.diagonal().array() += 1e-12 * m.trace() / double(p_);
    // A = (XᵀNX)⁻¹XᵀN in the scaled coordinates; the projection x_dᵀA is
    // invariant to the scaling.
    x_ = xs;
    a_ = m.ldlt().solve(xn);
  }

  Eigen::Index p() const { return p_; }
  const Eigen::MatrixXd& x() const { return x_; }
  const Eigen::MatrixXd& a() const { return a_; }

 private:
  Eigen::Index k_, p_ = 0;
  Eigen::MatrixXd x_, a_;
};

// Σ·Aᵀ-type products for the three terms (U = AΣ, p × K).
Eigen::MatrixXd UWhite(const Eigen::MatrixXd& a, const Eigen::VectorXd& n) {
  Eigen::MatrixXd u = a;
  for (Eigen::Index k = 0; k < a.cols(); ++k) {
    if (n(k) > 0) {
      u.col(k) /= n(k);
    } else {
      u.col(k).setZero();
    }
  }
  return u;
}

// Σ_kl = min(T_k, T_l), T_k = (k + ½) b.
Eigen::MatrixXd URandomWalk(const Eigen::MatrixXd& a, double b) {
  const Eigen::Index kk = a.cols();
  Eigen::MatrixXd u(a.rows(), kk);
  Eigen::VectorXd prefix = Eigen::VectorXd::Zero(a.rows());  // Σ_{l≤k} A_l T_l
  Eigen::VectorXd suffix = a.rowwise().sum();                // Σ_{l>k} A_l (after update)
  for (Eigen::Index k = 0; k < kk; ++k) {
    const double t = (double(k) + 0.5) * b;
    prefix += a.col(k) * t;
    suffix -= a.col(k);
    u.col(k) = prefix + t * suffix;
  }
  return u;
}

// Σ = b² L P Lᵀ: I_k = b Σ_{j≤k} β_j with β a unit AR(1) of coefficient ρ.
Eigen::MatrixXd UGaussMarkov(const Eigen::MatrixXd& a, double b, double rho) {
  const Eigen::Index kk = a.cols(), p = a.rows();
  Eigen::MatrixXd y(p, kk);  // A L: reverse cumulative sums
  Eigen::VectorXd acc = Eigen::VectorXd::Zero(p);
  for (Eigen::Index k = kk - 1; k >= 0; --k) y.col(k) = acc += a.col(k);
  Eigen::MatrixXd z = y;  // Y P: two-sided exponential filter
  Eigen::VectorXd f = Eigen::VectorXd::Zero(p), g = Eigen::VectorXd::Zero(p);
  Eigen::MatrixXd fwd(p, kk);
  for (Eigen::Index k = 0; k < kk; ++k) fwd.col(k) = f = rho * f + y.col(k);
  for (Eigen::Index k = kk - 1; k >= 0; --k) {
    g = rho * g + y.col(k);
    z.col(k) = fwd.col(k) + g - y.col(k);
  }
  Eigen::MatrixXd u(p, kk);  // Z Lᵀ: prefix sums
  acc.setZero();
  for (Eigen::Index k = 0; k < kk; ++k) u.col(k) = acc += z.col(k);
  return b * b * u;
}

// Var(I_{k+m} − I_k)/(b² σ²) for the binned Gauss–Markov integral.
double GmIncrement(Eigen::Index m, double rho) {
  double s = double(m), r = 1;
  for (Eigen::Index l = 1; l < m; ++l) {
    r *= rho;
    s += 2 * double(m - l) * r;
  }
  return s;
}

// Mean over valid pairs at lag m of x_d·(W_{k+m} − W_k), W = V X − 2U:
// the projection part −2 x_dᵀ(U_{k+m} − U_k) + x_dᵀ V x_d of the pair.
double ProjectionTerm(const Eigen::MatrixXd& x, const Eigen::MatrixXd& w, const Eigen::VectorXd& n,
                      Eigen::Index m) {
  double s = 0;
  double pairs = 0;
  const Eigen::Index p = x.rows();
  for (Eigen::Index k = 0; k + m < n.size(); ++k) {
    if (!(n(k) > 0 && n(k + m) > 0)) continue;
    const double* x1 = x.col(k + m).data();
    const double* x0 = x.col(k).data();
    const double* w1 = w.col(k + m).data();
    const double* w0 = w.col(k).data();
    for (Eigen::Index i = 0; i < p; ++i) s += (x1[i] - x0[i]) * (w1[i] - w0[i]);
    pairs += 1;
  }
  return pairs > 0 ? s / pairs : 0;
}

// W = (AΣAᵀ) X − 2 AΣ of one covariance term, from U = AΣ (p × K).
Eigen::MatrixXd MakeTerm(const Projection& pr, const Eigen::MatrixXd& u) {
  const Eigen::MatrixXd v = u * pr.a().transpose();  // A Σ Aᵀ
  return v * pr.x() - 2 * u;
}

// Weighted non-negative least squares on three columns by enumerating the
// active sets (7 of them). Returns the cost; *theta the solution.
// Only the active sets within `allowed` (bit 0 white, 1 walk, 2 GM).
double Nnls3(const std::vector<Row>& rows, const std::vector<double>& w, int allowed,
             std::array<double, 3>* theta) {
  double best = std::numeric_limits<double>::infinity();
  for (int mask = 1; mask < 8; ++mask) {
    if ((mask & ~allowed) != 0) continue;
    std::array<int, 3> idx{};
    int m = 0;
    for (int c = 0; c < 3; ++c) {
      if (mask & (1 << c)) idx[m++] = c;
    }
    Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const double col[3] = {rows[i].white, rows[i].rw, rows[i].gm};
      for (int a = 0; a < m; ++a) {
        g(a) += w[i] * col[idx[a]] * rows[i].observed;
        for (int b = 0; b < m; ++b) h(a, b) += w[i] * col[idx[a]] * col[idx[b]];
      }
    }
    const Eigen::MatrixXd hs = h.topLeftCorner(m, m);
    const Eigen::VectorXd sol = hs.ldlt().solve(g.head(m));
    if (!sol.allFinite() || sol.minCoeff() < 0) continue;
    std::array<double, 3> th{0, 0, 0};
    for (int a = 0; a < m; ++a) th[idx[a]] = sol(a);
    double cost = 0;
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const double pred = th[0] * rows[i].white + th[1] * rows[i].rw + th[2] * rows[i].gm;
      cost += w[i] * (rows[i].observed - pred) * (rows[i].observed - pred);
    }
    if (cost < best) {
      best = cost;
      *theta = th;
    }
  }
  return best;
}

// Weighted cost of white r + λ·(the drift terms of `np`) on the rows, the
// white variance refitted by weighted least squares, the weights
// dof/(2E²) at the model's own expectation E (three passes, as the fit's
// reweighting).
double ScaledDriftCost(const std::vector<Row>& rows, const NoiseParams& np, double lambda) {
  std::vector<double> drift(rows.size());
  for (std::size_t i = 0; i < rows.size(); ++i) {
    drift[i] = lambda * (np.rw_q * rows[i].rw + np.gm_var * rows[i].gm);
  }
  double r = np.white_var, cost = 0;
  for (int pass = 0; pass < 3; ++pass) {
    double num = 0, den = 0;
    cost = 0;
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const Row& row = rows[i];
      const double e = std::max(r * row.white + drift[i], 1e-3 * std::max(row.observed, 1e-300));
      const double w = row.dof / (2 * e * e);
      const double d = row.observed - r * row.white - drift[i];
      cost += w * d * d;
      num += w * row.white * (row.observed - drift[i]);
      den += w * row.white * row.white;
    }
    if (pass < 2 && den > 0) r = std::max(num / den, 0.0);
  }
  return cost;
}

// The largest factor λ ≥ 1 on the drift terms of `np` (walk and Gauss–
// Markov, the identified shape) whose cost stays within `bound` (the best
// cost plus kProfileSlack): the upper end of the drift amplitudes the
// structure function allows (core/METHOD.md §4.1 step 8, §5.2 step 4).
// Geometric search, then bisection.
double UpperDriftScale(const std::vector<Row>& rows, const NoiseParams& np, double bound) {
  constexpr double kStep = 1.5, kMaxScale = 1e4;
  constexpr int kBisections = 12;
  if (!(ScaledDriftCost(rows, np, 1.0) <= bound)) return 1.0;
  double ok = 1.0, bad = 0;
  for (double lam = kStep; lam <= kMaxScale; lam *= kStep) {
    if (!(ScaledDriftCost(rows, np, lam) <= bound)) {
      bad = lam;
      break;
    }
    ok = lam;
  }
  if (bad == 0) return ok;  // not bounded within kMaxScale
  for (int i = 0; i < kBisections; ++i) {
    const double mid = std::sqrt(ok * bad);
    (ScaledDriftCost(rows, np, mid) <= bound ? ok : bad) = mid;
  }
  return ok;
}

}  // namespace

NoiseParams IdentifyNoise(const BinnedAxis& a, double min_gain, double max_tau_spans) {
  const Eigen::Index kk = a.bins();
  const double b = a.width();
  const Eigen::VectorXd& n = a.count();
  NoiseParams out;

  // Within-bin variance: unbiased for the white variance (plus ≈ q b/6 of
  // random walk and gm b²/12 of a Gauss–Markov rate held over the bin).
  double within = 0, within_dof = 0;
  for (Eigen::Index k = 0; k < kk; ++k) {
    if (n(k) < 2) continue;
    within += std::max(0.0, a.r2sum()(k) - a.rsum()(k) * a.rsum()(k) / n(k));
    within_dof += n(k) - 1;
  }
  std::vector<Row> rows;
  if (within_dof > 0) rows.push_back({within / within_dof, 1.0, b / 6, b * b / 12, within_dof, 0});

  Eigen::VectorXd mean = Eigen::VectorXd::Zero(kk);
  for (Eigen::Index k = 0; k < kk; ++k) mean(k) = n(k) > 0 ? a.rsum()(k) / n(k) : 0;

  if (kk < kMinBinsForDrift) {
    if (!rows.empty()) {
      out.white_var = rows[0].observed;
    } else {
      double ss = 0, cnt = 0;
      for (Eigen::Index k = 0; k < kk; ++k) ss += a.r2sum()(k), cnt += n(k);
      out.white_var = cnt > 0 ? ss / cnt : 0;
    }
    return out;
  }

  // Lags and observed structure function of the bin means.
  std::vector<Eigen::Index> lags;
  for (double m = 1; m <= double(kk / kMaxLagDivisor); m *= kLagRatio) {
    const auto l = static_cast<Eigen::Index>(std::round(m));
    if (lags.empty() || l != lags.back()) lags.push_back(l);
  }
  const Projection pr(a);
  Eigen::MatrixXd white, rw;
  if (pr.p() > 0) {
    white = MakeTerm(pr, UWhite(pr.a(), n));
    rw = MakeTerm(pr, URandomWalk(pr.a(), b));
  }
  const std::size_t first_lag_row = rows.size();
  for (Eigen::Index m : lags) {
    double s = 0, pairs = 0, dw = 0;
    for (Eigen::Index k = 0; k + m < kk; ++k) {
      if (!(n(k) > 0 && n(k + m) > 0)) continue;
      const double d = mean(k + m) - mean(k);
      s += d * d;
      dw += 1 / n(k) + 1 / n(k + m);
      pairs += 1;
    }
    if (pairs < 2) continue;
    Row r;
    r.observed = s / pairs;
    r.white = dw / pairs;
    r.rw = double(m) * b - b / 3;
    if (pr.p() > 0) {
      r.white += ProjectionTerm(pr.x(), white, n, m);
      r.rw += ProjectionTerm(pr.x(), rw, n, m);
    }
    // Overlapping differences at lag m are correlated over m lags.
    r.dof = pairs / double(m);
    r.lag = m;
    rows.push_back(r);
  }

  // Weights 1/Var(statistic) ≈ dof / (2 E²), E first the observed value,
  // then the fitted one (one reweighting pass).
  const auto fit = [&](int allowed, std::array<double, 3>* th) {
    std::vector<double> w(rows.size());
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const double e = std::max(rows[i].observed, 1e-300);
      w[i] = rows[i].dof / (2 * e * e);
    }
    double cost = Nnls3(rows, w, allowed, th);
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const double e = (*th)[0] * rows[i].white + (*th)[1] * rows[i].rw + (*th)[2] * rows[i].gm;
      const double ee = std::max(e, 1e-3 * std::max(rows[i].observed, 1e-300));
      w[i] = rows[i].dof / (2 * ee * ee);
    }
    cost = Nnls3(rows, w, allowed, th);
    return cost;
  };

  // Without selection (min_gain ≤ 0) the smallest cost wins; with it a
  // drift term must lower the weighted cost by min_gain to be kept.
  struct Candidate {
    std::array<double, 3> theta{0, 0, 0};
    double tau = 0, cost = 0;
    double LowFrequency() const { return theta[1] + 2 * theta[2] * tau; }
  };
  std::vector<Candidate> candidates;
  std::array<double, 3> best{0, 0, 0};
  double best_cost = fit(1, &best);
  const double white_cost = best_cost;
  {
    std::array<double, 3> th{0, 0, 0};
    const double cost = fit(3, &th);
    candidates.push_back({th, 0, cost});
    if (best_cost - cost > std::max(min_gain, 0.0)) {
      best_cost = cost;
      best = th;
    }
  }
  double best_tau = 0;
  // The Gauss–Markov column of the lag rows for correlation time tau.
  const auto set_gm = [&](double tau) {
    const double rho = std::exp(-b / tau);
    Eigen::MatrixXd gm;
    if (pr.p() > 0) gm = MakeTerm(pr, UGaussMarkov(pr.a(), b, rho));
    for (std::size_t i = first_lag_row; i < rows.size(); ++i) {
      const Eigen::Index m = rows[i].lag;
      rows[i].gm = b * b * GmIncrement(m, rho);
      if (pr.p() > 0) rows[i].gm += ProjectionTerm(pr.x(), gm, n, m);
    }
  };
  for (double tau = kMinTauBins * b; tau <= max_tau_spans * double(kk) * b; tau *= 2) {
    set_gm(tau);
    std::array<double, 3> th{0, 0, 0};
    const double cost = fit(7, &th);
    candidates.push_back({th, tau, cost});
    if (best_cost - cost > std::max(min_gain, 0.0)) {
      best_cost = cost;
      best = th;
      best_tau = tau;
    }
  }
  // With selection, only once a drift term has passed the gate.
  if (min_gain <= 0 || best[1] + best[2] > 0) {
    // The low-frequency level q + 2σ²τ (what the offset and trend errors
    // depend on) is poorly determined when τ is: among the candidates whose
    // cost is within kProfileSlack of the best (≈ a 2σ region), keep the
    // one with the largest level — an upper bound of the region rather
    // than its most likely point (core/METHOD.md §4.1).
    Candidate chosen{best, best_tau, best_cost};
    for (const Candidate& c : candidates) {
      if (c.cost <= best_cost + kProfileSlack && c.LowFrequency() > chosen.LowFrequency()) {
        chosen = c;
      }
    }
    best = chosen.theta;
    best_tau = chosen.theta[2] > 0 ? chosen.tau : 0;
  }
  out.white_var = best[0];
  out.rw_q = best[1];
  out.gm_var = best_tau > 0 ? best[2] : 0;
  out.gm_tau = out.gm_var > 0 ? best_tau : 0;
  // Only for a drift the data show (it lowers the cost by more than
  // kDriftScaleGate against white noise): a spurious sliver of slow drift
  // on a white record has an amplitude the structure function barely
  // bounds, and scaling it would inflate the SEs of a quiet gyro.
  if ((out.rw_q > 0 || out.gm_var > 0) && white_cost - best_cost > kDriftScaleGate) {
    if (out.gm_var > 0) set_gm(out.gm_tau);
    out.drift_scale_upper = UpperDriftScale(rows, out, best_cost + kProfileSlack);
  }
  return out;
}

Eigen::MatrixXd ScoreCovariance(const BinnedAxis& a, const NoiseParams& np,
                                const Eigen::MatrixXd& jtj) {
  Eigen::MatrixXd s = np.white_var * jtj;
  const Eigen::Index kk = a.bins(), p = a.jsum().rows();
  if (p == 0 || (np.rw_q <= 0 && np.gm_var <= 0)) return s;
  const double b = a.width();
  // R_j = Σ_{k ≥ j} ΣJ_k: the weight of a rate disturbance in bin j on the
  // scores of every later sample (the walk is integrated forward).
  Eigen::MatrixXd r(p, kk);
  Eigen::VectorXd acc = Eigen::VectorXd::Zero(p);
  for (Eigen::Index k = kk - 1; k >= 0; --k) r.col(k) = acc += a.jsum().col(k);
  if (np.rw_q > 0) {
    Eigen::VectorXd delta = Eigen::VectorXd::Constant(kk, b);
    delta(0) = b / 2;  // from the origin to the first bin's centre
    s += np.rw_q * (r * delta.asDiagonal() * r.transpose());
  }
  if (np.gm_var > 0 && np.gm_tau > 0) {
    const double rho = std::exp(-b / np.gm_tau);
    Eigen::MatrixXd f(p, kk);
    Eigen::VectorXd g = Eigen::VectorXd::Zero(p);
    for (Eigen::Index k = 0; k < kk; ++k) f.col(k) = g = rho * g + r.col(k);
    const Eigen::MatrixXd rf = r * f.transpose();
    s += np.gm_var * b * b * (rf + rf.transpose() - r * r.transpose());
  }
  return s;
}

Eigen::MatrixXd RotatedWalkCovariance(const BinnedAxis& bx, const BinnedAxis& by, double q,
                                      double omega) {
  const Eigen::Index kk = bx.bins(), p = bx.jsum().rows();
  const double b = bx.width();
  Eigen::MatrixXd s = Eigen::MatrixXd::Zero(p, p);
  if (!(q > 0) || p == 0) return s;
  Eigen::VectorXd m1 = Eigen::VectorXd::Zero(p), m2 = Eigen::VectorXd::Zero(p);
  for (Eigen::Index k = kk - 1; k >= 0; --k) {
    const double t = (double(k) + 0.5) * b;
    const double c = std::cos(omega * t), sn = std::sin(omega * t);
    // [Jx, Jy]·Φ(t): columns Jx c − Jy sn and Jx sn + Jy c.
    m1 += bx.jsum().col(k) * c - by.jsum().col(k) * sn;
    m2 += bx.jsum().col(k) * sn + by.jsum().col(k) * c;
    const double dt = k == 0 ? b / 2 : b;
    s += (q * dt) * (m1 * m1.transpose() + m2 * m2.transpose());
  }
  return s;
}

Eigen::MatrixXd RotatedGaussMarkovCovariance(const BinnedAxis& bx, const BinnedAxis& by, double var,
                                             double tau, double omega) {
  const Eigen::Index kk = bx.bins(), p = bx.jsum().rows();
  const double b = bx.width();
  Eigen::MatrixXd s = Eigen::MatrixXd::Zero(p, p);
  if (!(var > 0) || !(tau > 0) || p == 0) return s;
  // M_k = Σ_{l≥k} [ΣJx_l, ΣJy_l] Φ(t_l), its two columns kept as m1, m2.
  Eigen::MatrixXd m1(p, kk), m2(p, kk);
  Eigen::VectorXd a1 = Eigen::VectorXd::Zero(p), a2 = Eigen::VectorXd::Zero(p);
  for (Eigen::Index k = kk - 1; k >= 0; --k) {
    const double t = (double(k) + 0.5) * b;
    const double c = std::cos(omega * t), sn = std::sin(omega * t);
    m1.col(k) = a1 += bx.jsum().col(k) * c - by.jsum().col(k) * sn;
    m2.col(k) = a2 += bx.jsum().col(k) * sn + by.jsum().col(k) * c;
  }
  // G_k: the rate of every bin j ≤ k, decayed and rotated on to bin k.
  const double rho = std::exp(-b / tau);
  const double cb = std::cos(omega * b), sb = std::sin(omega * b);
  Eigen::VectorXd g1 = Eigen::VectorXd::Zero(p), g2 = Eigen::VectorXd::Zero(p);
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(p, p), d = Eigen::MatrixXd::Zero(p, p);
  for (Eigen::Index k = 0; k < kk; ++k) {
    // G Φ(b): columns g1 cos ωb − g2 sin ωb and g1 sin ωb + g2 cos ωb.
    const Eigen::VectorXd n1 = rho * (g1 * cb - g2 * sb) + m1.col(k);
    const Eigen::VectorXd n2 = rho * (g1 * sb + g2 * cb) + m2.col(k);
    g1 = n1;
    g2 = n2;
    a.noalias() += g1 * m1.col(k).transpose() + g2 * m2.col(k).transpose();
    d.noalias() += m1.col(k) * m1.col(k).transpose() + m2.col(k) * m2.col(k).transpose();
  }
  s = (var * b * b) * (a + a.transpose() - d);
  return s;
}

// An upper bound of two covariances in the Loewner order, a + (b − a)₊
// with (·)₊ the positive part of the symmetric difference: it is ⪰ a and
// ⪰ b (their difference to it is (b − a)₊ and (b − a)₋), so every linear
// combination's variance is at least the larger of the two. Formed on the
// correlation scale (a congruence, which preserves the order) so that
// parameters of very different units keep their precision.
Eigen::MatrixXd CovarianceUpperBound(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  Eigen::VectorXd scale = (a.diagonal() + b.diagonal()).cwiseMax(0).cwiseSqrt();
  for (Eigen::Index i = 0; i < scale.size(); ++i) scale(i) = scale(i) > 0 ? 1 / scale(i) : 1;
  Eigen::MatrixXd d = scale.asDiagonal() * (b - a) * scale.asDiagonal();
  d = (0.5 * (d + d.transpose())).eval();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(d);
  if (es.info() != Eigen::Success) return a.diagonal().sum() >= b.diagonal().sum() ? a : b;
  const Eigen::MatrixXd v = es.eigenvectors();
  const Eigen::MatrixXd pos = v * es.eigenvalues().cwiseMax(0).asDiagonal() * v.transpose();
  const Eigen::VectorXd unscale = scale.cwiseInverse();
  return a + unscale.asDiagonal() * pos * unscale.asDiagonal();
}

SampleVarianceLaw SampleVarianceOf(const BinnedAxis& a, const NoiseParams& np) {
  SampleVarianceLaw law;
  const Eigen::VectorXd& n = a.count();
  const Eigen::Index kk = a.bins();
  const double total = n.sum();
  if (total < 2) return law;
  const double b = a.width();
  if (!(np.rw_q > 0) && !(np.gm_var > 0 && np.gm_tau > 0)) {
    // White residuals: s²(n−1)/r is exactly χ²_{n−1}.
    law.expected = np.white_var;
    law.dof = total - 1;
    return law;
  }
  // Σz of the bin means: random walk + binned Gauss–Markov integral, both
  // started at the window start (the level there drops out of s²).
  // Both matrices are filled column by column (Eigen's storage order).
  Eigen::MatrixXd sz = Eigen::MatrixXd::Zero(kk, kk);
  if (np.rw_q > 0) {
    for (Eigen::Index l = 0; l < kk; ++l) {
      for (Eigen::Index k = 0; k < kk; ++k) {
        sz(k, l) = np.rw_q * (double(std::min(k, l)) + 0.5) * b;
      }
    }
  }
  if (np.gm_var > 0 && np.gm_tau > 0) {
    // b² σ² Σ_{i≤k, j≤l} ρ^{|i−j|} by a 2-D prefix sum.
    const double rho = std::exp(-b / np.gm_tau);
    Eigen::VectorXd power(kk);  // ρ^d
    power(0) = 1;
    for (Eigen::Index d = 1; d < kk; ++d) power(d) = power(d - 1) * rho;
    Eigen::MatrixXd c(kk, kk);
    for (Eigen::Index l = 0; l < kk; ++l) {
      for (Eigen::Index k = 0; k < kk; ++k) {
        double v = power(std::abs(k - l));
        if (k > 0) v += c(k - 1, l);
        if (l > 0) v += c(k, l - 1);
        if (k > 0 && l > 0) v -= c(k - 1, l - 1);
        c(k, l) = v;
      }
    }
    sz += np.gm_var * b * b * c;
  }
  // Quadratic form s² = eᵀCe/(n−1), C = I − 11ᵀ/n, e = white + z:
  //   tr(CΣ) = r(n−1) + tr(CΣz),
  //   tr(CΣCΣ) = r²(n−1) + 2r tr(CΣz) + tr(CΣzCΣz),
  // sample sums approximated by count-weighted bin sums.
  const Eigen::VectorXd c = sz * n;
  const double one_s_one = n.dot(c);
  const double tr1 = n.dot(sz.diagonal()) - one_s_one / total;
  const double frob = (n.asDiagonal() * sz.cwiseProduct(sz) * n.asDiagonal()).sum();
  const double tr2 =
      frob - 2 / total * n.dot(c.cwiseProduct(c)) + one_s_one * one_s_one / (total * total);
  const double r = np.white_var;
  const double tra = r * (total - 1) + std::max(tr1, 0.0);
  const double trb = r * r * (total - 1) + 2 * r * std::max(tr1, 0.0) + std::max(tr2, 0.0);
  law.expected = tra / (total - 1);
  law.dof = trb > 0 ? tra * tra / trb : total - 1;
  return law;
}

}  // namespace servodrift::core::internal
