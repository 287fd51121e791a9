// Exact-kinematics prediction by output-error least squares
// (core/exact_fit.h, core/METHOD.md §5.4).
#include "core/exact_fit.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/units.h"

namespace servodrift::core {
namespace {

// Parameters p = (a0, a1, a2, b0, b1, b2, θx0, θy0) in °/h, 1/h, 1/h, °/h,
// 1/h, 1/h, deg, deg.
constexpr int kParams = 8;
// Augmented state y = (θx, θy, S), θ in rad, S = ∂θ/∂p (2 × 8, column k at
// y[2 + 2k], y[3 + 2k]).
constexpr int kDim = 2 + 2 * kParams;
using Vec = Eigen::Matrix<double, kDim, 1>;
using ParamVec = Eigen::Matrix<double, kParams, 1>;
using ParamMat = Eigen::Matrix<double, kParams, kParams>;

// (°/h) → rad/s and (°/h)/° = 1/h → 1/s.
constexpr double kRadPerSPerDegPerH = kRadPerDeg / kSecondsPerHour;
constexpr double kPerSPerPerH = 1.0 / kSecondsPerHour;
constexpr double kArcsecPerRad = kDegPerRad * kArcsecPerDeg;
// Fewest non-empty bins for 8 parameters and a residual.
constexpr std::size_t kMinBins = kParams + 1;
// Levenberg–Marquardt damping: start, factors on success / failure, and the
// value beyond which no descent step is left.
constexpr double kLambda0 = 1e-3;
constexpr double kLambdaDown = 0.3;
constexpr double kLambdaUp = 10;
constexpr double kLambdaMax = 1e10;

ParamVec ToParams(const ExactState& s) {
  ParamVec p;
  p << s.drift.a0_deg_per_h, s.drift.a1_per_h, s.drift.a2_per_h, s.drift.b0_deg_per_h,
      s.drift.b1_per_h, s.drift.b2_per_h, s.theta_x0_deg, s.theta_y0_deg;
  return p;
}

ExactState FromParams(const ParamVec& p, double t0) {
  ExactState s;
  s.t0_unix_s = t0;
  s.drift = {p[0], p[1], p[2], p[3], p[4], p[5]};
  s.theta_x0_deg = p[6];
  s.theta_y0_deg = p[7];
  return s;
}

// Right-hand side of the exact kinematics and, when `sens`, of the forward
// sensitivity equations dS/dt = F_θ S + F_p (core/METHOD.md §5.4):
//   f_x = ωe sin θy + ωdx,  f_y = N / cos θx,  N = −ωe sin θx cos θy + ωdy
//   ∂f_x/∂θx = a1',  ∂f_x/∂θy = ωe cos θy + a2'
//   ∂f_y/∂θx = (−ωe cos θx cos θy + b1')/cos θx + N sin θx / cos² θx
//   ∂f_y/∂θy = (ωe sin θx sin θy + b2') / cos θx
//   ∂f_x/∂(a0, a1, a2) = (k0, k1 θx, k1 θy),
//   ∂f_y/∂(b0, b1, b2) = (k0, k1 θx, k1 θy) / cos θx
// with a1' = a1 k1 etc. in 1/s, k0 = (π/180)/3600, k1 = 1/3600.
Vec Rhs(const ParamVec& p, const Vec& y, bool sens) {
  const double tx = y[0], ty = y[1];
  const double cx = std::cos(tx), sx = std::sin(tx), cy = std::cos(ty), sy = std::sin(ty);
  const double we = kEarthRateRadPerS;
  const double a1 = p[1] * kPerSPerPerH, a2 = p[2] * kPerSPerPerH;
  const double b1 = p[4] * kPerSPerPerH, b2 = p[5] * kPerSPerPerH;
  const double dx = p[0] * kRadPerSPerDegPerH + a1 * tx + a2 * ty;
  const double dy = p[3] * kRadPerSPerDegPerH + b1 * tx + b2 * ty;
  const double n = -we * sx * cy + dy;
  Vec f = Vec::Zero();
  f[0] = we * sy + dx;
  f[1] = n / cx;
  if (!sens) return f;
  const double f00 = a1, f01 = we * cy + a2;
  const double f10 = (-we * cx * cy + b1) / cx + n * sx / (cx * cx);
  const double f11 = (we * sx * sy + b2) / cx;
  for (int k = 0; k < kParams; ++k) {
    const double s0 = y[2 + 2 * k], s1 = y[3 + 2 * k];
    f[2 + 2 * k] = f00 * s0 + f01 * s1;
    f[3 + 2 * k] = f10 * s0 + f11 * s1;
  }
  f[2 + 0] += kRadPerSPerDegPerH;
  f[2 + 2] += kPerSPerPerH * tx;
  f[2 + 4] += kPerSPerPerH * ty;
  f[3 + 6] += kRadPerSPerDegPerH / cx;
  f[3 + 8] += kPerSPerPerH * tx / cx;
  f[3 + 10] += kPerSPerPerH * ty / cx;
  return f;
}

// Fixed-step RK4 (Hairer, Nørsett & Wanner, *Solving ODEs I*, §II.1) from t0
// over `steps` steps of h, keeping y and dy/dt at every node for cubic
// Hermite dense output.
class Trajectory {
 public:
  Trajectory(const ParamVec& p, double h, std::size_t steps, bool sens) : h_(h) {
    y_.reserve(steps + 1);
    f_.reserve(steps + 1);
    Vec y = Vec::Zero();
    y[0] = p[6] * kRadPerDeg;
    y[1] = p[7] * kRadPerDeg;
    if (sens) {
      y[2 + 2 * 6] = kRadPerDeg;  // ∂θx(0)/∂θx0
      y[3 + 2 * 7] = kRadPerDeg;  // ∂θy(0)/∂θy0
    }
    Vec f = Rhs(p, y, sens);
    y_.push_back(y);
    f_.push_back(f);
    for (std::size_t k = 0; k < steps; ++k) {
      const Vec k2 = Rhs(p, y + 0.5 * h * f, sens);
      const Vec k3 = Rhs(p, y + 0.5 * h * k2, sens);
      const Vec k4 = Rhs(p, y + h * k3, sens);
      y += h / 6.0 * (f + 2.0 * k2 + 2.0 * k3 + k4);
      f = Rhs(p, y, sens);
      if (!y.allFinite() || !f.allFinite()) {
        finite_ = false;
        return;
      }
      y_.push_back(y);
      f_.push_back(f);
    }
  }

  bool finite() const { return finite_; }

  // The state at t (s from t0) on the node interval holding it (the first or
  // last interval outside the grid), components [0, n):
  //   y(t_k + s h) = h00 y_k + h10 h y'_k + h01 y_{k+1} + h11 h y'_{k+1}.
  template <int N>
  Eigen::Matrix<double, N, 1> At(double t) const {
    const std::size_t last = y_.size() - 1;
    double u = t / h_;
    std::size_t k = u <= 0 ? 0 : static_cast<std::size_t>(u);
    if (k >= last) k = last == 0 ? 0 : last - 1;
    if (last == 0) return y_[0].template head<N>();
    const double s = u - static_cast<double>(k);
    const double s2 = s * s, s3 = s2 * s;
    const double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s;
    const double h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
    return h00 * y_[k].template head<N>() + (h10 * h_) * f_[k].template head<N>() +
           h01 * y_[k + 1].template head<N>() + (h11 * h_) * f_[k + 1].template head<N>();
  }

 private:
  double h_;
  bool finite_ = true;
  std::vector<Vec> y_, f_;
};

std::size_t StepsFor(double span_s, double h) {
  return static_cast<std::size_t>(std::ceil(std::max(span_s, 0.0) / h)) + 1;
}

struct Bin {
  double n = 0, t = 0, x = 0, y = 0;  // count; mean t (s from t0), θx, θy (deg)
};

std::vector<Bin> BinMeans(const Series& w, double t0, double bin_s) {
  std::vector<Bin> bins;
  if (w.empty()) return bins;
  const double span = w.t_s.back() - t0;
  bins.resize(static_cast<std::size_t>(std::max(0.0, span) / bin_s) + 1);
  for (std::size_t i = 0; i < w.size(); ++i) {
    const double t = w.t_s[i] - t0;
    const std::size_t b =
        std::min(bins.size() - 1, static_cast<std::size_t>(std::max(0.0, t) / bin_s));
    bins[b].n += 1;
    bins[b].t += t;
    bins[b].x += w.theta_x_deg[i];
    bins[b].y += w.theta_y_deg[i];
  }
  std::vector<Bin> out;
  for (Bin b : bins) {
    if (b.n == 0) continue;
    b.t /= b.n;
    b.x /= b.n;
    b.y /= b.n;
    out.push_back(b);
  }
  return out;
}

// Weighted normal equations of the bin residuals r = measured − trajectory
// (arcsec), weight = bin count: cost = Σ n r², H = Σ n JᵀJ, g = Σ n Jᵀr,
// J = ∂(trajectory)/∂p in arcsec per parameter unit.
struct Normal {
  double cost = 0, weight = 0;
  ParamMat h = ParamMat::Zero();
  ParamVec g = ParamVec::Zero();
};

Normal Accumulate(const Trajectory& tr, const std::vector<Bin>& bins, bool with_jacobian) {
  Normal ne;
  for (const Bin& b : bins) {
    if (with_jacobian) {
      const Vec y = tr.At<kDim>(b.t);
      Eigen::Matrix<double, 2, kParams> j;
      for (int k = 0; k < kParams; ++k) {
        j(0, k) = y[2 + 2 * k] * kArcsecPerRad;
        j(1, k) = y[3 + 2 * k] * kArcsecPerRad;
      }
      const Eigen::Vector2d r((b.x * kRadPerDeg - y[0]) * kArcsecPerRad,
                              (b.y * kRadPerDeg - y[1]) * kArcsecPerRad);
      ne.cost += b.n * r.squaredNorm();
      ne.h.noalias() += b.n * j.transpose() * j;
      ne.g.noalias() += b.n * j.transpose() * r;
    } else {
      const Eigen::Vector2d y = tr.At<2>(b.t);
      const double rx = (b.x * kRadPerDeg - y[0]) * kArcsecPerRad;
      const double ry = (b.y * kRadPerDeg - y[1]) * kArcsecPerRad;
      ne.cost += b.n * (rx * rx + ry * ry);
    }
    ne.weight += b.n;
  }
  return ne;
}

}  // namespace

namespace {

// Calls put(i, θx, θy) (deg) with the exact trajectory from `state` at each
// t_s[i], NaN angles when the trajectory is not finite.
template <typename Put>
void TraceExact(const ExactState& state, const std::vector<double>& t_s, double step_s, Put put) {
  if (t_s.empty()) return;
  const Trajectory tr(ToParams(state), step_s, StepsFor(t_s.back() - state.t0_unix_s, step_s),
                      false);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t i = 0; i < t_s.size(); ++i) {
    if (!tr.finite()) {
      put(i, nan, nan);
      continue;
    }
    const Eigen::Vector2d y = tr.At<2>(t_s[i] - state.t0_unix_s);
    put(i, y[0] * kDegPerRad, y[1] * kDegPerRad);
  }
}

}  // namespace

// Written straight into rx and ry: no trajectory arrays in between.
void ExactResiduals(const ExactState& state, const Series& window, double step_s,
                    std::vector<double>* rx, std::vector<double>* ry) {
  rx->resize(window.size());
  ry->resize(window.size());
  TraceExact(state, window.t_s, step_s, [&](std::size_t i, double x_deg, double y_deg) {
    (*rx)[i] = (window.theta_x_deg[i] - x_deg) * kArcsecPerDeg;
    (*ry)[i] = (window.theta_y_deg[i] - y_deg) * kArcsecPerDeg;
  });
}

ExactTrajectory IntegrateExact(const ExactState& state, const std::vector<double>& t_s,
                               double step_s) {
  ExactTrajectory out;
  out.theta_x_deg.resize(t_s.size());
  out.theta_y_deg.resize(t_s.size());
  TraceExact(state, t_s, step_s, [&](std::size_t i, double x_deg, double y_deg) {
    out.theta_x_deg[i] = x_deg;
    out.theta_y_deg[i] = y_deg;
  });
  return out;
}

Evaluation EvaluateExact(const ExactState& state, const Series& window, double step_s) {
  Evaluation out;
  out.t_s = window.t_s;
  ExactResiduals(state, window, step_s, &out.inner_arcsec, &out.outer_arcsec);
  out.inner = ComputeResidualStats(out.t_s, out.inner_arcsec);
  out.outer = ComputeResidualStats(out.t_s, out.outer_arcsec);
  return out;
}

Result<ExactFit> FitExact(const Series& window, const ExactState& start,
                          const ExactFitOptions& options) {
  if (!(options.bin_s > 0) || !(options.step_s > 0) || !std::isfinite(options.bin_s) ||
      !std::isfinite(options.step_s)) {
    return Error{ErrorCode::kBadOption, "exact fit: bin and step must be > 0"};
  }
  const double t0 = start.t0_unix_s;
  const std::vector<Bin> bins = BinMeans(window, t0, options.bin_s);
  if (bins.size() < kMinBins) {
    return Error{ErrorCode::kWindowTooShort, "exact fit: fewer than 9 non-empty bins"};
  }
  const std::size_t steps = StepsFor(bins.back().t, options.step_s);

  // Levenberg–Marquardt on the column-scaled normal equations (Nocedal &
  // Wright, *Numerical Optimization*, 2nd ed., §10.3; Marquardt 1963):
  //   (D⁻½ H D⁻½ + λ I) δ̃ = D⁻½ g,  δ = D⁻½ δ̃,  D = diag H;
  // a step is accepted when it lowers the cost, λ then shrinks, else grows.
  ParamVec p = ToParams(start);
  Trajectory tr(p, options.step_s, steps, true);
  if (!tr.finite())
    return Error{ErrorCode::kDegenerate, "exact fit: non-finite trajectory at the start"};
  Normal ne = Accumulate(tr, bins, true);
  double lambda = kLambda0;
  ExactFit fit;
  fit.bins = bins.size();
  fit.bin_s = options.bin_s;
  fit.step_s = options.step_s;
  for (int it = 0; it < options.max_iterations; ++it) {
    fit.iterations = it + 1;
    const ParamVec d = ne.h.diagonal().cwiseMax(std::numeric_limits<double>::min()).cwiseSqrt();
    const ParamMat hs = ne.h.array() / (d * d.transpose()).array();
    ParamMat a = hs;
    a.diagonal().array() += lambda;
    const Eigen::LDLT<ParamMat> ldlt(a);
    if (ldlt.info() != Eigen::Success)
      return Error{ErrorCode::kDegenerate, "exact fit: singular normal matrix"};
    const ParamVec step = ldlt.solve(ne.g.cwiseQuotient(d)).cwiseQuotient(d);
    if (!step.allFinite()) return Error{ErrorCode::kDegenerate, "exact fit: non-finite step"};
    // rms change of the fitted curve over the bins: √(δᵀHδ / Σn), arcsec.
    const double moved = std::sqrt(std::max(0.0, step.dot(ne.h * step)) / ne.weight);
    const ParamVec trial = p + step;
    Trajectory tr_trial(trial, options.step_s, steps, true);
    const Normal ne_trial = tr_trial.finite() ? Accumulate(tr_trial, bins, true) : Normal{};
    if (tr_trial.finite() && ne_trial.cost <= ne.cost) {
      p = trial;
      ne = ne_trial;
      lambda = std::max(lambda * kLambdaDown, 1e-12);
      if (moved < options.step_tol_arcsec) {
        fit.converged = true;
        break;
      }
    } else {
      // No descent: at the minimum (to rounding) when the proposed step is
      // already below the tolerance, else damp more.
      if (moved < options.step_tol_arcsec) {
        fit.converged = true;
        break;
      }
      lambda *= kLambdaUp;
      if (lambda > kLambdaMax) break;
    }
  }
  fit.state = FromParams(p, t0);
  fit.bin_rms_arcsec = std::sqrt(ne.cost / ne.weight);

  // Only the statistics of the fit window's residuals are kept.
  std::vector<double> rx, ry;
  ExactResiduals(fit.state, window, options.step_s, &rx, &ry);
  fit.fit_inner = ComputeResidualStats(window.t_s, rx);
  fit.fit_outer = ComputeResidualStats(window.t_s, ry);
  return fit;
}

}  // namespace servodrift::core
