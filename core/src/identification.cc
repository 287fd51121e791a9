// Identification of the servo drift model. Equations: core/identification.h,
// core/METHOD.md §2–§3, the paper's eqs. 16–18.
//
// Internal units: time u in hours from t0, angles in degrees, ω in rad/h,
// σ in 1/h. They keep the normal equations well scaled (u ≤ 48, ω ≈ 0.26)
// and are converted to the public units (rad/s, 1/s, °/h) only at the end.
#include "core/identification.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <numbers>
#include <unsupported/Eigen/FFT>

#include "core/src/noise_model.h"
#include "core/units.h"

namespace servodrift::core {

const char* MethodName(Method m) { return m == Method::kPaper ? "paper" : "refined"; }

const char* CoordinatesName(Coordinates c) { return c == Coordinates::kAngles ? "angles" : "cone"; }

Result<Method> ParseMethod(const std::string& name) {
  if (name == "refined") return Method::kRefined;
  if (name == "paper") return Method::kPaper;
  return Error{ErrorCode::kBadMethod, "unknown method '" + name + "' (expected refined or paper)"};
}

namespace {

using Vec4 = Eigen::Matrix<double, 4, 1>;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Vec10 = Eigen::Matrix<double, 10, 1>;
using Mat10 = Eigen::Matrix<double, 10, 10>;

constexpr double kMinSpanS = 6 * kSecondsPerHour;
constexpr std::size_t kMinSamples = 20;
constexpr double kMaxMeanIntervalS = 600;
constexpr double kEarthRateRadPerH = kEarthRatePerH;
constexpr double kTwoPi = 2 * std::numbers::pi;

// e^{σu}·(sin ωu, cos ωu) along increasing u without a transcendental call
// per sample: consecutive samples are rotated and scaled by the increment,
// whose sin, cos and exp are exact to double precision by their Taylor
// series for |ω Δu|, |σ Δu| < 1e-3 (errors below x⁵/120). The state is
// re-anchored with std:: functions every kAnchor samples and after any
// larger step, so rounding cannot accumulate beyond ~1e-14.
class Phasor {
 public:
  Phasor(double omega, double sigma) : omega_(omega), sigma_(sigma) {}

  // Advances to u (≥ the previous u) and returns e^{σu} sin ωu, e^{σu} cos ωu.
  void At(double u, double* es, double* ec) {
    const double a = omega_ * (u - u_), g = sigma_ * (u - u_);
    if (count_++ % kAnchor == 0 || std::abs(a) >= 1e-3 || std::abs(g) >= 1e-3) {
      const double e = std::exp(sigma_ * u);
      s_ = e * std::sin(omega_ * u);
      c_ = e * std::cos(omega_ * u);
    } else {
      const double a2 = a * a;
      const double sa = a * (1 - a2 / 6 * (1 - a2 / 20));
      const double ca = 1 - a2 / 2 * (1 - a2 / 12);
      const double eg = 1 + g * (1 + g / 2 * (1 + g / 3 * (1 + g / 4)));
      const double s = s_ * ca + c_ * sa, c = c_ * ca - s_ * sa;
      s_ = eg * s;
      c_ = eg * c;
    }
    u_ = u;
    *es = s_;
    *ec = c_;
  }

 private:
  static constexpr unsigned kAnchor = 256;
  double omega_, sigma_;
  double u_ = 0, s_ = 0, c_ = 1;
  unsigned count_ = 0;
};

// A window in internal units, with per-point weights (1 for raw samples, the
// sample count for bin means).
struct Data {
  std::vector<double> u, x, y, w;
  std::size_t size() const { return u.size(); }
  double span() const { return u.empty() ? 0 : u.back() - u.front(); }
};

Result<Data> Prepare(const Series& s, double t0_unix_s) {
  if (Result<bool> v = ValidateSeries(s); !v) return v.error();
  const std::size_t n = s.size();
  const double span_s = n > 0 ? s.t_s.back() - s.t_s.front() : 0;
  if (n < kMinSamples || span_s < kMinSpanS) {
    return Error{ErrorCode::kWindowTooShort, "fit window holds " + std::to_string(n) +
                                                 " samples over " +
                                                 std::to_string(span_s / kSecondsPerHour) +
                                                 " h; at least 20 samples over 6 h are needed"};
  }
  if (span_s / double(n - 1) > kMaxMeanIntervalS) {
    return Error{ErrorCode::kWindowTooSparse, "fit window averages one sample per " +
                                                  std::to_string(span_s / double(n - 1)) +
                                                  " s; at least one per 600 s is needed"};
  }
  Data d;
  d.u.resize(n);
  for (std::size_t i = 0; i < n; ++i) d.u[i] = (s.t_s[i] - t0_unix_s) / kSecondsPerHour;
  d.x = s.theta_x_deg;
  d.y = s.theta_y_deg;
  d.w.assign(n, 1.0);
  return d;
}

// Bin means over bins of width `width` hours (empty bins dropped). Used for
// the initial search only; the final fit always uses every sample.
Data Bin(const Data& d, double width) {
  Data b;
  const double origin = d.u.front();
  std::size_t i = 0;
  while (i < d.size()) {
    const auto k = std::floor((d.u[i] - origin) / width);
    double su = 0, sx = 0, sy = 0, c = 0;
    while (i < d.size() && std::floor((d.u[i] - origin) / width) == k) {
      su += d.u[i];
      sx += d.x[i];
      sy += d.y[i];
      c += 1;
      ++i;
    }
    b.u.push_back(su / c);
    b.x.push_back(sx / c);
    b.y.push_back(sy / c);
    b.w.push_back(c);
  }
  return b;
}

// Nonlinear parameters and the linear coefficients of the refined model:
//   θx = cx0 + cx1 u + e^{σu}(cx2 sin ωu + cx3 cos ωu)
//   θy = cy0 + cy1 u + e^{σu}(cy2 sin ωu + cy3 cos ωu)
struct Params {
  Vec4 cx = Vec4::Zero(), cy = Vec4::Zero();
  double omega = kEarthRateRadPerH;
  double sigma = 0;

  Vec10 Pack() const {
    Vec10 v;
    v << cx, cy, omega, sigma;
    return v;
  }
  static Params Unpack(const Vec10& v) {
    Params p;
    p.cx = v.segment<4>(0);
    p.cy = v.segment<4>(4);
    p.omega = v(8);
    p.sigma = v(9);
    return p;
  }
};

// Variable projection step: for fixed (ω, σ), the linear least squares for
// both axes on the shared basis [1, u, e^{σu} sin ωu, e^{σu} cos ωu].
// Returns the coefficients; *cost receives Σ w (rx² + ry²).
Params SolveLinear(const Data& d, double omega, double sigma, double* cost) {
  Eigen::Matrix4d ata = Eigen::Matrix4d::Zero();
  Vec4 atx = Vec4::Zero(), aty = Vec4::Zero();
  double xx = 0, yy = 0;
  Phasor ph(omega, sigma);
  for (std::size_t i = 0; i < d.size(); ++i) {
    double es, ec;
    ph.At(d.u[i], &es, &ec);
    const Vec4 a(1.0, d.u[i], es, ec);
    ata.noalias() += (d.w[i] * a) * a.transpose();
    atx += d.w[i] * d.x[i] * a;
    aty += d.w[i] * d.y[i] * a;
    xx += d.w[i] * d.x[i] * d.x[i];
    yy += d.w[i] * d.y[i] * d.y[i];
  }
  const auto ldlt = ata.ldlt();
  Params p;
  p.omega = omega;
  p.sigma = sigma;
  p.cx = ldlt.solve(atx);
  p.cy = ldlt.solve(aty);
  // Residual sum of squares of a least-squares solution: yᵀy − cᵀAᵀy. Its
  // cancellation costs ~1e-9 relative here, ample for ranking frequencies.
  if (cost) *cost = (xx - p.cx.dot(atx)) + (yy - p.cy.dot(aty));
  return p;
}

// One pass over the data at p: Gauss–Newton normal equations H = JᵀWJ,
// g = JᵀWr and the cost.
struct Pass {
  Mat10 h = Mat10::Zero();
  Mat10 hx = Mat10::Zero(), hy = Mat10::Zero();  // each axis's share of h
  Vec10 g = Vec10::Zero();
  double cost = 0;
  double ss_x = 0, ss_y = 0;  // Σ w r² per axis
};

// Each axis's Jacobian row is a fixed linear map of the shared basis
//   b = [1, u, es, ec, u·es, u·ec],  es = e^{σu} sin ωu, ec = e^{σu} cos ωu:
// ∂/∂c0..c3 = b0..b3, ∂/∂ω = c2·u·ec − c3·u·es, ∂/∂σ = c2·u·es + c3·u·ec
// (J = b·M). So H = Mᵀ(Σ w bbᵀ)M, g = Mᵀ Σ w r b, and Σ w bbᵀ needs only
// the 18 moments Σ w u^k f, k ≤ 2, f ∈ {1, s, c, s², sc, c²}: the pass costs
// ~40 flops a sample instead of two 6×6 outer products.
Mat6 JacobianMap(const Vec4& c) {
  Mat6 m = Mat6::Zero();
  m.topLeftCorner<4, 4>().setIdentity();
  m(5, 4) = c(2);
  m(4, 4) = -c(3);
  m(4, 5) = c(2);
  m(5, 5) = c(3);
  return m;
}

Pass Accumulate(const Data& d, const Params& p) {
  double mom[3][6] = {};  // [power of u][1, s, c, ss, sc, cc]
  Vec6 rbx = Vec6::Zero(), rby = Vec6::Zero();
  double ssx = 0, ssy = 0;
  Phasor ph(p.omega, p.sigma);
  for (std::size_t i = 0; i < d.size(); ++i) {
    const double u = d.u[i], w = d.w[i];
    double es, ec;
    ph.At(u, &es, &ec);
    const double rx = d.x[i] - (p.cx(0) + p.cx(1) * u + p.cx(2) * es + p.cx(3) * ec);
    const double ry = d.y[i] - (p.cy(0) + p.cy(1) * u + p.cy(2) * es + p.cy(3) * ec);
    const double f[6] = {1.0, es, ec, es * es, es * ec, ec * ec};
    const double wu = w * u, wuu = wu * u;
    for (int k = 0; k < 6; ++k) {
      mom[0][k] += w * f[k];
      mom[1][k] += wu * f[k];
      mom[2][k] += wuu * f[k];
    }
    Vec6 b;
    b << 1.0, u, es, ec, u * es, u * ec;
    rbx += (w * rx) * b;
    rby += (w * ry) * b;
    ssx += w * rx * rx;
    ssy += w * ry * ry;
  }
  // Gram matrix of b from the moments: b_i = u^{k_i} f_i.
  constexpr int kPow[6] = {0, 1, 0, 0, 1, 1};
  constexpr int kFun[6] = {0, 0, 1, 2, 1, 2};                     // 1, 1, s, c, s, c
  constexpr int kProd[3][3] = {{0, 1, 2}, {1, 3, 4}, {2, 4, 5}};  // f_i·f_j
  Mat6 gram;
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) gram(i, j) = mom[kPow[i] + kPow[j]][kProd[kFun[i]][kFun[j]]];
  }
  const Mat6 mx = JacobianMap(p.cx), my = JacobianMap(p.cy);
  const Mat6 hx = mx.transpose() * gram * mx, hy = my.transpose() * gram * my;
  const Vec6 gx = mx.transpose() * rbx, gy = my.transpose() * rby;
  // Scatter the two 6×6 blocks (x: params 0–3, 8, 9; y: 4–7, 8, 9).
  constexpr std::array<int, 6> kIx{0, 1, 2, 3, 8, 9}, kIy{4, 5, 6, 7, 8, 9};
  Pass out;
  for (int a = 0; a < 6; ++a) {
    out.g(kIx[a]) += gx(a);
    out.g(kIy[a]) += gy(a);
    for (int b = 0; b < 6; ++b) {
      out.hx(kIx[a], kIx[b]) += hx(a, b);
      out.hy(kIy[a], kIy[b]) += hy(a, b);
    }
  }
  out.h = out.hx + out.hy;
  out.ss_x = ssx;
  out.ss_y = ssy;
  out.cost = ssx + ssy;
  return out;
}

// The 10 × 12 map from the shared basis of each axis, [b (x), b (y)], to
// the Jacobian rows J = Mᵀb scattered into the 10 parameters.
Eigen::MatrixXd ScoreMap(const Params& p) {
  const Mat6 mx = JacobianMap(p.cx), my = JacobianMap(p.cy);
  Eigen::MatrixXd t = Eigen::MatrixXd::Zero(10, 12);
  constexpr std::array<int, 6> kIx{0, 1, 2, 3, 8, 9}, kIy{4, 5, 6, 7, 8, 9};
  for (int a = 0; a < 6; ++a) {
    t.block<1, 6>(kIx[a], 0) += mx.col(a).transpose();
    t.block<1, 6>(kIy[a], 6) += my.col(a).transpose();
  }
  return t;
}

// A step is negligible when ω and σ move by ≤ 1e-10·ω (rad/h, 1/h) and every
// linear coefficient by ≤ 1e-9 (degrees, °/h), times `slack`.
bool NegligibleStep(const Vec10& step, double omega, double slack) {
  return std::abs(step(8)) <= slack * 1e-10 * std::abs(omega) &&
         std::abs(step(9)) <= slack * 1e-10 * std::abs(omega) &&
         step.head<8>().cwiseAbs().maxCoeff() <= slack * 1e-9;
}

struct Solution {
  Params p;
  Pass pass;  // at p
  int iterations = 0;
  bool converged = false;
};

// Levenberg–Marquardt on all 10 parameters (equivalent at the optimum to
// variable projection on (ω, σ), and it yields the full Jacobian for the
// covariance). Each iteration is one pass over the data.
Solution LevenbergMarquardt(const Data& d, Params p, int max_iterations) {
  auto pass_at = [&](const Params& q) { return Accumulate(d, q); };
  Solution s{p, pass_at(p)};
  double lambda = 1e-9;
  for (int it = 0; it < max_iterations; ++it) {
    s.iterations = it + 1;
    Mat10 a = s.pass.h;
    a.diagonal() *= 1.0 + lambda;
    const Vec10 step = a.ldlt().solve(s.pass.g);
    if (!step.allFinite()) break;
    // Converged when the undamped Gauss–Newton step is negligible (the damped
    // one shrinks with λ and would prove nothing): the pass at s.p is then
    // the optimum's.
    const Vec10 gauss_newton = s.pass.h.ldlt().solve(s.pass.g);
    if (NegligibleStep(gauss_newton, s.p.omega, 1.0)) {
      s.converged = true;
      break;
    }
    const Params q = Params::Unpack(s.p.Pack() + step);
    const Pass trial = pass_at(q);
    if (trial.cost <= s.pass.cost) {
      const double rel_cost = (s.pass.cost - trial.cost) / std::max(trial.cost, 1e-300);
      s.p = q;
      s.pass = trial;
      lambda = std::max(lambda / 10, 1e-12);
      if (rel_cost < 1e-14) {
        s.converged = true;
        break;
      }
    } else {
      lambda = std::max(lambda * 10, 1e-6);
      if (lambda > 1e8) {
        // No descent possible: at the optimum to rounding if the undamped
        // step is small, otherwise stuck.
        s.converged = NegligibleStep(gauss_newton, s.p.omega, 1e3);
        break;
      }
    }
  }
  return s;
}

// Noise bins of a fit window (core/METHOD.md §4.1): ~1024 over the window.
constexpr int kFitNoiseBins = 1024;

// The noise of one axis in the public units (internal: degrees, hours).
AxisNoise ToAxisNoise(const internal::NoiseParams& n) {
  AxisNoise a;
  a.white_arcsec = std::sqrt(std::max(n.white_var, 0.0)) * kArcsecPerDeg;
  a.arw_arcsec_per_sqrt_h = std::sqrt(std::max(n.rw_q, 0.0)) * kArcsecPerDeg;
  a.gm_sigma_arcsec_per_h = std::sqrt(std::max(n.gm_var, 0.0)) * kArcsecPerDeg;
  a.gm_tau_s = n.gm_tau * kSecondsPerHour;
  return a;
}

// One axis of a least-squares fit under the noise identified from its own
// residuals (core/METHOD.md §4.2): S = Cov(Σ_i J_i e_i), so that
// Cov(p̂) = H⁻¹ (Σ_axes S) H⁻¹ (the axes' noises independent).
struct AxisScores {
  Eigen::MatrixXd s;
  AxisNoise noise;
};
AxisScores ScoresUnderNoise(const internal::BinnedAxis& b, const internal::NoiseParams& n,
                            const Eigen::MatrixXd& jtj) {
  return {internal::ScoreCovariance(b, n, jtj), ToAxisNoise(n)};
}
AxisScores ScoresUnderNoise(const internal::BinnedAxis& b, const Eigen::MatrixXd& jtj) {
  return ScoresUnderNoise(b, internal::IdentifyNoise(b), jtj);
}

Eigen::MatrixXd Sandwich(const Eigen::MatrixXd& h, const Eigen::MatrixXd& s) {
  const Eigen::MatrixXd hinv = h.ldlt().solve(Eigen::MatrixXd::Identity(h.rows(), h.cols()));
  return hinv * s * hinv;
}

double Se(const Eigen::VectorXd& grad, const Eigen::MatrixXd& cov) {
  const double v = grad.dot(cov * grad);
  return v > 0 ? std::sqrt(v) : 0.0;
}

// Amplitude and phase of c_s sin + c_c cos (θx convention sin(ωt + φ)):
// α = √(c_s² + c_c²), φ = atan2(c_c, c_s).
// For θy's convention cos(ωt + φ) pass (c_c, −c_s).
struct Polar {
  double amplitude, phase;
  double d_amp_d_a, d_amp_d_b, d_phase_d_a, d_phase_d_b;  // w.r.t. (a, b)
};
Polar ToPolar(double a, double b) {  // a: cos φ part, b: sin φ part
  const double r2 = a * a + b * b, r = std::sqrt(r2);
  double phase = std::atan2(b, a);
  if (phase <= -std::numbers::pi) phase += 2 * std::numbers::pi;  // (−π, π]
  return {r, phase, a / r, b / r, -b / r2, a / r2};
}

double CondOfScaled(const Eigen::MatrixXd& h) {
  const Eigen::VectorXd dinv = h.diagonal().cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd hs = dinv.asDiagonal() * h * dinv.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(hs, Eigen::EigenvaluesOnly);
  const double lo = es.eigenvalues().minCoeff(), hi = es.eigenvalues().maxCoeff();
  return lo > 0 ? std::sqrt(hi / lo) : INFINITY;
}

// Periodogram-style scan: variable-projection cost at σ = 0 over a grid of
// ω. Returns the grid and costs.
struct Scan {
  std::vector<double> omega, cost;
};
Scan ScanFrequencies(const Data& bins) {
  Scan s;
  // One day holds about one cycle, so the cost is broad in ω: a step of
  // 2.5 % of ωe finds every basin.
  constexpr int kSteps = 40;
  for (int k = 0; k <= kSteps; ++k) {
    const double w = kEarthRateRadPerH * (0.5 + 1.0 * k / kSteps);
    double c = 0;
    SolveLinear(bins, w, 0, &c);
    s.omega.push_back(w);
    s.cost.push_back(c);
  }
  return s;
}

// Cone coordinates in degree-equivalents (Coordinates::kCone).
Data ToCone(const Data& d) {
  Data c = d;
  for (std::size_t i = 0; i < d.size(); ++i) {
    c.x[i] = std::sin(d.x[i] * kRadPerDeg) * kDegPerRad;
    c.y[i] = std::tan(d.y[i] * kRadPerDeg) * kDegPerRad;
  }
  return c;
}

AnglePair FromCone(double x_deg, double y_deg) {
  return {std::asin(std::clamp(x_deg * kRadPerDeg, -1.0, 1.0)) * kDegPerRad,
          std::atan(y_deg * kRadPerDeg) * kDegPerRad};
}

// The best binned solution for one choice of coordinates.
struct Start {
  Solution solution;
  const char* how = "sidereal";
  double scan_best = kEarthRateRadPerH;
};

Start SearchStart(const Data& bins) {
  // Candidates: the sidereal rate (ω ≈ ωe for any real gyro, core/METHOD.md §1) and
  // the three lowest local minima of the scan.
  const Scan scan = ScanFrequencies(bins);
  std::vector<std::pair<double, double>> minima;  // (cost, ω)
  for (std::size_t k = 1; k + 1 < scan.cost.size(); ++k) {
    if (scan.cost[k] <= scan.cost[k - 1] && scan.cost[k] <= scan.cost[k + 1]) {
      minima.emplace_back(scan.cost[k], scan.omega[k]);
    }
  }
  std::sort(minima.begin(), minima.end());
  const double scan_best = minima.empty() ? kEarthRateRadPerH : minima.front().second;
  std::vector<std::pair<const char*, double>> starts{{"sidereal", kEarthRateRadPerH}};
  for (std::size_t k = 0; k < minima.size() && k < 3; ++k) {
    starts.emplace_back("periodogram", minima[k].second);
  }

  Solution best;
  best.pass.cost = INFINITY;
  const char* how = "sidereal";
  double best_cost = INFINITY;
  for (const auto& [name, w] : starts) {
    const Params p0 = SolveLinear(bins, w, 0, nullptr);
    const Solution s = LevenbergMarquardt(bins, p0, 100);
    if (std::isfinite(s.pass.cost) && s.pass.cost < best_cost * (1 - 1e-9) && s.p.omega > 0) {
      best_cost = s.pass.cost;
      best = s;
      how = name;
    }
  }
  return {best, how, scan_best};
}

Result<ModelFit> FitRefined(const Data& raw, double t0, const FitOptions& opt) {
  // Search each coordinate system on bin means (cheap, and bin means show
  // a harmonic misfit above the averaged-down noise), keep the better.
  Coordinates coords = Coordinates::kAngles;
  Start start;
  double start_cost = INFINITY;
  // The search runs on ≤ 512 bin means; the cone transform of bin means
  // differs from the mean of transforms by ~1e-10 relative, immaterial for
  // a starting point.
  const Data raw_bins = raw.size() > 1024 ? Bin(raw, raw.span() / 512) : raw;
  for (Coordinates c : {Coordinates::kAngles, Coordinates::kCone}) {
    const Start st = SearchStart(c == Coordinates::kAngles ? raw_bins : ToCone(raw_bins));
    if (st.solution.pass.cost < start_cost) {
      start_cost = st.solution.pass.cost;
      start = st;
      coords = c;
    }
  }
  if (!std::isfinite(start_cost)) {
    return Error{ErrorCode::kNoConvergence, "no starting frequency led to a finite fit"};
  }
  const Data cone = coords == Coordinates::kCone ? ToCone(raw) : Data{};
  const Data& d = coords == Coordinates::kAngles ? raw : cone;
  const char* how = start.how;
  const double scan_best = start.scan_best;

  // Polish on every sample.
  Solution s = LevenbergMarquardt(d, start.solution.p, opt.max_iterations);
  const Params& p = s.p;
  if (!s.converged || !p.Pack().allFinite() || !(p.omega > 0)) {
    return Error{ErrorCode::kNoConvergence, "the nonlinear fit did not converge in " +
                                                std::to_string(s.iterations) + " iterations"};
  }
  // Residuals and Jacobian rows at the optimum, binned per axis for the
  // noise model and the covariance (core/METHOD.md §4).
  const int bins = internal::NoiseBins(d.size(), kFitNoiseBins);
  const double span = d.span() * (1 + 1e-12);
  internal::BinnedAxis bx(6, d.u.front(), span, bins), by(6, d.u.front(), span, bins);
  {
    Phasor ph(p.omega, p.sigma);
    for (std::size_t i = 0; i < d.size(); ++i) {
      const double u = d.u[i];
      double es, ec;
      ph.At(u, &es, &ec);
      const double rx = d.x[i] - (p.cx(0) + p.cx(1) * u + p.cx(2) * es + p.cx(3) * ec);
      const double ry = d.y[i] - (p.cy(0) + p.cy(1) * u + p.cy(2) * es + p.cy(3) * ec);
      Vec6 b;
      b << 1.0, u, es, ec, u * es, u * ec;
      bx.Add(u, rx, b);
      by.Add(u, ry, b);
    }
    const Eigen::MatrixXd map = ScoreMap(p);
    bx.Map(map.leftCols(6));
    by.Map(map.rightCols(6));
  }
  const Eigen::MatrixXd h = s.pass.h;
  internal::NoiseParams nx = internal::IdentifyNoise(bx), ny = internal::IdentifyNoise(by);
  AxisScores sx = ScoresUnderNoise(bx, nx, s.pass.hx), sy = ScoresUnderNoise(by, ny, s.pass.hy);
  const Eigen::MatrixXd additive_cov = Sandwich(h, sx.s + sy.s);
  // The random drift's walk rotated into both angles by the oscillator
  // (core/METHOD.md §4.2): the per-axis walks replaced by one isotropic
  // rotated walk.
  const auto rotated_cov = [&] {
    internal::NoiseParams wx = nx, wy = ny;
    wx.rw_q = wy.rw_q = 0;
    wx.gm_var = wy.gm_var = 0;
    // The Gauss–Markov rate, like the walk, is one isotropic rotated
    // term: the two axes' variances averaged, their correlation times
    // averaged with those variances as weights.
    const double gm_var = 0.5 * (nx.gm_var + ny.gm_var);
    const double gm_tau =
        gm_var > 0 ? (nx.gm_var * nx.gm_tau + ny.gm_var * ny.gm_tau) / (nx.gm_var + ny.gm_var) : 0;
    return Sandwich(
        h, internal::ScoreCovariance(bx, wx, s.pass.hx) +
               internal::ScoreCovariance(by, wy, s.pass.hy) +
               internal::RotatedWalkCovariance(bx, by, 0.5 * (nx.rw_q + ny.rw_q), p.omega) +
               internal::RotatedGaussMarkovCovariance(bx, by, gm_var, gm_tau, p.omega));
  };
  // Cone coordinates: exact-kinematics motion, so the walk is rotated. In
  // angle coordinates the walk may be either: a record that moves like the
  // exact kinematics is fitted in angles too when a strong walk, not the
  // cone's harmonic misfit, decides the coordinates (under 3″/√h on ~40 %
  // of seeds, whose ωd was then covered on 78–85 % with the additive walk),
  // and the residuals' structure function does not tell the two
  // geometries apart. So the covariance is an upper bound of both.
  const bool drift = nx.rw_q + ny.rw_q + nx.gm_var + ny.gm_var > 0;
  const Eigen::MatrixXd cov =
      coords == Coordinates::kCone
          ? rotated_cov()
          : (drift ? internal::CovarianceUpperBound(additive_cov, rotated_cov()) : additive_cov);
  if (!cov.allFinite()) return Error{ErrorCode::kDegenerate, "the model's Jacobian is singular"};

  ModelFit f;
  f.method = Method::kRefined;
  f.coordinates = coords;
  f.t0_unix_s = t0;
  const auto unit = [](int i) {
    Eigen::VectorXd g = Eigen::VectorXd::Zero(10);
    g(i) = 1;
    return g;
  };
  f.omega_d_rad_s = {p.omega / kSecondsPerHour, Se(unit(8), cov) / kSecondsPerHour};
  f.sigma_per_s = {p.sigma / kSecondsPerHour, Se(unit(9), cov) / kSecondsPerHour};
  const double wn = std::hypot(p.omega, p.sigma);
  Eigen::VectorXd g = Eigen::VectorXd::Zero(10);
  g(8) = p.omega / wn;
  g(9) = p.sigma / wn;
  f.omega_rad_s = {wn / kSecondsPerHour, Se(g, cov) / kSecondsPerHour};
  g.setZero();
  g(8) = -p.sigma * p.omega / (wn * wn * wn);
  g(9) = p.omega * p.omega / (wn * wn * wn);
  f.zeta = {p.sigma / wn, Se(g, cov)};

  // Rows of ∂(reported parameter)/∂(packed parameter), in CurveParam order.
  Eigen::MatrixXd to_curve = Eigen::MatrixXd::Zero(CurveParam::kCount, 10);
  to_curve.row(CurveParam::kOmegaD) = unit(8).transpose() / kSecondsPerHour;
  to_curve.row(CurveParam::kSigma) = unit(9).transpose() / kSecondsPerHour;
  auto axis = [&](int base, bool cos_convention) {
    AxisModel m;
    m.offset_deg = {p.Pack()(base), Se(unit(base), cov)};
    m.trend_deg_per_h = {p.Pack()(base + 1), Se(unit(base + 1), cov)};
    const double cs = p.Pack()(base + 2), cc = p.Pack()(base + 3);
    // θx: cs = α cos φ, cc = α sin φ.  θy: cc = β cos φ, cs = −β sin φ.
    const Polar pol = cos_convention ? ToPolar(cc, -cs) : ToPolar(cs, cc);
    Eigen::VectorXd ga = Eigen::VectorXd::Zero(10), gp = Eigen::VectorXd::Zero(10);
    if (cos_convention) {
      ga(base + 3) = pol.d_amp_d_a;
      ga(base + 2) = -pol.d_amp_d_b;
      gp(base + 3) = pol.d_phase_d_a;
      gp(base + 2) = -pol.d_phase_d_b;
    } else {
      ga(base + 2) = pol.d_amp_d_a;
      ga(base + 3) = pol.d_amp_d_b;
      gp(base + 2) = pol.d_phase_d_a;
      gp(base + 3) = pol.d_phase_d_b;
    }
    m.amplitude_deg = {pol.amplitude, Se(ga, cov)};
    m.phase_rad = {pol.phase, Se(gp, cov)};
    const int row = base == 0 ? CurveParam::kInnerOffset : CurveParam::kOuterOffset;
    to_curve.row(row) = unit(base).transpose();
    to_curve.row(row + 1) = unit(base + 1).transpose();
    to_curve.row(row + 2) = ga.transpose();
    to_curve.row(row + 3) = gp.transpose();
    m.sigma_per_s = {p.sigma / kSecondsPerHour, Se(unit(9), cov) / kSecondsPerHour};
    return m;
  };
  f.inner = axis(0, false);
  f.outer = axis(4, true);
  {
    Eigen::MatrixXd c = to_curve * cov * to_curve.transpose();
    c = (0.5 * (c + c.transpose())).eval();  // exactly symmetric
    f.curve_covariance.resize(static_cast<std::size_t>(c.size()));
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
        f.curve_covariance.data(), c.rows(), c.cols()) = c;
  }

  FitDiagnostics& dg = f.diagnostics;
  dg.samples = d.size();
  dg.condition_number = CondOfScaled(h);
  dg.iterations = s.iterations;
  dg.converged = s.converged;
  dg.initialisation = how;
  dg.fft_omega_d_rad_s = scan_best / kSecondsPerHour;
  dg.rms_inner_arcsec = std::sqrt(s.pass.ss_x / double(d.size())) * kArcsecPerDeg;
  dg.rms_outer_arcsec = std::sqrt(s.pass.ss_y / double(d.size())) * kArcsecPerDeg;
  dg.hac_bandwidth_s = 0;
  f.noise = {sx.noise, sy.noise};
  return f;
}

// The paper's FFT step: resample to a uniform grid of at most 4096 points,
// remove a line, Hann window, zero-pad 16×, take the peak of the summed
// power of both axes and refine it by parabolic interpolation of log power.
// Returns ω in rad/h.
double FftFrequency(const Data& d) {
  const std::size_t m = std::min<std::size_t>(4096, d.size());
  const double du = d.span() / double(m - 1);
  std::size_t pad = 1;
  while (pad < 16 * m) pad <<= 1;
  Eigen::FFT<double> fft;
  std::vector<double> power(pad / 2, 0.0);
  for (const std::vector<double>* axis : {&d.x, &d.y}) {
    std::vector<double> v(m);
    std::size_t j = 0;
    for (std::size_t k = 0; k < m; ++k) {  // linear interpolation
      const double u = d.u.front() + double(k) * du;
      while (j + 2 < d.size() && d.u[j + 1] < u) ++j;
      const double f = std::clamp((u - d.u[j]) / (d.u[j + 1] - d.u[j]), 0.0, 1.0);
      v[k] = (*axis)[j] + f * ((*axis)[j + 1] - (*axis)[j]);
    }
    // Remove the least-squares line.
    double sk = 0, sv = 0, skk = 0, skv = 0;
    for (std::size_t k = 0; k < m; ++k) {
      sk += double(k);
      sv += v[k];
      skk += double(k) * double(k);
      skv += double(k) * v[k];
    }
    const double slope = (double(m) * skv - sk * sv) / (double(m) * skk - sk * sk);
    const double icpt = (sv - slope * sk) / double(m);
    std::vector<double> padded(pad, 0.0);
    for (std::size_t k = 0; k < m; ++k) {
      const double hann = 0.5 - 0.5 * std::cos(kTwoPi * double(k) / double(m - 1));
      padded[k] = (v[k] - icpt - slope * double(k)) * hann;
    }
    std::vector<std::complex<double>> spec;
    fft.fwd(spec, padded);
    for (std::size_t k = 0; k < pad / 2; ++k) power[k] += std::norm(spec[k]);
  }
  std::size_t kmax = 1;
  for (std::size_t k = 1; k < pad / 2; ++k) {
    if (power[k] > power[kmax]) kmax = k;
  }
  double kref = double(kmax);
  if (kmax + 1 < pad / 2 && power[kmax - 1] > 0 && power[kmax + 1] > 0) {
    const double a = std::log(power[kmax - 1]), b = std::log(power[kmax]),
                 c = std::log(power[kmax + 1]);
    const double den = a - 2 * b + c;
    if (den < 0) kref += 0.5 * (a - c) / den;
  }
  return kTwoPi * kref / (double(pad) * du);
}

Result<ModelFit> FitPaper(const Data& d, double t0) {
  const double omega = FftFrequency(d);  // rad/h
  // Six regressors per axis (paper eq. 18): 1, u, sin, cos, u sin, u cos.
  using Vec6r = Eigen::Matrix<double, 6, 1>;
  auto regressors = [omega](double u) {
    const double s = std::sin(omega * u), c = std::cos(omega * u);
    Vec6r a;
    a << 1.0, u, s, c, u * s, u * c;
    return a;
  };
  Mat6 ata = Mat6::Zero();
  Vec6r atx = Vec6r::Zero(), aty = Vec6r::Zero();
  for (std::size_t i = 0; i < d.size(); ++i) {
    const Vec6r a = regressors(d.u[i]);
    ata.noalias() += a * a.transpose();
    atx += d.x[i] * a;
    aty += d.y[i] * a;
  }
  const auto ldlt = ata.ldlt();
  const Vec6r cx = ldlt.solve(atx), cy = ldlt.solve(aty);

  // Residuals binned per axis for the noise model (core/METHOD.md §4); the
  // axes share no parameter, so each axis's covariance is its own block.
  const int bins = internal::NoiseBins(d.size(), kFitNoiseBins);
  const double span = d.span() * (1 + 1e-12);
  internal::BinnedAxis bx(6, d.u.front(), span, bins), by(6, d.u.front(), span, bins);
  double ssx = 0, ssy = 0;
  for (std::size_t i = 0; i < d.size(); ++i) {
    const Vec6r a = regressors(d.u[i]);
    const double rx = d.x[i] - a.dot(cx), ry = d.y[i] - a.dot(cy);
    ssx += rx * rx;
    ssy += ry * ry;
    bx.Add(d.u[i], rx, a);
    by.Add(d.u[i], ry, a);
  }
  const AxisScores sx = ScoresUnderNoise(bx, ata), sy = ScoresUnderNoise(by, ata);
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(12, 12);
  cov.topLeftCorner<6, 6>() = Sandwich(ata, sx.s);
  cov.bottomRightCorner<6, 6>() = Sandwich(ata, sy.s);

  ModelFit f;
  f.method = Method::kPaper;
  f.t0_unix_s = t0;
  // The FFT has no statistical standard error; report its resolution
  // (one unpadded bin, 2π/T) as a uniform-error SE: (2π/T)/√12.
  const double resolution = kTwoPi / d.span();
  f.omega_d_rad_s = {omega / kSecondsPerHour, resolution / std::sqrt(12.0) / kSecondsPerHour};

  Eigen::VectorXd sigma_grad = Eigen::VectorXd::Zero(12);  // of the mean σ
  auto axis = [&](const Vec6r& c, int base, bool cos_convention) {
    AxisModel m;
    Eigen::VectorXd g = Eigen::VectorXd::Zero(12);
    const auto unit = [&](int i) {
      Eigen::VectorXd e = Eigen::VectorXd::Zero(12);
      e(base + i) = 1;
      return e;
    };
    m.offset_deg = {c(0), Se(unit(0), cov)};
    m.trend_deg_per_h = {c(1), Se(unit(1), cov)};
    // θx: c2 = α cos φ, c3 = α sin φ, c4 = ασ cos φ, c5 = ασ sin φ.
    // θy: c3 = β cos φ, c2 = −β sin φ, c5 = βσ cos φ, c4 = −βσ sin φ.
    const double a = cos_convention ? c(3) : c(2), b = cos_convention ? -c(2) : c(3);
    const double ga = cos_convention ? c(5) : c(4), gb = cos_convention ? -c(4) : c(5);
    const Polar pol = ToPolar(a, b);
    const int ia = base + (cos_convention ? 3 : 2), ib = base + (cos_convention ? 2 : 3);
    const double sb = cos_convention ? -1.0 : 1.0;  // ∂b/∂c(ib)
    g(ia) = pol.d_amp_d_a;
    g(ib) = sb * pol.d_amp_d_b;
    m.amplitude_deg = {pol.amplitude, Se(g, cov)};
    g.setZero();
    g(ia) = pol.d_phase_d_a;
    g(ib) = sb * pol.d_phase_d_b;
    m.phase_rad = {pol.phase, Se(g, cov)};
    // σ = (ga cos φ + gb sin φ) / α  (1/h); its SE to first order in the
    // growth coefficients (the amplitude and phase are far better known).
    const double cph = std::cos(pol.phase), sph = std::sin(pol.phase);
    g.setZero();
    g(base + (cos_convention ? 5 : 4)) = cph / pol.amplitude;
    g(base + (cos_convention ? 4 : 5)) = sb * sph / pol.amplitude;
    sigma_grad += 0.5 * g;
    m.sigma_per_s = {(ga * cph + gb * sph) / pol.amplitude / kSecondsPerHour,
                     Se(g, cov) / kSecondsPerHour};
    return m;
  };
  // One σ for the summary: the mean of the two axes' ζω.
  f.inner = axis(cx, 0, false);
  f.outer = axis(cy, 6, true);
  const double sigma = 0.5 * (f.inner.sigma_per_s.value + f.outer.sigma_per_s.value);
  f.sigma_per_s = {sigma, Se(sigma_grad, cov) / kSecondsPerHour};
  const double wd = f.omega_d_rad_s.value;
  const double wn = std::hypot(wd, sigma);
  f.omega_rad_s = {wn, std::hypot(wd * f.omega_d_rad_s.se, sigma * f.sigma_per_s.se) / wn};
  f.zeta = {sigma / wn, f.sigma_per_s.se / wn};

  FitDiagnostics& dg = f.diagnostics;
  dg.samples = d.size();
  dg.condition_number = CondOfScaled(ata);
  dg.iterations = 1;
  dg.converged = true;
  dg.initialisation = "fft";
  dg.fft_omega_d_rad_s = omega / kSecondsPerHour;
  dg.rms_inner_arcsec = std::sqrt(ssx / double(d.size())) * kArcsecPerDeg;
  dg.rms_outer_arcsec = std::sqrt(ssy / double(d.size())) * kArcsecPerDeg;
  dg.hac_bandwidth_s = 0;
  f.noise = {sx.noise, sy.noise};
  return f;
}

bool AllFinite(const ModelFit& f) {
  const double v[] = {f.omega_d_rad_s.value, f.omega_d_rad_s.se, f.sigma_per_s.value,
                      f.sigma_per_s.se,      f.zeta.value,       f.zeta.se,
                      f.omega_rad_s.value,   f.omega_rad_s.se};
  for (double x : v) {
    if (!std::isfinite(x)) return false;
  }
  for (const AxisModel* m : {&f.inner, &f.outer}) {
    for (const Estimate* e :
         {&m->offset_deg, &m->trend_deg_per_h, &m->amplitude_deg, &m->phase_rad}) {
      if (!std::isfinite(e->value) || !std::isfinite(e->se)) return false;
    }
    if (!std::isfinite(m->sigma_per_s.value) || !std::isfinite(m->sigma_per_s.se)) return false;
  }
  return std::isfinite(f.diagnostics.condition_number);
}

}  // namespace

Result<ModelFit> FitModel(const Series& window, double t0_unix_s, const FitOptions& options) {
  Result<Data> d = Prepare(window, t0_unix_s);
  if (!d) return d.error();
  Result<ModelFit> f = options.method == Method::kPaper ? FitPaper(*d, t0_unix_s)
                                                        : FitRefined(*d, t0_unix_s, options);
  if (f && !AllFinite(*f)) {
    return Error{ErrorCode::kDegenerate,
                 "the fit produced non-finite values (no oscillation in the window?)"};
  }
  return f;
}

AnglePair EvaluateModel(const ModelFit& fit, double t_unix_s) {
  const double t = t_unix_s - fit.t0_unix_s;
  const double th = t / kSecondsPerHour;
  const double wt = fit.omega_d_rad_s.value * t;
  // Refined: exact e^{σt}; paper: its own linearisation 1 + ζωt per axis.
  const bool paper = fit.method == Method::kPaper;
  const double gx =
      paper ? 1 + fit.inner.sigma_per_s.value * t : std::exp(fit.sigma_per_s.value * t);
  const double gy =
      paper ? 1 + fit.outer.sigma_per_s.value * t : std::exp(fit.sigma_per_s.value * t);
  const double x = fit.inner.offset_deg.value + fit.inner.trend_deg_per_h.value * th +
                   fit.inner.amplitude_deg.value * gx * std::sin(wt + fit.inner.phase_rad.value);
  const double y = fit.outer.offset_deg.value + fit.outer.trend_deg_per_h.value * th +
                   fit.outer.amplitude_deg.value * gy * std::cos(wt + fit.outer.phase_rad.value);
  if (fit.coordinates == Coordinates::kCone) return FromCone(x, y);
  return {x, y};
}

Result<DriftFit> FitDriftCoefficients(const Series& window) {
  Result<Data> prepared = Prepare(window, window.t_s.empty() ? 0 : window.t_s.front());
  if (!prepared) return prepared.error();
  const Data& d = *prepared;
  const std::size_t n = d.size();
  // Integrated exact kinematics (header): regressors 1, u, ∫θx du, ∫θy du;
  // responses Yx, Yy. Integrals by the trapezoid rule on the sample times;
  // sin/cos are taken once per sample (their trapezoid average differs from
  // the midpoint value by O(Δθ²) ≈ 1e-10 relative).
  std::vector<double> ix(n), iy(n), yx(n), yy(n);
  {
    double acc_ix = 0, acc_iy = 0, sin_y = 0, cos_dy = 0, sxcy = 0;
    double sx0 = 0, cx0 = 0, sy0 = 0, cy0 = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const double sx = std::sin(d.x[i] * kRadPerDeg), cx = std::cos(d.x[i] * kRadPerDeg);
      const double sy = std::sin(d.y[i] * kRadPerDeg), cy = std::cos(d.y[i] * kRadPerDeg);
      if (i > 0) {
        const double du = d.u[i] - d.u[i - 1];
        acc_ix += 0.5 * (d.x[i] + d.x[i - 1]) * du;
        acc_iy += 0.5 * (d.y[i] + d.y[i - 1]) * du;
        sin_y += 0.5 * (sy + sy0) * du;
        cos_dy += 0.5 * (cx + cx0) * (d.y[i] - d.y[i - 1]);
        sxcy += 0.5 * (sx * cy + sx0 * cy0) * du;
      }
      sx0 = sx, cx0 = cx, sy0 = sy, cy0 = cy;
      ix[i] = acc_ix;
      iy[i] = acc_iy;
      // ωe in °/h turns ∫ sin(·) du [h] into degrees.
      yx[i] = d.x[i] - d.x[0] - kEarthRateDegPerH * sin_y;
      yy[i] = cos_dy + kEarthRateDegPerH * sxcy;
    }
  }
  // Columns scaled to unit rms; normal equations solved by LDLT and one step
  // of iterative refinement on the residuals (which recovers the accuracy a
  // QR would give while streaming, with no n × 4 matrix).
  const auto row = [&](std::size_t i, const Eigen::Vector4d& inv) {
    return Eigen::Vector4d(inv(0), d.u[i] * inv(1), ix[i] * inv(2), iy[i] * inv(3));
  };
  Eigen::Vector4d inv = Eigen::Vector4d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    inv += Eigen::Vector4d(1.0, d.u[i] * d.u[i], ix[i] * ix[i], iy[i] * iy[i]);
  }
  inv = (inv / double(n)).cwiseSqrt().cwiseMax(1e-300).cwiseInverse();
  Eigen::Matrix4d ata = Eigen::Matrix4d::Zero();
  Eigen::Matrix<double, 4, 2> aty = Eigen::Matrix<double, 4, 2>::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector4d a = row(i, inv);
    ata.noalias() += a * a.transpose();
    aty.col(0) += yx[i] * a;
    aty.col(1) += yy[i] * a;
  }
  const Eigen::LDLT<Eigen::Matrix4d> ldlt(ata);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 1e-14 * ata.trace())) {
    return Error{ErrorCode::kDegenerate, "drift regressors are collinear (no cone motion?)"};
  }
  Eigen::Matrix<double, 4, 2> coef = ldlt.solve(aty);
  // The residuals' noise per equation (core/METHOD.md §3, §4): the x
  // equation holds θx's white noise, the integral of the random drift ωdx
  // and ωe∫ of θy's white noise; likewise y.
  const int bins = internal::NoiseBins(n, kFitNoiseBins);
  const double span = d.span() * (1 + 1e-12);
  internal::BinnedAxis bx(4, d.u.front(), span, bins), by(4, d.u.front(), span, bins);
  double ssx = 0, ssy = 0;
  for (int pass = 0; pass < 2; ++pass) {
    Eigen::Matrix<double, 4, 2> atr = Eigen::Matrix<double, 4, 2>::Zero();
    ssx = ssy = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const Eigen::Vector4d a = row(i, inv);
      const double rx = yx[i] - a.dot(coef.col(0)), ry = yy[i] - a.dot(coef.col(1));
      atr.col(0) += rx * a;
      atr.col(1) += ry * a;
      ssx += rx * rx;
      ssy += ry * ry;
      if (pass == 1) {
        bx.Add(d.u[i], rx, a);
        by.Add(d.u[i], ry, a);
      }
    }
    if (pass == 0) coef += ldlt.solve(atr);  // iterative refinement
  }
  // Each equation also integrates the other axis's white noise through the
  // ωe sin θy (resp. ωe sin θx cos θy) term: a random walk of diffusion
  // ωe² r_other Δt per unit time (Δt the mean sample interval), far below
  // what the structure function can see next to the white noise yet the
  // largest term of the a0…b2 errors when there is little random drift
  // (core/METHOD.md §3). Added to each equation's identified walk.
  // Each at the upper end of the drift amplitudes its structure function
  // allows: a day holds few independent values of a drift correlated over
  // hours, and a quiet realisation's identified size is low (core/METHOD.md
  // §4.1, step 8).
  internal::NoiseParams nx =
      internal::AtUpperDrift(internal::IdentifyNoise(bx, 0, internal::kDriftMaxTauSpans));
  internal::NoiseParams ny =
      internal::AtUpperDrift(internal::IdentifyNoise(by, 0, internal::kDriftMaxTauSpans));
  // The random rate drift is the rotor's, seen by both equations; an axis
  // with the larger white noise can hide it from its own structure
  // function while it still moves that axis's coefficients. So each
  // equation takes the larger of the two identified low-frequency levels
  // q + 2σ²τ (core/METHOD.md §4.1, step 7): never smaller SEs, larger
  // ones only where the other axis shows more drift.
  {
    const auto level = [](const internal::NoiseParams& p) {
      return p.rw_q + 2 * p.gm_var * p.gm_tau;
    };
    const auto take_drift = [](internal::NoiseParams* to, const internal::NoiseParams& from) {
      to->rw_q = from.rw_q;
      to->gm_var = from.gm_var;
      to->gm_tau = from.gm_tau;
    };
    if (level(nx) < level(ny)) {
      take_drift(&nx, ny);
    } else if (level(ny) < level(nx)) {
      take_drift(&ny, nx);
    }
  }
  const double mean_interval_h = d.span() / double(n - 1);
  const double we2 = kEarthRateRadPerH * kEarthRateRadPerH * mean_interval_h;
  const double cross_x = we2 * ny.white_var, cross_y = we2 * nx.white_var;
  nx.rw_q += cross_x;
  ny.rw_q += cross_y;
  const AxisScores sx = ScoresUnderNoise(bx, nx, ata), sy = ScoresUnderNoise(by, ny, ata);
  const Eigen::MatrixXd cov[2] = {Sandwich(ata, sx.s), Sandwich(ata, sy.s)};
  auto est = [&](int axis, int k) {
    return Estimate{coef(k, axis) * inv(k), std::sqrt(std::max(cov[axis](k, k), 0.0)) * inv(k)};
  };
  DriftFit f;
  f.a0_deg_per_h = est(0, 1);
  f.a1_per_h = est(0, 2);
  f.a2_per_h = est(0, 3);
  f.b0_deg_per_h = est(1, 1);
  f.b1_per_h = est(1, 2);
  f.b2_per_h = est(1, 3);
  f.samples = n;
  f.rms_x_deg = std::sqrt(ssx / double(n));
  f.rms_y_deg = std::sqrt(ssy / double(n));
  f.noise = {sx.noise, sy.noise};
  return f;
}

DriftRateSeries ExactDriftRates(const Series& s, const DriftFit* model) {
  DriftRateSeries r;
  const std::size_t n = s.size();
  if (n < 2) return r;
  r.t_s.reserve(n - 1);
  r.x_deg_per_h.reserve(n - 1);
  r.y_deg_per_h.reserve(n - 1);
  // Trig once per sample; midpoint values as the mean of the two ends
  // (O(Δθ²) ≈ 1e-10 relative at 10 Hz).
  double psx = 0, pcx = 0, psy = 0, pcy = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double sx = std::sin(s.theta_x_deg[i] * kRadPerDeg);
    const double cx = std::cos(s.theta_x_deg[i] * kRadPerDeg);
    const double sy = std::sin(s.theta_y_deg[i] * kRadPerDeg);
    const double cy = std::cos(s.theta_y_deg[i] * kRadPerDeg);
    if (i > 0) {
      const double dt_h = (s.t_s[i] - s.t_s[i - 1]) / kSecondsPerHour;
      const double xm = 0.5 * (s.theta_x_deg[i] + s.theta_x_deg[i - 1]);
      const double ym = 0.5 * (s.theta_y_deg[i] + s.theta_y_deg[i - 1]);
      const double dx = (s.theta_x_deg[i] - s.theta_x_deg[i - 1]) / dt_h;  // °/h
      const double dy = (s.theta_y_deg[i] - s.theta_y_deg[i - 1]) / dt_h;
      double wx = dx - kEarthRateDegPerH * 0.5 * (sy + psy);
      double wy = 0.5 * (cx + pcx) * dy + kEarthRateDegPerH * 0.5 * (sx * cy + psx * pcy);
      if (model) {
        wx -= model->a0_deg_per_h.value + model->a1_per_h.value * xm + model->a2_per_h.value * ym;
        wy -= model->b0_deg_per_h.value + model->b1_per_h.value * xm + model->b2_per_h.value * ym;
      }
      r.t_s.push_back(0.5 * (s.t_s[i] + s.t_s[i - 1]));
      r.x_deg_per_h.push_back(wx);
      r.y_deg_per_h.push_back(wy);
    }
    psx = sx, pcx = cx, psy = sy, pcy = cy;
  }
  return r;
}

}  // namespace servodrift::core
