// History statistics of one gyro: how one drift-model coefficient (a0, b1,
// ωd, a residual std, …) repeats from turn-on to turn-on and how it ages,
// from the per-campaign estimates and their standard errors
// (core/METHOD.md §8). Pure functions, no I/O; thread-safe.
//
// Model (§8.1): campaign i (one turn-on, at time t_i, Unix s) gives an
// estimate y_i with standard error s_i (the in-run uncertainty, from the
// campaign's own noise model, §4). Between turn-ons the coefficient itself
// moves by a run-to-run component u_i:
//   y_i = μ + u_i + e_i,   u_i ~ N(0, τ²),   e_i ~ N(0, s_i²),
// and, for aging (§8.4), μ is replaced by c + s·(t_i − t̄)/P with
// P = 30 days = 2 592 000 s. Every quantity has the unit U of the
// coefficient (τ in U, τ² in U², the slope in U per 30 days).
//
// τ² is the Paule–Mandel estimate (the root of the generalised Q statistic,
// Q(τ²) = k − p), with a Q-profile 95 % interval and an information SE;
// homogeneity (τ² = 0) is tested with Cochran's Q (χ²_{k−1}) and, when
// in-run estimates are given, also with the one-way ANOVA F-test.
#pragma once

#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/result.h"

namespace servodrift::core {

// One campaign (turn-on) of a gyro.
struct CampaignEstimate {
  double time_s = 0;  // when: Unix seconds (e.g. the fit window's start)
  double value = 0;   // y_i, unit U
  double se = 0;      // s_i > 0, unit U
  // Optional in-run estimates of the same coefficient in the same campaign
  // (e.g. the rolling day-k fits, disjoint windows), unit U. Used only by
  // the ANOVA F-test; empty when there are none.
  std::vector<double> in_run;
};

inline constexpr double kAgingPeriodS = 30.0 * 86400.0;  // P: slopes are per 30 days

// §8.2–§8.3: run-to-run variance and the test of homogeneity.
struct Repeatability {
  int campaigns = 0;  // k
  // Paule–Mandel τ² (U²) and τ = √τ² (U); τ² ≥ 0.
  double tau2 = 0;
  double tau = 0;
  // SE of τ² from the restricted-likelihood information, √(2 / tr(P²)),
  // P = W − W 1 (1ᵀW1)⁻¹ 1ᵀW, W = diag(1/(s_i² + τ²)) (U²).
  double tau2_se = 0;
  // Q-profile interval of τ² at 1 − α: the roots of Q(τ²) = χ²_{k−1}(1 − α/2)
  // and χ²_{k−1}(α/2) (U²; a bound is 0 when Q(0) is below its quantile).
  double tau2_ci_low = 0;
  double tau2_ci_high = 0;
  // Random-effects weighted mean μ̂ = Σ w_i y_i / Σ w_i, w_i = 1/(s_i² + τ²);
  // its SE √(1/Σ w_i) and the Hartung–Knapp interval at 1 − α
  // μ̂ ± t_{k−1}(1 − α/2) √(max(1, q)/Σ w_i), q = Q(τ²)/(k − 1).
  double mean = 0;
  double mean_se = 0;
  double mean_ci_low = 0;
  double mean_ci_high = 0;
  // Cochran's Q = Σ (y_i − ȳ_FE)²/s_i² (ȳ_FE the 1/s_i²-weighted mean),
  // χ²_{k−1} under τ² = 0; its upper-tail p-value; and I² = max(0, (Q − (k−1))/Q),
  // the share of the scatter that is run-to-run.
  double q = 0;
  double q_df = 0;
  double q_p = 1;
  double i2 = 0;
  // The ANOVA F-test of between-campaign against within-campaign variance
  // of the in-run estimates (campaigns with ≥ 1 in-run estimate, at least
  // one campaign with ≥ 2): F = MS_between / MS_within with (k' − 1, N − k')
  // degrees of freedom, its p-value, and τ²_ANOVA = max(0, (MS_b − MS_w)/n0),
  // n0 = (N − Σ n_i²/N)/(k' − 1). nullopt without in-run estimates.
  struct FTest {
    int groups = 0;   // k'
    int samples = 0;  // N
    double f = 0;
    double df_between = 0;
    double df_within = 0;
    double p = 1;
    double ms_between = 0;  // U²
    double ms_within = 0;   // U²
    double tau2 = 0;        // U²
  };
  std::optional<FTest> f_test;
  // The test that decides: the F-test when present, else Cochran's Q.
  double p = 1;
  double alpha = 0.05;
  // "turn-on repeatability dominates" when p < α and the run-to-run variance
  // exceeds the in-run one (with the F-test: τ²_ANOVA > MS_within; else
  // τ² > the median s_i²); "run-to-run component detected, smaller than
  // in-run scatter" when p < α otherwise; else "consistent with in-run scatter".
  std::string reading;
  bool run_to_run_significant = false;
};

// Needs k ≥ 2 campaigns with finite values and finite s_i > 0 (else Error
// "too_few_campaigns" / "invalid_argument"), 0 < α < 1.
Result<Repeatability> EstimateRepeatability(std::span<const CampaignEstimate> campaigns,
                                            double alpha = 0.05);

// Optional alarm limits on aging, in the coefficient's unit.
struct AgingLimits {
  std::optional<double> max_abs_slope_per_30d;  // |slope| limit, U per 30 days
  std::optional<double> max_abs_jump;           // |y_i − y_{i−1}| limit, U
};

// §8.4: the weighted linear trend over the gyro's life.
struct AgingTrend {
  int campaigns = 0;
  double t_ref_s = 0;  // t̄, the mean campaign time (Unix s)
  double tau2 = 0;     // the residual run-to-run variance under the trend (PM, U²)
  double at_ref = 0;   // c, the trend's value at t_ref_s (U)
  double slope = 0;    // s, U per 30 days
  double slope_se = 0;  // Hartung–Knapp: √(max(1, q) [(XᵀWX)⁻¹]₁₁), q = Q(τ²)/(k − 2)
  double slope_ci_low = 0;   // s ± t_{k−2}(1 − α/2) slope_se
  double slope_ci_high = 0;  //
  double t = 0;              // s / slope_se
  double df = 0;             // k − 2
  double p = 1;              // two-sided, Student t with k − 2 degrees of freedom
  // The largest |y_i − y_{i−1}| between consecutive campaigns (by time) and
  // the index i of its later campaign in the time-sorted order.
  double max_abs_jump = 0;
  int max_jump_index = 0;
  // Alarm flags (false when the limit is not given).
  bool slope_exceeds = false;
  bool jump_exceeds = false;
  std::vector<int> jumps_over_limit;  // time-sorted indices i of the later campaign
};

// Needs k ≥ 3 campaigns (Error "too_few_campaigns"), distinct times (Error
// "invalid_argument" when every t_i is equal), 0 < α < 1; the returned
// interval is at 1 − α.
Result<AgingTrend> EstimateAging(std::span<const CampaignEstimate> campaigns,
                                 const AgingLimits& limits = {}, double alpha = 0.05);

// The Paule–Mandel τ² for the model y = Xβ + u + e with p regressors (p = 1:
// the intercept; p = 2: intercept and slope in x): the τ² ≥ 0 with
// Q(τ²) = k − p, Q(τ²) = Σ w_i (y_i − x_iᵀβ̂(τ²))² and β̂ the w-weighted
// least squares; 0 when Q(0) ≤ k − p. Q is strictly decreasing in τ², so the
// root is unique (bracketed, then bisected to a relative 1e-12). Exposed for
// the tests. Preconditions as the functions above; x is ignored for p = 1.
double PauleMandelTau2(std::span<const double> y, std::span<const double> se,
                       std::span<const double> x, int p);

}  // namespace servodrift::core
