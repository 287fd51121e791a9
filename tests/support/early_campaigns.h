// Held-out simulated campaigns for the early verdict (core/early_verdict.h,
// core/METHOD.md §10): shared by tests/core/early_verdict_test.cc and the
// bench tool tests/bench/early_verdict_bench.cc.
//
// A campaign: SimulateServo over fit_h + eval_h (no warm-up) at 0.1 Hz,
// decimated to `keep_every` samples; the paper-form fit on the fit window;
// the early verdict at checkpoints every `step_h` hours of the evaluation
// window; the truth is the end-of-window residual std against the limit.
#pragma once

#include <cmath>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/early_verdict.h"
#include "core/evaluation.h"
#include "core/identification.h"
#include "core/simulator.h"
#include "core/units.h"

namespace servodrift::testing {

struct EarlyGyro {
  double white_x_arcsec = 2, white_y_arcsec = 2;
  double arw_arcsec_per_sqrt_h = 0;
  std::uint64_t seed = 1;
};

struct EarlyCampaignOptions {
  double fit_h = 24, eval_h = 24;
  int keep_every = 6;  // of the 0.1 Hz samples: 60 s apart
  double step_h = 1;
  double limit_arcsec = 8.64;
  core::EarlyVerdictOptions verdict;
};

struct EarlyOutcome {
  bool ok = false;
  double final_std_inner = 0, final_std_outer = 0;
  bool truly_fails = false;  // an axis's end-of-window std above its limit
  // Hours into the evaluation window of the first checkpoint that
  // recommended stopping; nullopt: never.
  std::optional<double> called_h;
  std::optional<double> at_risk_h;  // first at_risk checkpoint
  // (hours into the window, evaluated fraction, P(fail)) per checkpoint.
  struct Checkpoint {
    double h, fraction, p_fail;
  };
  std::vector<Checkpoint> checkpoints;
  // Whether each checkpoint's 95 % interval held the final std (both axes).
  int intervals = 0, intervals_covered = 0;
};

inline EarlyOutcome RunEarlyCampaign(const EarlyGyro& g, const EarlyCampaignOptions& o) {
  EarlyOutcome out;
  core::SamplingOptions s;
  s.days = (o.fit_h + o.eval_h) / 24.0;
  s.rate_hz = 0.1;
  s.seed = g.seed;
  s.noise_x_arcsec = g.white_x_arcsec;
  s.noise_y_arcsec = g.white_y_arcsec;
  core::ServoOptions servo;
  servo.theta_y0_deg = 2.0;
  servo.drift = {0.01, 2e-4, 3e-4, -0.008, -2.5e-4, 1e-4};
  servo.arw_deg_per_sqrt_h = g.arw_arcsec_per_sqrt_h / core::kArcsecPerDeg;
  servo.step_s = 60;
  core::Result<core::Series> rec = core::SimulateServo(s, servo);
  if (!rec) return out;
  const double t0 = s.start_unix_s;
  const double t_fit_end = t0 + o.fit_h * 3600;
  const double t_end = t_fit_end + o.eval_h * 3600;
  core::Series fit_part, eval_part;
  for (std::size_t i = 0; i < rec->size(); i += static_cast<std::size_t>(o.keep_every)) {
    const double t = rec->t_s[i];
    core::Series& dst = t < t_fit_end ? fit_part : eval_part;
    if (t < t_end) dst.push_back(t, rec->theta_x_deg[i], rec->theta_y_deg[i]);
  }
  core::Result<core::ModelFit> fit = core::FitModel(fit_part, t0);
  if (!fit) return out;
  const core::Evaluation full = core::Evaluate(*fit, eval_part);
  out.final_std_inner = full.inner.std_arcsec;
  out.final_std_outer = full.outer.std_arcsec;
  out.truly_fails = out.final_std_inner > o.limit_arcsec || out.final_std_outer > o.limit_arcsec;
  core::Limits limits;
  limits.residual_std_inner_arcsec = o.limit_arcsec;
  limits.residual_std_outer_arcsec = o.limit_arcsec;
  core::EarlyPrediction pred;
  pred.model = &*fit;
  const double interval = 10.0 * o.keep_every;
  core::Series so_far;
  std::size_t next = 0;
  for (double h = o.step_h; h < o.eval_h - 1e-9; h += o.step_h) {
    const double until = t_fit_end + h * 3600;
    while (next < eval_part.size() && eval_part.t_s[next] < until) {
      so_far.push_back(eval_part.t_s[next], eval_part.theta_x_deg[next],
                       eval_part.theta_y_deg[next]);
      ++next;
    }
    core::Result<core::EarlyVerdict> v =
        core::ComputeEarlyVerdict(pred, so_far, t_fit_end, t_end, interval, limits, o.verdict);
    if (!v) continue;
    for (const core::EarlyAxis* a : {&v->inner, &v->outer}) {
      const double fin = a == &v->inner ? out.final_std_inner : out.final_std_outer;
      ++out.intervals;
      if (fin >= a->pi_low && fin <= a->pi_high) ++out.intervals_covered;
    }
    out.checkpoints.push_back({h, v->evaluated_fraction, v->p_fail});
    if (v->at_risk && !out.at_risk_h) out.at_risk_h = h;
    if (v->stop_recommended && !out.called_h) out.called_h = h;
  }
  out.ok = true;
  return out;
}

// The first checkpoint at which stopping would be recommended at `threshold`
// (P(fail) ≥ threshold, evaluated fraction ≥ min_fraction).
inline std::optional<double> CalledAt(const EarlyOutcome& r, double threshold,
                                      double min_fraction) {
  for (const EarlyOutcome::Checkpoint& c : r.checkpoints) {
    if (c.p_fail >= threshold && c.fraction >= min_fraction) return c.h;
  }
  return std::nullopt;
}

// Wilson score interval upper bound (95 %, z = 1.96) of a binomial share.
inline double WilsonUpper(int k, int n) {
  if (n == 0) return 1;
  const double z = 1.96, p = static_cast<double>(k) / n, nn = n;
  const double c = p + z * z / (2 * nn);
  const double r = z * std::sqrt(p * (1 - p) / nn + z * z / (4 * nn * nn));
  return (c + r) / (1 + z * z / nn);
}

}  // namespace servodrift::testing
