// Statistical process control of a series of campaign results (one
// coefficient of every gyro of a model, in campaign order): the individuals
// and moving-range (I-MR) chart, the eight Nelson rules and process
// capability (core/METHOD.md §9). Pure functions, no I/O; thread-safe.
//
// Chart (§9.1) for x_1 … x_n (unit U, n ≥ 2):
//   centre x̄ = Σ x_i / n;  MR_i = |x_i − x_{i−1}| (i ≥ 2);  MR̄ = Σ MR_i/(n − 1);
//   σ̂_within = MR̄ / d2, d2 = 1.128 (the mean range of two normal values in σ);
//   I chart limits x̄ ± 3 σ̂_within; MR chart centre MR̄, UCL = D4 MR̄
//   (D4 = 3.267), LCL = D3 MR̄ = 0 [Montgomery, Introduction to Statistical
//   Quality Control, §6.4].
// Rules (§9.2) are judged on z_i = (x_i − x̄)/σ̂ with the zones A (2–3σ),
// B (1–2σ), C (< 1σ) [Nelson 1984; Western Electric 1956]. Western Electric's
// rules 1–3 are Nelson's 1, 5 and 6; Western Electric's rule 4 (8 in a row on
// one side) is Nelson's 2 with 9 points.
#pragma once

#include <span>
#include <string>
#include <vector>

#include "core/result.h"

namespace servodrift::core {

inline constexpr double kSpcD2 = 1.128;  // E[range of 2 N(0,1)] = 2/√π
inline constexpr double kSpcD4 = 3.267;  // MR chart UCL factor (n = 2)

struct ImrChart {
  int n = 0;
  double centre = 0;          // x̄ (U)
  double sigma_within = 0;    // MR̄ / d2 (U); the chart's σ̂
  double sigma_overall = 0;   // sample standard deviation, n − 1 (U)
  double lcl = 0;             // x̄ − 3 σ̂_within
  double ucl = 0;             // x̄ + 3 σ̂_within
  std::vector<double> mr;     // n − 1 moving ranges; mr[j] = |x_{j+1} − x_j|
  double mr_bar = 0;          // MR̄ (U)
  double mr_ucl = 0;          // D4 MR̄
  double mr_lcl = 0;          // D3 MR̄ = 0
  std::vector<int> mr_above;  // indices j into mr with mr[j] > mr_ucl
};

// Needs n ≥ 2 finite values (Error "too_few_campaigns" / "non_finite"). A
// constant series gives σ̂ = 0 and limits equal to the centre.
Result<ImrChart> ComputeImrChart(std::span<const double> x);

// A rule's firings: the indices i (0-based, into x) of the points that
// complete its pattern — the last point of each window that matches, so a
// run that goes on fires at every further point. For rules 5 and 6 the point
// i itself must be one of the points beyond the zone, on the window's side.
struct RuleViolation {
  int rule = 0;      // Nelson's number, 1–8
  std::string name;  // e.g. "one point beyond 3 sigma"
  std::vector<int> indices;
};

// Nelson's rules (§9.2), by number:
//  1  one point beyond 3σ                 (Western Electric 1)
//  2  nine points in a row on one side    (Western Electric 4 uses eight)
//  3  six points in a row steadily increasing or decreasing
//  4  fourteen points in a row alternating up and down
//  5  two of three in a row beyond 2σ, same side   (Western Electric 2)
//  6  four of five in a row beyond 1σ, same side   (Western Electric 3)
//  7  fifteen points in a row within 1σ, either side
//  8  eight points in a row beyond 1σ, either side (none within 1σ)
// A point equal to the centre is on neither side (it breaks rule 2); equal
// consecutive values break rules 3 and 4.
const char* NelsonRuleName(int rule);

// The rules `rules` (each 1–8; all eight when empty) judged on x against
// centre and sigma; one entry per rule asked, in the order asked, with empty
// indices when it does not fire. sigma ≤ 0 (a constant series): rules 1, 5,
// 6 and 8 see every point off the centre as beyond every zone and rule 7
// never fires. Error "invalid_argument" for a rule outside 1–8.
Result<std::vector<RuleViolation>> NelsonRules(std::span<const double> x, double centre,
                                               double sigma, std::span<const int> rules = {});

// §9.3: capability against specification limits; a limit may be absent
// (one-sided: Cpk = Cpu or Cpl, Cp undefined).
struct Capability {
  bool has_lower = false, has_upper = false;
  double lower = 0, upper = 0;  // the specification limits (U)
  int n = 0;
  double mean = 0;
  double sigma_within = 0;   // MR̄/d2: Cp, Cpk
  double sigma_overall = 0;  // sample s: Pp, Ppk
  // Cp = (USL − LSL)/(6σ_w), NaN when one-sided; Cpk = min(Cpu, Cpl),
  // Cpu = (USL − x̄)/(3σ_w), Cpl = (x̄ − LSL)/(3σ_w); Pp, Ppk the same with σ_o.
  double cp = 0, cpk = 0, pp = 0, ppk = 0;
  // Bissell's (1990) approximate 1 − α interval of Cpk:
  // Cpk ± z_{1−α/2} √(1/(9n) + Cpk²/(2(n − 1))).
  double cpk_ci_low = 0, cpk_ci_high = 0;
  double alpha = 0.05;
};

// Needs n ≥ 2 (Error "too_few_campaigns"), at least one limit and
// lower < upper when both are given (Error "invalid_argument"), σ_w > 0
// (Error "degenerate": a constant series has no capability), 0 < α < 1.
Result<Capability> ComputeCapability(const ImrChart& chart, bool has_lower, double lower,
                                     bool has_upper, double upper, double alpha = 0.05);

}  // namespace servodrift::core
