// Early verdict while the evaluation window streams (core/METHOD.md §10).
#include "core/early_verdict.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <functional>
#include <vector>

#include "core/evaluation.h"
#include "core/units.h"

namespace servodrift::core {
namespace {

constexpr std::size_t kMinSamples = 30;
constexpr double kSecondsPerHourD = 3600.0;

// One axis's inputs to the filter and the simulation.
struct AxisSetup {
  const std::vector<double>* r = nullptr;  // residuals so far, arcsec
  double white_var = 0;                    // arcsec²
  double q = 0;                            // walk diffusion, arcsec²/s
  double gm_var = 0;                       // (arcsec/s)²
  double gm_tau = 0;                       // s (0: no GM term)
  double dof = 1;                          // ν of the noise level
  double limit = 0;
  // Extrapolation-error columns: g_j(t) at the past bins' and future bins'
  // mean times (arcsec per 1 SE of parameter j).
  std::vector<Eigen::VectorXd> past_cols, future_cols;
};

// State: [ℓ, g (GM rate), c_1..c_m]. Returns the posterior at the last bin.
struct Posterior {
  Eigen::VectorXd mean;
  Eigen::MatrixXd cov;
};

Posterior Filter(const AxisSetup& a, const std::vector<double>& bin_t,
                 const std::vector<double>& bin_mean, const std::vector<double>& bin_n,
                 double t_from, double level_prior_sd) {
  const int m = static_cast<int>(a.past_cols.size());
  const int d = 2 + m;
  Eigen::VectorXd x = Eigen::VectorXd::Zero(d);
  Eigen::MatrixXd p = Eigen::MatrixXd::Zero(d, d);
  p(0, 0) = level_prior_sd * level_prior_sd;
  p(1, 1) = a.gm_tau > 0 ? a.gm_var : 0;
  for (int j = 0; j < m; ++j) p(2 + j, 2 + j) = 1;
  double t_prev = t_from;
  Eigen::MatrixXd f = Eigen::MatrixXd::Identity(d, d);
  Eigen::VectorXd h(d);
  for (std::size_t k = 0; k < bin_t.size(); ++k) {
    if (bin_n[k] <= 0) continue;
    // Predict to the bin's mean time.
    const double dt = std::max(0.0, bin_t[k] - t_prev);
    t_prev = bin_t[k];
    f.setIdentity();
    double q_l = a.q * dt, q_g = 0;
    if (a.gm_tau > 0) {
      const double rho = std::exp(-dt / a.gm_tau);
      f(0, 1) = a.gm_tau * (1 - rho);
      f(1, 1) = rho;
      q_g = a.gm_var * (1 - rho * rho);
    }
    x = f * x;
    p = f * p * f.transpose();
    p(0, 0) += q_l;
    p(1, 1) += q_g;
    // Update with the bin mean: ℓ + Σ c_j g_j + white mean (and the walk's
    // spread within the bin, ≈ q·width/12 around its mean time — ignored
    // against r/n for the bin widths used).
    h.setZero();
    h(0) = 1;
    for (int j = 0; j < m; ++j)
      h(2 + j) = a.past_cols[static_cast<std::size_t>(j)](static_cast<Eigen::Index>(k));
    const double s = h.dot(p * h) + a.white_var / bin_n[k];
    if (!(s > 0)) continue;
    const Eigen::VectorXd kg = p * h / s;
    const double innov = bin_mean[k] - h.dot(x);
    x += kg * innov;
    p -= kg * (h.transpose() * p);
    p = 0.5 * (p + p.transpose());
  }
  return {x, p};
}

// xoshiro256** (Blackman & Vigna 2018) seeded by SplitMix64, with
// Box–Muller normals: a fixed, portable stream (std::normal_distribution's
// algorithm is the library's choice) and several times faster.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) {
    for (auto& v : s_) {
      seed += 0x9e3779b97f4a7c15ULL;
      std::uint64_t z = seed;
      z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
      z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
      v = z ^ (z >> 31);
    }
  }
  // Uniform in (0, 1).
  double Uniform() { return (static_cast<double>(Next() >> 11) + 0.5) * 0x1.0p-53; }
  double Normal() {
    if (have_) {
      have_ = false;
      return spare_;
    }
    const double r = std::sqrt(-2 * std::log(Uniform()));
    const double a = 2 * M_PI * Uniform();
    spare_ = r * std::sin(a);
    have_ = true;
    return r * std::cos(a);
  }
  // χ²_ν by Wilson–Hilferty (ν ≥ 1; relative error of the quantiles < 1 %
  // for ν ≥ 3, conservative in the tails below).
  double ChiSquare(double nu) {
    const double c = 2 / (9 * nu);
    const double x = 1 - c + std::sqrt(c) * Normal();
    return nu * std::max(x, 1e-3) * std::max(x, 1e-3) * std::max(x, 1e-3);
  }

 private:
  static std::uint64_t Rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::uint64_t Next() {
    const std::uint64_t result = Rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }
  std::uint64_t s_[4];
  bool have_ = false;
  double spare_ = 0;
};

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(lo + 1, v.size() - 1);
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(lo), v.end());
  const double vlo = v[lo];
  if (hi == lo) return vlo;
  const double vhi = *std::min_element(v.begin() + static_cast<std::ptrdiff_t>(lo) + 1, v.end());
  return vlo + (pos - static_cast<double>(lo)) * (vhi - vlo);
}

// The curve moved along each column of Pᵀ L D^{1/2} of the LDLᵀ of the
// fit's joint parameter covariance (ModelFit::curve_covariance): c_j ~ N(0,
// 1) independent on these columns reproduce it (core/METHOD.md §10.2).
// Empty when the fit has no joint covariance (kPaper).
std::vector<ModelFit> JointMoves(const ModelFit& fit) {
  std::vector<ModelFit> moved_fits;
  constexpr int kP = CurveParam::kCount;
  if (fit.curve_covariance.size() != static_cast<std::size_t>(kP * kP)) return moved_fits;
  const Eigen::MatrixXd c =
      Eigen::Map<const Eigen::Matrix<double, kP, kP, Eigen::RowMajor>>(fit.curve_covariance.data());
  Eigen::LDLT<Eigen::MatrixXd> ldlt(c);
  const Eigen::MatrixXd l = ldlt.matrixL();
  const Eigen::VectorXd dd = ldlt.vectorD();
  for (int j = 0; j < kP; ++j) {
    if (!(dd(j) > 0) || !std::isfinite(dd(j))) continue;
    const Eigen::VectorXd y = l.col(j) * std::sqrt(dd(j));
    const Eigen::VectorXd delta = ldlt.transpositionsP().transpose() * y;
    ModelFit m = fit;
    m.inner.offset_deg.value += delta(CurveParam::kInnerOffset);
    m.inner.trend_deg_per_h.value += delta(CurveParam::kInnerTrend);
    m.inner.amplitude_deg.value += delta(CurveParam::kInnerAmplitude);
    m.inner.phase_rad.value += delta(CurveParam::kInnerPhase);
    m.outer.offset_deg.value += delta(CurveParam::kOuterOffset);
    m.outer.trend_deg_per_h.value += delta(CurveParam::kOuterTrend);
    m.outer.amplitude_deg.value += delta(CurveParam::kOuterAmplitude);
    m.outer.phase_rad.value += delta(CurveParam::kOuterPhase);
    m.omega_d_rad_s.value += delta(CurveParam::kOmegaD);
    m.sigma_per_s.value += delta(CurveParam::kSigma);
    moved_fits.push_back(std::move(m));
  }
  return moved_fits;
}

}  // namespace

Result<EarlyVerdict> ComputeEarlyVerdict(const EarlyPrediction& prediction, const Series& so_far,
                                         double eval_from, double eval_to, double interval_s,
                                         const Limits& limits, const EarlyVerdictOptions& options) {
  if (prediction.model == nullptr || !(eval_to > eval_from) || !(interval_s > 0) ||
      !(options.warn_probability > 0 && options.warn_probability <= 1) ||
      !(options.stop_probability > 0 && options.stop_probability <= 1) ||
      !(options.min_fraction >= 0 && options.min_fraction <= 1) || options.draws < 100 ||
      options.past_bins < 1 || options.future_bins < 1) {
    return Error{ErrorCode::kBadOption, "early verdict: bad prediction, window or option"};
  }
  const std::size_t n = so_far.size();
  if (n < kMinSamples) {
    return Error{ErrorCode::kWindowTooShort, "early verdict: fewer than 30 evaluation samples"};
  }
  const ModelFit& fit = *prediction.model;

  // Residuals so far and their statistics (noise model, ν).
  const Evaluation eval = prediction.exact
                              ? EvaluateExact(*prediction.exact, so_far, prediction.exact_step_s)
                              : Evaluate(fit, so_far);
  const double t_first = so_far.t_s.front();
  const double t_last = so_far.t_s.back();
  const double span = eval_to - eval_from;

  EarlyVerdict out;
  out.at_unix_s = t_last;
  out.evaluated_fraction = std::clamp((t_last + interval_s - eval_from) / span, 0.0, 1.0);

  // Samples still to come: the rest of the window at the nominal rate times
  // the coverage so far.
  const double elapsed = std::max(t_last + interval_s - eval_from, interval_s);
  const double coverage = std::min(1.0, static_cast<double>(n) * interval_s / elapsed);
  const double t_next = t_last + interval_s;
  const double n_future =
      t_next < eval_to ? std::floor((eval_to - t_next) / interval_s + 1e-9) + 1 : 0.0;
  const double n_rest = std::max(0.0, std::round(n_future * coverage));

  // Past bins (uniform in time over [t_first, t_last]).
  const int kp = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(options.past_bins),
                                                        std::max<std::size_t>(1, n / 4)));
  const double past_span = std::max(t_last - t_first, 1e-9);
  const double pw = past_span / kp;
  std::vector<double> pt(static_cast<std::size_t>(kp), 0), pn(pt.size(), 0);
  // Future bins over [t_next, eval_to).
  const int kf =
      n_rest > 0 ? std::max(1, std::min(options.future_bins, static_cast<int>(n_rest))) : 0;
  const double fw = kf > 0 ? (eval_to - t_next) / kf : 0;
  std::vector<double> ft(static_cast<std::size_t>(kf)), fn(ft.size());
  for (int b = 0; b < kf; ++b) {
    ft[static_cast<std::size_t>(b)] = t_next + (b + 0.5) * fw;
    fn[static_cast<std::size_t>(b)] = n_rest / kf;
  }
  std::vector<std::size_t> bin_of(n);
  for (std::size_t i = 0; i < n; ++i) {
    auto k = static_cast<int>((so_far.t_s[i] - t_first) / pw);
    k = std::clamp(k, 0, kp - 1);
    bin_of[i] = static_cast<std::size_t>(k);
    pt[bin_of[i]] += so_far.t_s[i];
    pn[bin_of[i]] += 1;
  }
  for (std::size_t k = 0; k < pt.size(); ++k) {
    if (pn[k] > 0) pt[k] /= pn[k];
  }

  // Extrapolation-error columns: the paper-form curve moved along each
  // column of a square root of its parameters' covariance (c_j ~ N(0, 1)
  // independent then reproduce it). With the joint covariance of the fit
  // (ModelFit::curve_covariance) the columns are those of P^T L D^{1/2} of
  // its LDL^T; without it (kPaper), one SE of each of this axis's trend,
  // amplitude, phase and of ωd and σ.
  const std::vector<ModelFit> joint_moves = JointMoves(fit);
  auto columns = [&](bool inner_axis, std::vector<Eigen::VectorXd>* past,
                     std::vector<Eigen::VectorXd>* future) {
    std::vector<ModelFit> own;  // this axis's independent moves
    if (joint_moves.empty()) {
      AxisModel ModelFit::*axis = inner_axis ? &ModelFit::inner : &ModelFit::outer;
      const AxisModel& am = fit.*axis;
      const auto move = [&](auto&& apply, double se) {
        if (!(se > 0) || !std::isfinite(se)) return;
        ModelFit m = fit;
        apply(m, se);
        own.push_back(std::move(m));
      };
      move([axis](ModelFit& f, double d) { (f.*axis).trend_deg_per_h.value += d; },
           am.trend_deg_per_h.se);
      move([axis](ModelFit& f, double d) { (f.*axis).amplitude_deg.value += d; },
           am.amplitude_deg.se);
      move([axis](ModelFit& f, double d) { (f.*axis).phase_rad.value += d; }, am.phase_rad.se);
      move([](ModelFit& f, double d) { f.omega_d_rad_s.value += d; }, fit.omega_d_rad_s.se);
      if (fit.method == Method::kPaper) {
        move([axis](ModelFit& f, double d) { (f.*axis).sigma_per_s.value += d; },
             am.sigma_per_s.se);
      } else {
        move([](ModelFit& f, double d) { f.sigma_per_s.value += d; }, fit.sigma_per_s.se);
      }
    }
    auto value = [inner_axis](const ModelFit& f, double t) {
      const AnglePair a = EvaluateModel(f, t);
      return (inner_axis ? a.theta_x_deg : a.theta_y_deg) * kArcsecPerDeg;
    };
    for (const ModelFit& moved : joint_moves.empty() ? own : joint_moves) {
      Eigen::VectorXd cp(kp), cf(kf);
      bool finite = true;
      for (int k = 0; k < kp; ++k) {
        const double tk = pn[static_cast<std::size_t>(k)] > 0 ? pt[static_cast<std::size_t>(k)]
                                                              : t_first + (k + 0.5) * pw;
        cp(k) = value(moved, tk) - value(fit, tk);
        finite = finite && std::isfinite(cp(k));
      }
      for (int k = 0; k < kf; ++k) {
        cf(k) = value(moved, ft[static_cast<std::size_t>(k)]) -
                value(fit, ft[static_cast<std::size_t>(k)]);
        finite = finite && std::isfinite(cf(k));
      }
      if (!finite) continue;
      past->push_back(std::move(cp));
      future->push_back(std::move(cf));
    }
  };

  AxisSetup axes[2];
  const std::vector<double>* res[2] = {&eval.inner_arcsec, &eval.outer_arcsec};
  const ResidualStats* stats[2] = {&eval.inner, &eval.outer};
  const AxisNoise* fit_noise[2] = {&fit.noise.inner, &fit.noise.outer};
  const double lim[2] = {limits.residual_std_inner_arcsec, limits.residual_std_outer_arcsec};
  std::vector<double> bin_mean[2];
  double sum1[2] = {0, 0}, sum2[2] = {0, 0};
  Posterior post[2];
  for (int a = 0; a < 2; ++a) {
    AxisSetup& s = axes[a];
    s.r = res[a];
    const AxisNoise& nz = stats[a]->noise;
    const AxisNoise& fz = *fit_noise[a];
    s.white_var = nz.white_arcsec * nz.white_arcsec;
    const double arw = std::max(nz.arw_arcsec_per_sqrt_h, fz.arw_arcsec_per_sqrt_h);
    s.q = arw * arw / kSecondsPerHourD;
    // The Gauss–Markov term: the one of the larger low-frequency level
    // σ²τ (the residuals so far, or the fit window).
    const double lev_n = nz.gm_sigma_arcsec_per_h * nz.gm_sigma_arcsec_per_h * nz.gm_tau_s;
    const double lev_f = fz.gm_sigma_arcsec_per_h * fz.gm_sigma_arcsec_per_h * fz.gm_tau_s;
    const AxisNoise& gz = lev_n >= lev_f ? nz : fz;
    if (gz.gm_tau_s > 0 && gz.gm_sigma_arcsec_per_h > 0) {
      const double sg = gz.gm_sigma_arcsec_per_h / kSecondsPerHourD;
      s.gm_var = sg * sg;
      s.gm_tau = gz.gm_tau_s;
    }
    if (!(s.white_var > 0) && !(s.q > 0) && !(s.gm_var > 0)) {
      // A noiseless record (simulation): a floor keeps the filter regular.
      s.white_var = 1e-12;
    }
    s.dof = std::max(1.0, stats[a]->n_effective - 1);
    s.limit = lim[a];
    columns(a == 0, &s.past_cols, &s.future_cols);
    bin_mean[a].assign(static_cast<std::size_t>(kp), 0);
    for (std::size_t i = 0; i < n; ++i) {
      const double v = (*s.r)[i];
      bin_mean[a][bin_of[i]] += v;
      sum1[a] += v;
      sum2[a] += v * v;
    }
    for (std::size_t k = 0; k < pn.size(); ++k) {
      if (pn[k] > 0) bin_mean[a][k] /= pn[k];
    }
    const double level_sd =
        1e3 * std::max({1.0, s.limit, stats[a]->std_arcsec, std::abs(stats[a]->mean_arcsec)});
    post[a] = Filter(s, pt, bin_mean[a], pn, eval_from, level_sd);
  }

  // Monte Carlo of the rest of the window.
  Rng rng(options.seed);
  auto normal = [&rng](Rng&) { return rng.Normal(); };
  const int draws = options.draws;
  std::vector<double> s_draws[2];
  std::vector<char> fails[2];
  const double n_total = static_cast<double>(n) + n_rest;
  for (int a = 0; a < 2; ++a) {
    const AxisSetup& s = axes[a];
    s_draws[a].resize(static_cast<std::size_t>(draws));
    fails[a].resize(static_cast<std::size_t>(draws));
    const Eigen::Index d = post[a].mean.size();
    // Cholesky of the posterior covariance (LDLT: it may be semi-definite).
    Eigen::LDLT<Eigen::MatrixXd> ldlt(post[a].cov);
    Eigen::MatrixXd l = ldlt.matrixL();
    Eigen::VectorXd dd = ldlt.vectorD().cwiseMax(0.0).cwiseSqrt();
    Eigen::VectorXd z(d), x(d);
    const double s_n =
        n > 1 ? std::sqrt(std::max(0.0, (sum2[a] - sum1[a] * sum1[a] / n) / (n - 1))) : 0;
    for (int i = 0; i < draws; ++i) {
      for (Eigen::Index k = 0; k < d; ++k) z(k) = normal(rng);
      // x = m + Pᵀ L D^{1/2} z
      Eigen::VectorXd y = l * dd.cwiseProduct(z);
      x = post[a].mean + ldlt.transpositionsP().transpose() * y;
      // The noise level's uncertainty: variances × ν/χ²_ν.
      const double kappa = n_rest > 0 ? s.dof / std::max(rng.ChiSquare(s.dof), 1e-12) : 1.0;
      double level = x(0), gm = d > 1 ? x(1) : 0;
      double s1 = sum1[a], s2 = sum2[a], m1 = 0, m2 = 0;
      double t_prev = t_last;
      for (int b = 0; b < kf; ++b) {
        const double tb = ft[static_cast<std::size_t>(b)];
        const double dt = tb - t_prev;
        t_prev = tb;
        if (s.q > 0) level += std::sqrt(kappa * s.q * dt) * normal(rng);
        if (s.gm_tau > 0) {
          const double rho = std::exp(-dt / s.gm_tau);
          level += s.gm_tau * (1 - rho) * gm;
          gm = rho * gm + std::sqrt(kappa * s.gm_var * (1 - rho * rho)) * normal(rng);
        }
        double mean_b = level;
        for (std::size_t j = 0; j < s.future_cols.size(); ++j) {
          mean_b +=
              x(2 + static_cast<Eigen::Index>(j)) * s.future_cols[j](static_cast<Eigen::Index>(b));
        }
        const double nb = fn[static_cast<std::size_t>(b)];
        m1 += nb * mean_b;
        m2 += nb * mean_b * mean_b;
      }
      // The white noise of the future samples, given the bin means: with
      // W1 = Σw, W2 = Σ mean_b·w (jointly Gaussian) and Σw² (≈ normal),
      //   Σr = Σ n_b mean_b + W1,  Σr² = Σ n_b mean_b² + 2 W2 + Σw²
      // (+ the walk's spread within the bins).
      const double wv = kappa * s.white_var;
      const double v11 = n_rest * wv, v12 = wv * m1, v22 = wv * m2;
      double w1 = 0, w2 = 0;
      if (v11 > 0) {
        const double za = normal(rng), zb = normal(rng);
        const double l11 = std::sqrt(v11), l21 = v12 / l11;
        const double l22 = std::sqrt(std::max(0.0, v22 - l21 * l21));
        w1 = l11 * za;
        w2 = l21 * za + l22 * zb;
      }
      const double wsq = std::max(0.0, n_rest * wv + std::sqrt(2 * n_rest) * wv * normal(rng));
      const double spread = n_rest * kappa * s.q * fw / 12;
      s1 += m1 + w1;
      s2 += m2 + 2 * w2 + wsq + spread;
      const double var = n_total > 1 ? (s2 - s1 * s1 / n_total) / (n_total - 1) : 0;
      const double sd = std::sqrt(std::max(0.0, var));
      s_draws[a][static_cast<std::size_t>(i)] = sd;
      fails[a][static_cast<std::size_t>(i)] = sd > s.limit ? 1 : 0;
    }
    EarlyAxis& ax = a == 0 ? out.inner : out.outer;
    ax.n = n;
    ax.std_so_far = s_n;
    ax.limit = s.limit;
    ax.expected_total = n_total;
    ax.predicted = Quantile(s_draws[a], 0.5);
    ax.pi_low = Quantile(s_draws[a], 0.025);
    ax.pi_high = Quantile(s_draws[a], 0.975);
    double f = 0;
    for (char c : fails[a]) f += c;
    ax.p_fail = f / draws;
  }
  double any = 0;
  for (int i = 0; i < draws; ++i) {
    any += (fails[0][static_cast<std::size_t>(i)] || fails[1][static_cast<std::size_t>(i)]) ? 1 : 0;
  }
  out.p_fail = any / draws;
  out.at_risk = out.p_fail >= options.warn_probability;
  out.stop_recommended =
      out.p_fail >= options.stop_probability && out.evaluated_fraction >= options.min_fraction;
  return out;
}

}  // namespace servodrift::core
