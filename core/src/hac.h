// Heteroscedasticity- and autocorrelation-consistent (HAC) covariance of
// least-squares estimates (private to core).
//
// For an estimate p̂ minimising Σ rᵢ², with Jacobian rows Jᵢ and scores
// gᵢ = Jᵢᵀ rᵢ, the sandwich is  Cov(p̂) = H⁻¹ S H⁻¹,  H = Σ JᵢᵀJᵢ,  S the
// long-run covariance of the scores. S is estimated by Newey–West (Bartlett
// kernel) after VAR(1) prewhitening (Andrews & Monahan 1992) with the
// bandwidth of Andrews' (1991) AR(1) plug-in rule. Scores are first summed
// into bins of equal time width, which keeps the cost O(N + K·L·p²) for K
// bins and keeps time (not sample index) as the axis of correlation, so
// gaps and non-uniform sampling are handled.
#pragma once

#include <Eigen/Core>
#include <cstddef>

namespace servodrift::core::internal {

// Sums score vectors into time bins of width `width` starting at `origin`.
class ScoreBins {
 public:
  ScoreBins(int params, double origin, double span, double width);

  // Adds score g (length params) of a sample at time u.
  template <typename Derived>
  void Add(double u, const Eigen::MatrixBase<Derived>& g) {
    bins_.col(Index(u)) += g;
  }
  // Adds g to parameters [offset, offset + g.size()) only.
  template <typename Derived>
  void AddSegment(double u, int offset, const Eigen::MatrixBase<Derived>& g) {
    bins_.col(Index(u)).segment(offset, g.size()) += g;
  }

  // Replaces every bin's vector v by t·v (scores that are a linear map of
  // what was binned).
  void Map(const Eigen::MatrixXd& t) { bins_ = t * bins_; }

  const Eigen::MatrixXd& bins() const { return bins_; }  // params × K
  double width() const { return width_; }

 private:
  Eigen::Index Index(double u) const {
    auto k = static_cast<Eigen::Index>((u - origin_) / width_);
    return k < 0 ? 0 : (k >= bins_.cols() ? bins_.cols() - 1 : k);
  }
  double origin_;
  double width_;
  Eigen::MatrixXd bins_;
};

struct HacResult {
  Eigen::MatrixXd covariance;  // H⁻¹ S H⁻¹ with a small-sample factor n/(n−p)
  double bandwidth_bins = 0;   // Bartlett bandwidth L (in bins)
};

// H: Σ JᵀJ (p × p, symmetric positive definite); samples: n.
HacResult HacCovariance(const Eigen::MatrixXd& hessian, const ScoreBins& scores,
                        std::size_t samples);

// Bin width (in the caller's time unit) for a record spanning `span` with
// `samples` samples: about 2048 bins, never finer than one sample.
double DefaultBinWidth(double span, std::size_t samples);

}  // namespace servodrift::core::internal
