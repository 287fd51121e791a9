// History statistics of one gyro (core/history.h, core/METHOD.md §8).
#include "core/history.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numeric>
#include <optional>
#include <string>
#include <vector>

#include "beta_distribution.h"
#include "chi_square.h"

namespace servodrift::core {
namespace {

constexpr double kRootRelTol = 1e-12;  // τ² root, relative
constexpr int kMaxBracketDoublings = 2000;
constexpr int kMaxBisections = 200;

// The weighted least-squares fit at a given τ² (§8.2): w_i = 1/(s_i² + τ²),
// β̂ = (XᵀWX)⁻¹XᵀWy, Q = Σ w_i r_i².
struct Gls {
  Eigen::VectorXd w;
  Eigen::VectorXd beta;
  Eigen::MatrixXd a_inv;  // (XᵀWX)⁻¹
  double q = 0;
};

class Model {
 public:
  Model(Eigen::VectorXd y, Eigen::VectorXd v, Eigen::MatrixXd x)
      : y_(std::move(y)), v_(std::move(v)), x_(std::move(x)) {}

  int k() const { return static_cast<int>(y_.size()); }
  int p() const { return static_cast<int>(x_.cols()); }

  Gls Fit(double tau2) const {
    Gls g;
    g.w = (v_.array() + tau2).inverse().matrix();
    const Eigen::MatrixXd xtw = x_.transpose() * g.w.asDiagonal();
    const Eigen::MatrixXd a = xtw * x_;
    g.a_inv = a.ldlt().solve(Eigen::MatrixXd::Identity(p(), p()));
    g.beta = g.a_inv * (xtw * y_);
    const Eigen::VectorXd r = y_ - x_ * g.beta;
    g.q = (g.w.array() * r.array().square()).sum();
    return g;
  }

  double Q(double tau2) const { return Fit(tau2).q; }

  // The τ² ≥ 0 with Q(τ²) = target (Q is strictly decreasing: by the
  // envelope theorem dQ/dτ² = −Σ w_i² r_i² < 0); 0 when Q(0) ≤ target.
  double SolveQ(double target) const {
    if (!(target > 0.0) || Q(0.0) <= target) return 0.0;
    double lo = 0.0;
    double hi = std::max(Spread(), v_.minCoeff());
    for (int i = 0; i < kMaxBracketDoublings && Q(hi) > target; ++i) {
      lo = hi;
      hi *= 2.0;
    }
    for (int i = 0; i < kMaxBisections && hi - lo > kRootRelTol * hi; ++i) {
      const double mid = 0.5 * (lo + hi);
      if (Q(mid) > target) {
        lo = mid;
      } else {
        hi = mid;
      }
    }
    return 0.5 * (lo + hi);
  }

  // tr(P²), P = W − W X (XᵀWX)⁻¹ XᵀW: the restricted-likelihood information
  // of τ² is ½ tr(P²) (Harville 1977).
  double TraceP2(const Gls& g) const {
    const Eigen::MatrixXd wx = g.w.asDiagonal() * x_;
    Eigen::MatrixXd pm = -wx * g.a_inv * wx.transpose();
    pm.diagonal() += g.w;
    return pm.squaredNorm();
  }

 private:
  // The plain variance of y about its mean (a scale for the bracket).
  double Spread() const {
    const double m = y_.mean();
    return (y_.array() - m).square().sum() / std::max(1, k() - 1);
  }

  Eigen::VectorXd y_;
  Eigen::VectorXd v_;
  Eigen::MatrixXd x_;
};

Error Invalid(const std::string& message) { return Error{ErrorCode::kInvalidArgument, message}; }

// Checks values and SEs; empty string when fine.
std::string CheckInput(std::span<const CampaignEstimate> c, double alpha) {
  if (!(alpha > 0.0 && alpha < 1.0)) return "alpha must be in (0, 1)";
  for (std::size_t i = 0; i < c.size(); ++i) {
    if (!std::isfinite(c[i].value) || !std::isfinite(c[i].time_s)) {
      return "campaign " + std::to_string(i) + ": value and time must be finite";
    }
    if (!(c[i].se > 0.0) || !std::isfinite(c[i].se)) {
      return "campaign " + std::to_string(i) + ": se must be finite and > 0";
    }
    for (double r : c[i].in_run) {
      if (!std::isfinite(r))
        return "campaign " + std::to_string(i) + ": in-run values must be finite";
    }
  }
  return {};
}

std::optional<Repeatability::FTest> AnovaF(std::span<const CampaignEstimate> c) {
  Repeatability::FTest f;
  double sum = 0;
  double sum_n2 = 0;
  for (const CampaignEstimate& e : c) {
    if (e.in_run.empty()) continue;
    ++f.groups;
    f.samples += static_cast<int>(e.in_run.size());
    sum += std::accumulate(e.in_run.begin(), e.in_run.end(), 0.0);
    sum_n2 += static_cast<double>(e.in_run.size() * e.in_run.size());
  }
  if (f.groups < 2 || f.samples - f.groups < 1) return std::nullopt;
  const double n = f.samples;
  const double grand = sum / n;
  double ss_between = 0;
  double ss_within = 0;
  for (const CampaignEstimate& e : c) {
    if (e.in_run.empty()) continue;
    const double ni = static_cast<double>(e.in_run.size());
    const double mi = std::accumulate(e.in_run.begin(), e.in_run.end(), 0.0) / ni;
    ss_between += ni * (mi - grand) * (mi - grand);
    for (double r : e.in_run) ss_within += (r - mi) * (r - mi);
  }
  f.df_between = f.groups - 1;
  f.df_within = f.samples - f.groups;
  f.ms_between = ss_between / f.df_between;
  f.ms_within = ss_within / f.df_within;
  if (f.ms_within > 0.0) {
    f.f = f.ms_between / f.ms_within;
    f.p = internal::FUpperP(f.f, f.df_between, f.df_within);
  } else {
    // No within-campaign scatter at all: any between scatter is significant.
    f.f = f.ms_between > 0.0 ? std::numeric_limits<double>::infinity() : 0.0;
    f.p = f.ms_between > 0.0 ? 0.0 : 1.0;
  }
  const double n0 = (n - sum_n2 / n) / f.df_between;
  f.tau2 = std::max(0.0, (f.ms_between - f.ms_within) / n0);
  return f;
}

}  // namespace

double PauleMandelTau2(std::span<const double> y, std::span<const double> se,
                       std::span<const double> x, int p) {
  const Eigen::Index k = static_cast<Eigen::Index>(y.size());
  Eigen::VectorXd yy(k), vv(k);
  Eigen::MatrixXd xx(k, p);
  for (Eigen::Index i = 0; i < k; ++i) {
    const auto u = static_cast<std::size_t>(i);
    yy[i] = y[u];
    vv[i] = se[u] * se[u];
    xx(i, 0) = 1.0;
    if (p == 2) xx(i, 1) = x[u];
  }
  const Model m(std::move(yy), std::move(vv), std::move(xx));
  return m.SolveQ(static_cast<double>(k - p));
}

Result<Repeatability> EstimateRepeatability(std::span<const CampaignEstimate> campaigns,
                                            double alpha) {
  if (std::string bad = CheckInput(campaigns, alpha); !bad.empty()) return Invalid(bad);
  const int k = static_cast<int>(campaigns.size());
  if (k < 2) {
    return Error{ErrorCode::kTooFewCampaigns,
                 "repeatability needs at least 2 campaigns, got " + std::to_string(k)};
  }
  Eigen::VectorXd y(k), v(k);
  for (int i = 0; i < k; ++i) {
    y[i] = campaigns[static_cast<std::size_t>(i)].value;
    const double s = campaigns[static_cast<std::size_t>(i)].se;
    v[i] = s * s;
  }
  std::vector<double> v_sorted(v.data(), v.data() + k);
  std::sort(v_sorted.begin(), v_sorted.end());
  const double median_v = k % 2 == 1 ? v_sorted[static_cast<std::size_t>(k / 2)]
                                     : 0.5 * (v_sorted[static_cast<std::size_t>(k / 2 - 1)] +
                                              v_sorted[static_cast<std::size_t>(k / 2)]);
  const Model m(y, v, Eigen::MatrixXd::Ones(k, 1));

  Repeatability r;
  r.campaigns = k;
  r.alpha = alpha;
  r.q_df = k - 1;
  r.q = m.Q(0.0);
  r.q_p = 1.0 - internal::RegularizedGammaP(0.5 * r.q_df, 0.5 * r.q);
  r.i2 = r.q > r.q_df ? (r.q - r.q_df) / r.q : 0.0;

  r.tau2 = m.SolveQ(r.q_df);
  r.tau = std::sqrt(r.tau2);
  const Gls g = m.Fit(r.tau2);
  r.tau2_se = std::sqrt(2.0 / m.TraceP2(g));
  r.tau2_ci_low = m.SolveQ(internal::ChiSquareQuantile(1.0 - 0.5 * alpha, r.q_df));
  r.tau2_ci_high = m.SolveQ(internal::ChiSquareQuantile(0.5 * alpha, r.q_df));

  const double sum_w = g.w.sum();
  r.mean = g.beta[0];
  r.mean_se = std::sqrt(1.0 / sum_w);
  const double q_hk = g.q / r.q_df;
  const double half = internal::StudentTQuantile(1.0 - 0.5 * alpha, r.q_df) *
                      std::sqrt(std::max(1.0, q_hk) / sum_w);
  r.mean_ci_low = r.mean - half;
  r.mean_ci_high = r.mean + half;

  r.f_test = AnovaF(campaigns);
  bool larger = r.tau2 > median_v;
  r.p = r.q_p;
  if (r.f_test) {
    r.p = r.f_test->p;
    larger = r.f_test->tau2 > r.f_test->ms_within;
  }
  r.run_to_run_significant = r.p < alpha;
  if (!r.run_to_run_significant) {
    r.reading = "consistent with in-run scatter";
  } else if (larger) {
    r.reading = "turn-on repeatability dominates";
  } else {
    r.reading = "run-to-run component detected, smaller than in-run scatter";
  }
  return r;
}

Result<AgingTrend> EstimateAging(std::span<const CampaignEstimate> campaigns,
                                 const AgingLimits& limits, double alpha) {
  if (std::string bad = CheckInput(campaigns, alpha); !bad.empty()) return Invalid(bad);
  const int k = static_cast<int>(campaigns.size());
  if (k < 3) {
    return Error{ErrorCode::kTooFewCampaigns,
                 "an aging trend needs at least 3 campaigns, got " + std::to_string(k)};
  }
  std::vector<CampaignEstimate> c(campaigns.begin(), campaigns.end());
  std::stable_sort(c.begin(), c.end(), [](const CampaignEstimate& a, const CampaignEstimate& b) {
    return a.time_s < b.time_s;
  });
  if (c.front().time_s == c.back().time_s) {
    return Invalid("an aging trend needs campaigns at different times");
  }
  AgingTrend a;
  a.campaigns = k;
  double t_sum = 0;
  for (const CampaignEstimate& e : c) t_sum += e.time_s;
  a.t_ref_s = t_sum / k;
  Eigen::VectorXd y(k), v(k);
  Eigen::MatrixXd x(k, 2);
  for (int i = 0; i < k; ++i) {
    const CampaignEstimate& e = c[static_cast<std::size_t>(i)];
    y[i] = e.value;
    v[i] = e.se * e.se;
    x(i, 0) = 1.0;
    x(i, 1) = (e.time_s - a.t_ref_s) / kAgingPeriodS;
  }
  const Model m(y, v, x);
  a.df = k - 2;
  a.tau2 = m.SolveQ(a.df);
  const Gls g = m.Fit(a.tau2);
  a.at_ref = g.beta[0];
  a.slope = g.beta[1];
  const double q_hk = g.q / a.df;
  a.slope_se = std::sqrt(std::max(1.0, q_hk) * g.a_inv(1, 1));
  a.t = a.slope / a.slope_se;
  a.p = internal::StudentTTwoSidedP(a.t, a.df);
  const double half = internal::StudentTQuantile(1.0 - 0.5 * alpha, a.df) * a.slope_se;
  a.slope_ci_low = a.slope - half;
  a.slope_ci_high = a.slope + half;

  for (int i = 1; i < k; ++i) {
    const double jump = std::abs(y[i] - y[i - 1]);
    if (jump > a.max_abs_jump) {
      a.max_abs_jump = jump;
      a.max_jump_index = i;
    }
    if (limits.max_abs_jump && jump > *limits.max_abs_jump) a.jumps_over_limit.push_back(i);
  }
  a.jump_exceeds = !a.jumps_over_limit.empty();
  a.slope_exceeds =
      limits.max_abs_slope_per_30d && std::abs(a.slope) > *limits.max_abs_slope_per_30d;
  return a;
}

}  // namespace servodrift::core
