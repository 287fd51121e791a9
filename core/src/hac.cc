#include "core/src/hac.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

namespace servodrift::core::internal {

ScoreBins::ScoreBins(int params, double origin, double span, double width)
    : origin_(origin), width_(width > 0 ? width : 1.0) {
  const auto k = static_cast<Eigen::Index>(std::floor(span / width_)) + 1;
  bins_ = Eigen::MatrixXd::Zero(params, std::max<Eigen::Index>(k, 1));
}

double DefaultBinWidth(double span, std::size_t samples) {
  constexpr double kTargetBins = 2048;
  const double per_sample = span / static_cast<double>(std::max<std::size_t>(samples, 1));
  return std::max(span / kTargetBins, per_sample);
}

namespace {

// Bartlett-weighted sum of autocovariances of the columns of e (p × K):
//   S = Γ0 + Σ_{l=1..L} (1 − l/(L+1)) (Γl + Γlᵀ),  Γl = Σ_k e_k e_{k−l}ᵀ.
Eigen::MatrixXd NeweyWest(const Eigen::MatrixXd& e, int lags) {
  const Eigen::Index k = e.cols();
  Eigen::MatrixXd s = e * e.transpose();
  for (int l = 1; l <= lags && l < k; ++l) {
    const double w = 1.0 - l / (lags + 1.0);
    Eigen::MatrixXd gamma = e.rightCols(k - l) * e.leftCols(k - l).transpose();
    s += w * (gamma + gamma.transpose());
  }
  return s;
}

// Andrews (1991) AR(1) plug-in bandwidth for the Bartlett kernel, each row
// of e scaled to unit variance first so that units do not weigh in.
double AndrewsBandwidth(const Eigen::MatrixXd& e) {
  const Eigen::Index k = e.cols();
  double num = 0, den = 0;
  for (Eigen::Index a = 0; a < e.rows(); ++a) {
    const Eigen::VectorXd row = e.row(a).transpose();
    const double scale = row.norm();
    if (!(scale > 0)) continue;
    const Eigen::VectorXd z = row / scale;
    const double lag0 = z.head(k - 1).squaredNorm();
    if (!(lag0 > 0)) continue;
    const double rho = std::clamp(z.tail(k - 1).dot(z.head(k - 1)) / lag0, -0.97, 0.97);
    const double var = (z.tail(k - 1) - rho * z.head(k - 1)).squaredNorm() / double(k - 1);
    const double v2 = var * var;
    num += 4 * rho * rho * v2 / (std::pow(1 - rho, 6) * std::pow(1 + rho, 2));
    den += v2 / std::pow(1 - rho, 4);
  }
  if (!(den > 0)) return 0;
  return 1.1447 * std::cbrt(num / den * double(k));
}

}  // namespace

HacResult HacCovariance(const Eigen::MatrixXd& hessian, const ScoreBins& scores,
                        std::size_t samples) {
  const Eigen::MatrixXd& g = scores.bins();
  const Eigen::Index p = g.rows(), k = g.cols();
  HacResult out;
  Eigen::MatrixXd s;
  if (k < 8) {
    s = g * g.transpose();
  } else {
    // VAR(1) prewhitening: g_k = A g_{k−1} + e_k, A's singular values capped
    // at 0.97 (Andrews & Monahan 1992) so that recolouring stays bounded.
    const auto g0 = g.leftCols(k - 1);
    const auto g1 = g.rightCols(k - 1);
    Eigen::MatrixXd sxx = g0 * g0.transpose();
    sxx.diagonal().array() += 1e-12 * std::max(sxx.trace(), 1e-300);
    const Eigen::MatrixXd sxy = g1 * g0.transpose();
    Eigen::MatrixXd a = sxx.ldlt().solve(sxy.transpose()).transpose();
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(a, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::VectorXd sv = svd.singularValues().cwiseMin(0.97);
    a = svd.matrixU() * sv.asDiagonal() * svd.matrixV().transpose();
    const Eigen::MatrixXd e = g1 - a * g0;
    const double bw = AndrewsBandwidth(e);
    const int lags = static_cast<int>(std::clamp(bw, 0.0, double(k) / 8));
    out.bandwidth_bins = lags;
    const Eigen::MatrixXd recolour = (Eigen::MatrixXd::Identity(p, p) - a).inverse();  // (I − A)⁻¹
    s = recolour * NeweyWest(e, lags) * recolour.transpose();
  }
  const Eigen::MatrixXd hinv = hessian.ldlt().solve(Eigen::MatrixXd::Identity(p, p));
  const double n = static_cast<double>(samples);
  const double dof = n > double(p) + 1 ? n / (n - double(p)) : 1.0;
  out.covariance = dof * hinv * s * hinv;
  return out;
}

}  // namespace servodrift::core::internal
