// Window selection and coverage (core/window.h).
#include "core/window.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <string>
#include <vector>

namespace servodrift::core {

Result<bool> ValidateSeries(const Series& s) {
  const std::size_t n = s.t_s.size();
  if (s.theta_x_deg.size() != n || s.theta_y_deg.size() != n) {
    return Error{ErrorCode::kLengthMismatch,
                 "series columns differ in length: t " + std::to_string(n) + ", theta_x " +
                     std::to_string(s.theta_x_deg.size()) + ", theta_y " +
                     std::to_string(s.theta_y_deg.size())};
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(s.t_s[i]) || !std::isfinite(s.theta_x_deg[i]) ||
        !std::isfinite(s.theta_y_deg[i])) {
      return Error{ErrorCode::kNonFinite, "non-finite value at sample " + std::to_string(i)};
    }
    if (i > 0 && !(s.t_s[i] > s.t_s[i - 1])) {
      return Error{ErrorCode::kUnsorted,
                   "time not strictly increasing at sample " + std::to_string(i)};
    }
  }
  return true;
}

double NominalInterval(const Series& s) {
  const std::size_t n = s.t_s.size();
  if (n < 2) return 0.0;
  std::vector<double> dt(n - 1);
  for (std::size_t i = 1; i < n; ++i) dt[i - 1] = s.t_s[i] - s.t_s[i - 1];
  // Median: the middle element, or the mean of the two middle ones.
  const std::size_t mid = dt.size() / 2;
  std::nth_element(dt.begin(), dt.begin() + static_cast<std::ptrdiff_t>(mid), dt.end());
  const double upper = dt[mid];
  if (dt.size() % 2 == 1) return upper;
  const double lower = *std::max_element(dt.begin(), dt.begin() + static_cast<std::ptrdiff_t>(mid));
  return 0.5 * (lower + upper);
}

WindowInfo DescribeWindow(const Series& s, double from_s, double to_s, double nominal_interval_s) {
  WindowInfo w;
  w.from_s = from_s;
  w.to_s = to_s;
  w.nominal_interval_s = nominal_interval_s > 0 ? nominal_interval_s : NominalInterval(s);

  // Index range [begin, end): first sample with t ≥ from, first with t ≥ to.
  const auto& t = s.t_s;
  const auto first = std::lower_bound(t.begin(), t.end(), from_s);
  const auto last = to_s > from_s ? std::lower_bound(first, t.end(), to_s) : first;
  w.begin = static_cast<std::size_t>(std::distance(t.begin(), first));
  w.end = static_cast<std::size_t>(std::distance(t.begin(), last));
  w.samples = w.end - w.begin;

  const double span = to_s - from_s;
  const double dt = w.nominal_interval_s;
  if (!(span > 0) || !(dt > 0)) return w;

  // coverage = samples / ((to − from) / nominal interval), clamped to [0, 1].
  w.coverage = std::clamp(static_cast<double>(w.samples) / (span / dt), 0.0, 1.0);

  // Gaps: intervals longer than kGapFactor·dt, counting the stretches from the
  // window's edges to its first and last samples.
  const double threshold = kGapFactor * dt;
  auto add_gap = [&w, threshold](double a, double b) {
    if (b - a > threshold) {
      w.gaps.push_back(Gap{a, b});
      w.longest_gap_s = std::max(w.longest_gap_s, b - a);
    }
  };
  if (w.samples == 0) {
    add_gap(from_s, to_s);
    return w;
  }
  add_gap(from_s, t[w.begin]);
  for (std::size_t i = w.begin + 1; i < w.end; ++i) add_gap(t[i - 1], t[i]);
  add_gap(t[w.end - 1], to_s);
  return w;
}

Series Slice(const Series& s, const WindowInfo& w) {
  Series out;
  const std::size_t end = std::min(w.end, s.size());
  const std::size_t begin = std::min(w.begin, end);
  const auto b = static_cast<std::ptrdiff_t>(begin);
  const auto e = static_cast<std::ptrdiff_t>(end);
  out.t_s.assign(s.t_s.begin() + b, s.t_s.begin() + e);
  out.theta_x_deg.assign(s.theta_x_deg.begin() + b, s.theta_x_deg.begin() + e);
  out.theta_y_deg.assign(s.theta_y_deg.begin() + b, s.theta_y_deg.begin() + e);
  return out;
}

}  // namespace servodrift::core
