// I-MR chart, Nelson rules and capability (core/spc.h, core/METHOD.md §9).
#include "core/spc.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "chi_square.h"

namespace servodrift::core {
namespace {

// Side of the centre: +1 above, −1 below, 0 on it.
int Side(double z) { return z > 0 ? 1 : (z < 0 ? -1 : 0); }

// z-scores; with sigma ≤ 0 every point off the centre is infinitely far.
std::vector<double> ZScores(std::span<const double> x, double centre, double sigma) {
  std::vector<double> z(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double d = x[i] - centre;
    if (sigma > 0) {
      z[i] = d / sigma;
    } else {
      z[i] = d == 0 ? 0.0 : std::copysign(std::numeric_limits<double>::infinity(), d);
    }
  }
  return z;
}

// Indices i ≥ len − 1 where pred holds for each of the `len` points ending at i.
template <typename Pred>
std::vector<int> RunsOf(std::size_t n, std::size_t len, Pred pred) {
  std::vector<int> out;
  std::size_t run = 0;
  for (std::size_t i = 0; i < n; ++i) {
    run = pred(i) ? run + 1 : 0;
    if (run >= len) out.push_back(static_cast<int>(i));
  }
  return out;
}

// k of the m points ending at i beyond `zone` on the side of point i, point i
// itself among them (rules 5, 6).
std::vector<int> KOfM(const std::vector<double>& z, int k, int m, double zone) {
  std::vector<int> out;
  const int n = static_cast<int>(z.size());
  for (int i = m - 1; i < n; ++i) {
    const int side = Side(z[static_cast<std::size_t>(i)]);
    if (side == 0 || std::abs(z[static_cast<std::size_t>(i)]) <= zone) continue;
    int count = 0;
    for (int j = i - m + 1; j <= i; ++j) {
      const double zj = z[static_cast<std::size_t>(j)];
      if (Side(zj) == side && std::abs(zj) > zone) ++count;
    }
    if (count >= k) out.push_back(i);
  }
  return out;
}

std::vector<int> Rule(int rule, std::span<const double> x, const std::vector<double>& z) {
  const std::size_t n = x.size();
  switch (rule) {
    case 1: {
      std::vector<int> out;
      for (std::size_t i = 0; i < n; ++i) {
        if (std::abs(z[i]) > 3) out.push_back(static_cast<int>(i));
      }
      return out;
    }
    case 2: {  // nine in a row on one side
      std::vector<int> out;
      std::size_t run = 0;
      int side = 0;
      for (std::size_t i = 0; i < n; ++i) {
        const int s = Side(z[i]);
        run = (s != 0 && s == side) ? run + 1 : (s != 0 ? 1 : 0);
        side = s;
        if (run >= 9) out.push_back(static_cast<int>(i));
      }
      return out;
    }
    case 3: {  // six in a row steadily increasing or decreasing: five steps one way
      std::vector<int> out;
      std::size_t run = 0;
      int dir = 0;
      for (std::size_t i = 1; i < n; ++i) {
        const int d = Side(x[i] - x[i - 1]);
        run = (d != 0 && d == dir) ? run + 1 : (d != 0 ? 1 : 0);
        dir = d;
        if (run >= 5) out.push_back(static_cast<int>(i));
      }
      return out;
    }
    case 4: {  // fourteen alternating: thirteen steps, each opposite the last
      std::vector<int> out;
      std::size_t run = 0;
      int dir = 0;
      for (std::size_t i = 1; i < n; ++i) {
        const int d = Side(x[i] - x[i - 1]);
        run = (d != 0 && d == -dir) ? run + 1 : (d != 0 ? 1 : 0);
        dir = d;
        if (run >= 13) out.push_back(static_cast<int>(i));
      }
      return out;
    }
    case 5:
      return KOfM(z, 2, 3, 2.0);
    case 6:
      return KOfM(z, 4, 5, 1.0);
    case 7:
      return RunsOf(n, 15, [&](std::size_t i) { return std::abs(z[i]) < 1; });
    case 8:
      return RunsOf(n, 8, [&](std::size_t i) { return std::abs(z[i]) > 1; });
    default:
      return {};
  }
}

}  // namespace

Result<ImrChart> ComputeImrChart(std::span<const double> x) {
  if (x.size() < 2) {
    return Error{ErrorCode::kTooFewCampaigns, "a control chart needs at least 2 points"};
  }
  for (double v : x) {
    if (!std::isfinite(v))
      return Error{ErrorCode::kNonFinite, "a control chart point is not finite"};
  }
  ImrChart c;
  c.n = static_cast<int>(x.size());
  double sum = 0;
  for (double v : x) sum += v;
  c.centre = sum / static_cast<double>(x.size());
  double ss = 0;
  for (double v : x) ss += (v - c.centre) * (v - c.centre);
  c.sigma_overall = std::sqrt(ss / static_cast<double>(x.size() - 1));
  c.mr.reserve(x.size() - 1);
  double mr_sum = 0;
  for (std::size_t i = 1; i < x.size(); ++i) {
    c.mr.push_back(std::abs(x[i] - x[i - 1]));
    mr_sum += c.mr.back();
  }
  c.mr_bar = mr_sum / static_cast<double>(c.mr.size());
  c.sigma_within = c.mr_bar / kSpcD2;
  c.lcl = c.centre - 3 * c.sigma_within;
  c.ucl = c.centre + 3 * c.sigma_within;
  c.mr_ucl = kSpcD4 * c.mr_bar;
  c.mr_lcl = 0;
  for (std::size_t j = 0; j < c.mr.size(); ++j) {
    if (c.mr[j] > c.mr_ucl) c.mr_above.push_back(static_cast<int>(j));
  }
  return c;
}

const char* NelsonRuleName(int rule) {
  switch (rule) {
    case 1:
      return "one point beyond 3 sigma";
    case 2:
      return "nine points in a row on one side of the centre";
    case 3:
      return "six points in a row steadily increasing or decreasing";
    case 4:
      return "fourteen points in a row alternating up and down";
    case 5:
      return "two of three points in a row beyond 2 sigma, same side";
    case 6:
      return "four of five points in a row beyond 1 sigma, same side";
    case 7:
      return "fifteen points in a row within 1 sigma";
    case 8:
      return "eight points in a row beyond 1 sigma, either side";
    default:
      return "unknown rule";
  }
}

Result<std::vector<RuleViolation>> NelsonRules(std::span<const double> x, double centre,
                                               double sigma, std::span<const int> rules) {
  static constexpr int kAll[] = {1, 2, 3, 4, 5, 6, 7, 8};
  const std::span<const int> asked = rules.empty() ? std::span<const int>(kAll) : rules;
  for (int r : asked) {
    if (r < 1 || r > 8) {
      return Error{ErrorCode::kInvalidArgument,
                   "rule " + std::to_string(r) + ": the Nelson rules are 1 to 8"};
    }
  }
  const std::vector<double> z = ZScores(x, centre, sigma);
  std::vector<RuleViolation> out;
  out.reserve(asked.size());
  for (int r : asked) {
    RuleViolation v;
    v.rule = r;
    v.name = NelsonRuleName(r);
    // A constant process (σ̂ = 0) has no "within 1σ" zone: rule 7 is moot.
    if (!(r == 7 && !(sigma > 0))) v.indices = Rule(r, x, z);
    out.push_back(std::move(v));
  }
  return out;
}

Result<Capability> ComputeCapability(const ImrChart& chart, bool has_lower, double lower,
                                     bool has_upper, double upper, double alpha) {
  if (chart.n < 2) return Error{ErrorCode::kTooFewCampaigns, "capability needs at least 2 points"};
  if (!has_lower && !has_upper) {
    return Error{ErrorCode::kInvalidArgument, "capability needs a specification limit"};
  }
  if ((has_lower && !std::isfinite(lower)) || (has_upper && !std::isfinite(upper)) ||
      (has_lower && has_upper && !(lower < upper))) {
    return Error{ErrorCode::kInvalidArgument, "capability: expected finite limits, lower < upper"};
  }
  if (!(alpha > 0 && alpha < 1)) return Error{ErrorCode::kInvalidArgument, "alpha: in (0, 1)"};
  if (!(chart.sigma_within > 0) || !(chart.sigma_overall > 0)) {
    return Error{ErrorCode::kDegenerate, "capability of a constant series is undefined"};
  }
  Capability c;
  c.has_lower = has_lower;
  c.has_upper = has_upper;
  c.lower = has_lower ? lower : 0;
  c.upper = has_upper ? upper : 0;
  c.n = chart.n;
  c.mean = chart.centre;
  c.sigma_within = chart.sigma_within;
  c.sigma_overall = chart.sigma_overall;
  c.alpha = alpha;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto k = [&](double sigma) {
    double v = std::numeric_limits<double>::infinity();
    if (has_upper) v = std::min(v, (upper - c.mean) / (3 * sigma));
    if (has_lower) v = std::min(v, (c.mean - lower) / (3 * sigma));
    return v;
  };
  c.cp = has_lower && has_upper ? (upper - lower) / (6 * c.sigma_within) : nan;
  c.pp = has_lower && has_upper ? (upper - lower) / (6 * c.sigma_overall) : nan;
  c.cpk = k(c.sigma_within);
  c.ppk = k(c.sigma_overall);
  const double n = static_cast<double>(c.n);
  const double z = internal::NormalQuantile(1 - alpha / 2);
  const double half = z * std::sqrt(1 / (9 * n) + c.cpk * c.cpk / (2 * (n - 1)));
  c.cpk_ci_low = c.cpk - half;
  c.cpk_ci_high = c.cpk + half;
  return c;
}

}  // namespace servodrift::core
