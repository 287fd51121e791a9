// An angle record: the test data every core algorithm consumes.
#pragma once

#include <cstddef>
#include <vector>

namespace servodrift::core {

// Samples of the table's two axis angles. Invariants expected by consumers
// (checked by ValidateSeries): equal lengths, t strictly increasing, all finite.
//   t_s          time, Unix seconds UTC (fractional)
//   theta_x_deg  inner-axis angle θx, degrees
//   theta_y_deg  outer-axis angle θy, degrees
struct Series {
  std::vector<double> t_s;
  std::vector<double> theta_x_deg;
  std::vector<double> theta_y_deg;

  std::size_t size() const { return t_s.size(); }
  bool empty() const { return t_s.empty(); }
  void reserve(std::size_t n) {
    t_s.reserve(n);
    theta_x_deg.reserve(n);
    theta_y_deg.reserve(n);
  }
  void push_back(double t, double x, double y) {
    t_s.push_back(t);
    theta_x_deg.push_back(x);
    theta_y_deg.push_back(y);
  }
};

}  // namespace servodrift::core
