// Noise-model identification and the covariance of least-squares estimates
// under that model (private to core; core/METHOD.md §4).
//
// One axis of a fit is summed into K uniform time bins: per bin the sample
// count, Σ residual, Σ residual² and Σ J (the Jacobian rows of the fitted
// model w.r.t. its parameters). Time is in the caller's unit throughout
// (identification.cc uses hours, angles in degrees), so the identified
// parameters are in that unit: white_var [angle²], rw_q [angle²/time],
// gm_var [(angle/time)²], gm_tau [time].
#pragma once

#include <Eigen/Core>
#include <cstddef>

namespace servodrift::core::internal {

struct NoiseParams {
  double white_var = 0;  // per-sample white variance
  double rw_q = 0;       // random-walk diffusion: Var(ΔW over T) = q T
  double gm_var = 0;     // variance of the Gauss–Markov rate
  double gm_tau = 0;     // its correlation time (0 when gm_var = 0)
  // The largest factor on rw_q and gm_var together (≥ 1) whose structure
  // function fits within the profile slack of the best: the upper end of
  // the drift amplitudes the data allow (core/METHOD.md §4.1 step 8, §5.2
  // step 4). 1 without a drift term.
  double drift_scale_upper = 1;
};

// `n` with its drift terms (walk and Gauss–Markov) at the upper end of the
// amplitudes the data allow, drift_scale_upper (then 1).
inline NoiseParams AtUpperDrift(NoiseParams n) {
  n.rw_q *= n.drift_scale_upper;
  n.gm_var *= n.drift_scale_upper;
  n.drift_scale_upper = 1;
  return n;
}

class BinnedAxis {
 public:
  // params: length of J (0 for a bare residual series); [origin, origin +
  // span] split into `bins` bins.
  BinnedAxis(int params, double origin, double span, int bins);

  template <typename Derived>
  void Add(double u, double r, const Eigen::MatrixBase<Derived>& j) {
    const Eigen::Index k = Index(u);
    count_(k) += 1;
    rsum_(k) += r;
    r2sum_(k) += r * r;
    jsum_.col(k) += j;
  }
  void Add(double u, double r) {
    const Eigen::Index k = Index(u);
    count_(k) += 1;
    rsum_(k) += r;
    r2sum_(k) += r * r;
  }
  // Replaces Σ J of every bin by t·(Σ J) (a Jacobian that is a fixed linear
  // map of what was binned).
  void Map(const Eigen::MatrixXd& t) { jsum_ = t * jsum_; }

  Eigen::Index bins() const { return count_.size(); }
  double width() const { return width_; }
  const Eigen::VectorXd& count() const { return count_; }
  const Eigen::VectorXd& rsum() const { return rsum_; }
  const Eigen::VectorXd& r2sum() const { return r2sum_; }
  const Eigen::MatrixXd& jsum() const { return jsum_; }

 private:
  Eigen::Index Index(double u) const {
    auto k = static_cast<Eigen::Index>((u - origin_) / width_);
    return k < 0 ? 0 : (k >= count_.size() ? count_.size() - 1 : k);
  }
  double origin_, width_;
  Eigen::VectorXd count_, rsum_, r2sum_;
  Eigen::MatrixXd jsum_;
};

// Number of bins used for a window of n samples (≤ kMaxBins, ≥ 1).
int NoiseBins(std::size_t samples, int max_bins);

// Identifies the noise model of one axis from its binned residuals by
// weighted non-negative least squares of the residuals' structure function
// at log-spaced lags (and the within-bin variance) on its expectation under
// the model, the expectation taking the projection of the fit into account
// (the regressors are the bin means of J). core/METHOD.md §4.1.
// min_gain > 0: a drift term (walk, Gauss–Markov) is kept only when it
// lowers the weighted cost (≈ χ²) by more than min_gain; 0 keeps the best
// fit (conservative for standard errors).
// max_tau_spans: the longest Gauss–Markov correlation time tried, as a share
// of the span (kMaxTauSpans; the drift fit tries up to the whole span,
// kDriftMaxTauSpans: §4.1 step 4).
inline constexpr double kMaxTauSpans = 0.25;
inline constexpr double kDriftMaxTauSpans = 0.5;
NoiseParams IdentifyNoise(const BinnedAxis& a, double min_gain = 0,
                          double max_tau_spans = kMaxTauSpans);

// Covariance of the scores Σ_i J_i e_i of one axis under `n`:
//   white_var·jtj + (random walk and Gauss–Markov terms from the binned J).
// jtj: Σ_i J_i J_iᵀ over the samples (p × p). core/METHOD.md §4.2.
Eigen::MatrixXd ScoreCovariance(const BinnedAxis& a, const NoiseParams& n,
                                const Eigen::MatrixXd& jtj);

// Score covariance of a random walk of diffusion q per axis (isotropic)
// whose increments are rotated by the oscillator: a rate disturbance at s
// reaches the angles at t as Φ(t − s) = [[cos ω(t−s), sin ω(t−s)],
// [−sin ω(t−s), cos ω(t−s)]] (the linearised servo kinematics), so
//   S = q Σ_j Δt_j M_j M_jᵀ,  M_j = Σ_{k≥j} [ΣJx_k, ΣJy_k] Φ(t_k).
// bx, by: the two axes on the same bins; omega in rad per time unit.
// core/METHOD.md §4.2.
Eigen::MatrixXd RotatedWalkCovariance(const BinnedAxis& bx, const BinnedAxis& by, double q,
                                      double omega);

// The same for an isotropic first-order Gauss–Markov rate (variance `var`
// per axis, correlation time `tau`, both axes independent): the rate of
// bin j reaches bin k as Φ(t_k − t_j) b ε_j with Cov(ε_j, ε_l) =
// var ρ^{|j−l|} I, ρ = e^{−b/τ}, so
//   S = var b² Σ_{j,l} ρ^{|j−l|} M_j Φ(t_l − t_j) M_lᵀ = var b² (A + Aᵀ − D),
//   A = Σ_l G_l M_lᵀ,  G_l = ρ G_{l−1} Φ(b) + M_l,  D = Σ_l M_l M_lᵀ.
// core/METHOD.md §4.2.
Eigen::MatrixXd RotatedGaussMarkovCovariance(const BinnedAxis& bx, const BinnedAxis& by, double var,
                                             double tau, double omega);

// An upper bound of two covariances in the Loewner order: a + (b − a)₊,
// (·)₊ the positive part of the symmetric difference, so the result is
// ⪰ a and ⪰ b (every linear combination's variance is at least the larger
// of the two); b itself when b ⪰ a. core/METHOD.md §4.2 (the walk's
// geometry in angle coordinates).
Eigen::MatrixXd CovarianceUpperBound(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b);

// The sample variance s² of a residual series with noise `n` (a bare
// BinnedAxis, params = 0): its expectation and Satterthwaite's equivalent
// chi-square degrees of freedom ν = 2 E[s²]² / Var(s²). core/METHOD.md §5.2.
struct SampleVarianceLaw {
  double expected = 0;
  double dof = 0;
};
SampleVarianceLaw SampleVarianceOf(const BinnedAxis& a, const NoiseParams& n);

}  // namespace servodrift::core::internal
