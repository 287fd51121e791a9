// The test procedure of core/METHOD.md §1 on one record, with the robustness
// stages of core/METHOD.md §6.
#include "core/campaign.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "core/units.h"

namespace servodrift::core {

namespace {

// Allan deviation of one axis's random-drift rate, binned to τ0.
std::optional<AllanResult> AllanOf(const std::vector<double>& t_s, const std::vector<double>& rate,
                                   double tau0_s) {
  if (t_s.size() < 16) return std::nullopt;
  Result<AllanResult> a = OverlappingAllan(BinUniform(t_s, rate, tau0_s), tau0_s);
  if (!a) return std::nullopt;
  return std::move(a).value();
}

// Mean square of a residual series from its statistics (arcsec²).
double MeanSquare(const ResidualStats& s) {
  if (s.n == 0) return 0;
  const double n = static_cast<double>(s.n);
  return s.std_arcsec * s.std_arcsec * (n - 1) / n + s.mean_arcsec * s.mean_arcsec;
}

// The exact-kinematics prediction (core/METHOD.md §5.4), started from the
// drift coefficients and the paper-form curve at the fit-window start. It
// decides the verdict of the refined method when it converged and describes
// the fit window at least as well as the paper-form curve (core/METHOD.md
// §5.3).
void RunExact(const Series& fit_samples, const Series& eval_samples, const ExactFitOptions& opt,
              CampaignResult& r) {
  if (!opt.enabled) return;
  ExactState start;
  start.t0_unix_s = r.model.t0_unix_s;
  const AnglePair at0 = EvaluateModel(r.model, start.t0_unix_s);
  start.theta_x0_deg = at0.theta_x_deg;
  start.theta_y0_deg = at0.theta_y_deg;
  start.drift = {r.drift.a0_deg_per_h.value, r.drift.a1_per_h.value, r.drift.a2_per_h.value,
                 r.drift.b0_deg_per_h.value, r.drift.b1_per_h.value, r.drift.b2_per_h.value};
  Result<ExactFit> fit = FitExact(fit_samples, start, opt);
  if (!fit) {
    r.exact_error = fit.error();
    return;
  }
  r.exact = std::move(fit).value();
  r.exact_evaluation = EvaluateExact(r.exact->state, eval_samples, r.exact->step_s);
  const double paper_ms =
      r.model.diagnostics.rms_inner_arcsec * r.model.diagnostics.rms_inner_arcsec +
      r.model.diagnostics.rms_outer_arcsec * r.model.diagnostics.rms_outer_arcsec;
  const double exact_ms = MeanSquare(r.exact->fit_inner) + MeanSquare(r.exact->fit_outer);
  // The `paper` method reproduces the paper's procedure, verdict included.
  r.verdict_from_exact = r.model.method == Method::kRefined && r.exact->converged &&
                         std::isfinite(exact_ms) && exact_ms <= paper_ms;
}

// Fit-window refits while level shifts are found (core/METHOD.md §6.2).
constexpr int kMaxShiftRefits = 6;
// Refits of warmup_h = "auto" (core/METHOD.md §6.3).
constexpr int kMaxWarmupRounds = 4;
// A modelled shift's size is refined while the jump left at it exceeds this.
constexpr double kShiftRefineArcsec = 0.01;

std::string Format(const char* fmt, double a, double b = 0, double c = 0) {
  char buf[256];
  std::snprintf(buf, sizeof buf, fmt, a, b, c);
  return buf;
}

double Hours(double t, double start) { return (t - start) / kSecondsPerHour; }

// Residuals (arcsec) of a series against the fitted curve.
void CurveResiduals(const ModelFit& m, const Series& s, std::vector<double>* rx,
                    std::vector<double>* ry) {
  rx->resize(s.size());
  ry->resize(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    const AnglePair p = EvaluateModel(m, s.t_s[i]);
    (*rx)[i] = (s.theta_x_deg[i] - p.theta_x_deg) * kArcsecPerDeg;
    (*ry)[i] = (s.theta_y_deg[i] - p.theta_y_deg) * kArcsecPerDeg;
  }
}

// Subtracts a level shift of size_arcsec from the samples at t ≥ t_step.
void RemoveShift(Series* s, Axis axis, double t_step, double size_arcsec) {
  std::vector<double>& x = axis == Axis::kInner ? s->theta_x_deg : s->theta_y_deg;
  const auto first = std::lower_bound(s->t_s.begin(), s->t_s.end(), t_step) - s->t_s.begin();
  for (auto i = static_cast<std::size_t>(first); i < x.size(); ++i) {
    x[i] -= size_arcsec / kArcsecPerDeg;
  }
}

Verdict Worse(Verdict a, Verdict b) { return static_cast<int>(a) >= static_cast<int>(b) ? a : b; }

Result<CampaignResult> RunOnce(const Series& record, const CampaignOptions& options,
                               double warmup_h) {
  const Plan& plan = options.plan;
  const RobustOptions& ro = options.robust;
  const double start = record.t_s.front();
  const double nominal = NominalInterval(record);
  const double fit_from = start + warmup_h * kSecondsPerHour;
  const double fit_to = fit_from + plan.fit_h * kSecondsPerHour;
  const double eval_to = fit_to + plan.eval_h * kSecondsPerHour;

  CampaignResult r;
  r.robust.warmup_used_h = warmup_h;
  r.fit_window = DescribeWindow(record, fit_from, fit_to, nominal);
  r.eval_window = DescribeWindow(record, fit_to, eval_to, nominal);
  const WindowInfo both = DescribeWindow(record, fit_from, eval_to, nominal);

  // 1. Glitches over days 2–3 (core/METHOD.md §6.1); their samples are
  //    dropped from every later stage.
  r.robust.glitches = DetectGlitches(record, both.begin, both.end, nominal, ro);
  Series work;
  {
    Series all = Slice(record, both);
    if (r.robust.glitches.glitches.empty()) {
      work = std::move(all);
    } else {
      std::vector<char> drop(all.size(), 0);
      for (const Glitch& g : r.robust.glitches.glitches) {
        drop[g.index - both.begin] = 1;
        (g.t_s < fit_to ? r.robust.glitches_fit : r.robust.glitches_eval) += 1;
      }
      work.reserve(all.size());
      for (std::size_t i = 0; i < all.size(); ++i) {
        if (!drop[i]) work.push_back(all.t_s[i], all.theta_x_deg[i], all.theta_y_deg[i]);
      }
    }
  }
  const double work_nominal = nominal;
  const auto fit_slice = [&] {
    return Slice(work, DescribeWindow(work, fit_from, fit_to, work_nominal));
  };

  // 2. Fit, with level shifts found in its residuals removed from the
  //    samples after them and the fit repeated (core/METHOD.md §6.2).
  Series fit_samples = fit_slice();
  std::vector<double> rx, ry;
  for (int pass = 0;; ++pass) {
    Result<ModelFit> model = FitModel(fit_samples, fit_from, options.fit);
    if (!model) return model.error();
    r.model = std::move(model).value();
    CurveResiduals(r.model, fit_samples, &rx, &ry);
    if (pass >= kMaxShiftRefits) break;
    bool changed = false;
    // Known shifts: the jump left at each after the refit is added to it.
    for (LevelShift& ls : r.robust.shifts_fit) {
      const double jump = MeasureJump(fit_samples.t_s, ls.axis == Axis::kInner ? rx : ry, ls.t_s,
                                      ro.shift_refine_s);
      if (std::abs(jump) > kShiftRefineArcsec) {
        RemoveShift(&work, ls.axis, ls.t_s, jump);
        ls.size_arcsec += jump;
        changed = true;
      }
    }
    // New shifts: only the strongest per refit, since a large step biases
    // the whole fit and can raise smaller excursions elsewhere.
    const double block = ro.shift_bin_s * ro.shift_block_bins;
    std::optional<LevelShift> strongest;
    for (Axis axis : {Axis::kInner, Axis::kOuter}) {
      for (const LevelShift& ls :
           DetectLevelShifts(fit_samples.t_s, axis == Axis::kInner ? rx : ry, axis, ro)) {
        const bool known = std::any_of(
            r.robust.shifts_fit.begin(), r.robust.shifts_fit.end(), [&](const LevelShift& k) {
              return k.axis == axis && std::abs(k.t_s - ls.t_s) < 2 * block;
            });
        if (!known && (!strongest || std::abs(ls.z) > std::abs(strongest->z))) strongest = ls;
      }
    }
    if (strongest) {
      RemoveShift(&work, strongest->axis, strongest->t_s, strongest->size_arcsec);
      r.robust.shifts_fit.push_back(*strongest);
      changed = true;
    }
    if (!changed) break;
    fit_samples = fit_slice();
  }
  Result<DriftFit> drift = FitDriftCoefficients(fit_samples);
  if (!drift) return drift.error();
  r.drift = std::move(drift).value();

  // The detectors judge the residuals against the identified noise model,
  // rotated by the oscillator in cone coordinates (core/METHOD.md §6.3).
  const bool cone = r.model.coordinates == Coordinates::kCone;

  // 4. Evaluation: the verdict's statistic without glitches (and with the
  //    fit window's shifts removed); the raw one beside it.
  if (r.eval_window.samples == 0) {
    return Error{ErrorCode::kEmptyWindow, "the evaluation window holds no sample"};
  }
  const bool altered = !r.robust.glitches.glitches.empty() || !r.robust.shifts_fit.empty();
  const WindowInfo work_eval = DescribeWindow(work, fit_to, eval_to, work_nominal);
  const Series eval_samples = Slice(work, work_eval);
  r.evaluation = Evaluate(r.model, eval_samples);
  RunExact(fit_samples, eval_samples, options.exact, r);
  // 5. Structure left at ωd and its harmonics in the fit residuals of the
  //    prediction that decides: what the exact fit leaves when it decides,
  //    so a large cone's paper-form misfit is not called model inadequacy,
  //    else the paper-form curve's (core/METHOD.md §6.4).
  {
    std::vector<double> ex, ey;
    if (r.verdict_from_exact)
      ExactResiduals(r.exact->state, fit_samples, r.exact->step_s, &ex, &ey);
    const std::vector<double>& hx = r.verdict_from_exact ? ex : rx;
    const std::vector<double>& hy = r.verdict_from_exact ? ey : ry;
    r.robust.harmonics_inner = HarmonicStructure(fit_samples.t_s, hx, r.model.omega_d_rad_s.value,
                                                 r.model.noise.inner, cone, &r.model.noise.outer);
    r.robust.harmonics_outer = HarmonicStructure(fit_samples.t_s, hy, r.model.omega_d_rad_s.value,
                                                 r.model.noise.outer, cone, &r.model.noise.inner);
  }
  // Raw statistics: the paper-form curve's on every recorded sample, beside
  // `evaluation` (the same curve without glitches and fit-window shifts).
  if (altered) {
    const Evaluation raw = Evaluate(r.model, Slice(record, r.eval_window));
    r.robust.raw_inner = raw.inner;
    r.robust.raw_outer = raw.outer;
  } else {
    r.robust.raw_inner = r.evaluation.inner;
    r.robust.raw_outer = r.evaluation.outer;
  }
  // Level shifts in the evaluation window: on the residuals that decide the
  // verdict (core/METHOD.md §5.3), so a large cone's paper-form misfit is
  // not taken for a step.
  const Evaluation& deciding = r.verdict_from_exact ? r.exact_evaluation : r.evaluation;
  for (Axis axis : {Axis::kInner, Axis::kOuter}) {
    for (const LevelShift& ls : DetectLevelShifts(
             deciding.t_s, axis == Axis::kInner ? deciding.inner_arcsec : deciding.outer_arcsec,
             axis, ro)) {
      r.robust.shifts_eval.push_back(ls);
    }
  }
  // Warm-up transient left in the fit window: residuals of days 2–3, the
  // evaluation window's level shifts taken out (core/METHOD.md §6.3).
  {
    std::vector<double> t = fit_samples.t_s;
    t.insert(t.end(), r.evaluation.t_s.begin(), r.evaluation.t_s.end());
    const std::size_t n_fit = fit_samples.size();
    std::vector<double> e(t.size());
    for (Axis axis : {Axis::kInner, Axis::kOuter}) {
      const bool in = axis == Axis::kInner;
      const std::vector<double>& ef = in ? rx : ry;
      const std::vector<double>& ev = in ? r.evaluation.inner_arcsec : r.evaluation.outer_arcsec;
      std::copy(ef.begin(), ef.end(), e.begin());
      std::copy(ev.begin(), ev.end(), e.begin() + static_cast<std::ptrdiff_t>(n_fit));
      for (const LevelShift& ls : r.robust.shifts_eval) {
        if (ls.axis != axis) continue;
        for (std::size_t i = n_fit; i < e.size(); ++i) {
          if (t[i] >= ls.t_s) e[i] -= ls.size_arcsec;
        }
      }
      (in ? r.robust.transient_inner : r.robust.transient_outer) =
          DetectTransient(t, e, fit_from, fit_to, r.model.omega_d_rad_s.value,
                          in ? r.evaluation.inner.noise : r.evaluation.outer.noise, ro, cone,
                          in ? &r.evaluation.outer.noise : &r.evaluation.inner.noise);
    }
  }

  // Random drift over the fit and evaluation windows (days 2–3).
  const DriftRateSeries rates = ExactDriftRates(work, &r.drift);
  const double tau0 = std::max(nominal, 1.0);
  r.allan_inner = AllanOf(rates.t_s, rates.x_deg_per_h, tau0);
  r.allan_outer = AllanOf(rates.t_s, rates.y_deg_per_h, tau0);
  // From the residuals that decide the verdict (core/METHOD.md §5.3).
  const DriftRateSeries residual_rates =
      ResidualRates(r.verdict_from_exact ? r.exact_evaluation : r.evaluation);
  r.allan_residual_inner = AllanOf(residual_rates.t_s, residual_rates.x_deg_per_h, tau0);
  r.allan_residual_outer = AllanOf(residual_rates.t_s, residual_rates.y_deg_per_h, tau0);

  r.acceptance = Judge(options.limits, r.verdict_from_exact ? r.exact_evaluation : r.evaluation,
                       r.model, &r.drift);
  return r;
}

// Warnings and the verdict's causes from what the stages found
// (core/METHOD.md §6.5).
void Conclude(const CampaignOptions& options, double start, CampaignResult* r) {
  const RobustOptions& ro = options.robust;
  Robustness& rb = r->robust;
  Acceptance& a = r->acceptance;
  const auto degrade = [&](Verdict v, std::string reason) {
    a.verdict = Worse(a.verdict, v);
    a.reasons.push_back(std::move(reason));
  };

  const std::vector<Glitch>& gl = rb.glitches.glitches;
  if (!gl.empty()) {
    const double share = static_cast<double>(gl.size()) /
                         static_cast<double>(std::max<std::size_t>(1, rb.glitches.tested));
    double largest = 0;
    for (const Glitch& g : gl) largest = std::max(largest, std::abs(g.size_arcsec));
    Warning w;
    w.code = "outliers";
    w.message =
        Format("%.0f isolated glitch(es) excluded (%.0f in the fit window, ",
               static_cast<double>(gl.size()), static_cast<double>(rb.glitches_fit)) +
        Format("%.0f in the evaluation window; largest %.1f″, threshold %.2gσ); ",
               static_cast<double>(rb.glitches_eval), largest, rb.glitches.threshold_sigma) +
        Format("day-3 std inner %.3f″ (raw %.3f″), ", r->evaluation.inner.std_arcsec,
               rb.raw_inner.std_arcsec) +
        Format("outer %.3f″ (raw %.3f″)", r->evaluation.outer.std_arcsec, rb.raw_outer.std_arcsec);
    w.from_s = gl.front().t_s;
    w.to_s = gl.back().t_s;
    w.value = static_cast<double>(gl.size());
    r->warnings.push_back(std::move(w));
    if (share > ro.fail_outlier_share) {
      degrade(Verdict::kFail, Format("glitches in %.3g %% of the samples (fail above %.3g %%)",
                                     100 * share, 100 * ro.fail_outlier_share));
    } else if (share > ro.max_outlier_share) {
      degrade(Verdict::kMarginal,
              Format("glitches in %.3g %% of the samples (marginal above %.3g %%)", 100 * share,
                     100 * ro.max_outlier_share));
    }
  }
  // A level shift's warning; `where` and `what` say which window and what was
  // done with it.
  const auto shift_warning = [&](const LevelShift& ls, const char* where, const char* what) {
    Warning w;
    w.code = "level_shift";
    w.message = std::string(where) + AxisName(ls.axis) +
                Format(" axis: level shift of %.2f″ at %.3f h (z = %.0f)", ls.size_arcsec,
                       Hours(ls.t_s, start), ls.z) +
                what;
    w.from_s = ls.t_s;
    w.value = ls.size_arcsec;
    return w;
  };
  for (const LevelShift& ls : rb.shifts_fit) {
    r->warnings.push_back(shift_warning(
        ls, "fit window, ", ", modelled: removed from the later samples before the fit"));
  }
  for (const LevelShift& ls : rb.shifts_eval) {
    Warning w =
        shift_warning(ls, "evaluation window, ", "; the day-3 residual statistics include it");
    degrade(Verdict::kMarginal, w.message);
    r->warnings.push_back(std::move(w));
  }
  for (Axis axis : {Axis::kInner, Axis::kOuter}) {
    const Transient& t = axis == Axis::kInner ? rb.transient_inner : rb.transient_outer;
    if (!t.detected) continue;
    Warning w;
    w.code = "warmup_unsettled";
    w.message = std::string(AxisName(axis)) +
                Format(" axis: a transient (τ ≈ %.3g h, %.3g″ at the fit-window start, χ² = %.0f)",
                       t.tau_h, t.amplitude_arcsec, t.chi2) +
                Format(" is still present after the %.3g h warm-up; settled at ≈ %.1f h",
                       rb.warmup_used_h, Hours(t.settled_unix_s, start));
    w.from_s = start + rb.warmup_used_h * kSecondsPerHour;
    w.to_s = t.settled_unix_s;
    w.value = Hours(t.settled_unix_s, start);
    // A warning only: over one record a Gauss–Markov drift of similar τ is
    // partly the same shape (core/METHOD.md §6.3), so it does not decide the
    // verdict.
    r->warnings.push_back(std::move(w));
  }
  for (Axis axis : {Axis::kInner, Axis::kOuter}) {
    const Harmonics& h = axis == Axis::kInner ? rb.harmonics_inner : rb.harmonics_outer;
    if (!(h.chi2 > ro.harmonic_chi2 && h.rms_arcsec > ro.harmonic_min_arcsec)) continue;
    Warning w;
    w.code = "model_inadequate";
    w.message = std::string(AxisName(axis)) +
                Format(
                    " axis: the fit residuals hold structure at ωd and its harmonics "
                    "(rms %.2f″, χ²₆ = %.0f > %.0f)",
                    h.rms_arcsec, h.chi2, ro.harmonic_chi2);
    w.value = h.rms_arcsec;
    r->warnings.push_back(std::move(w));
  }
}

}  // namespace

Result<CampaignResult> RunCampaign(const Series& record, const CampaignOptions& options) {
  if (Result<bool> v = ValidateSeries(record); !v) return v.error();
  if (record.empty()) return Error{ErrorCode::kEmptyInput, "the record holds no samples"};
  const Plan& plan = options.plan;
  if (!(plan.warmup_h >= 0) || !(plan.fit_h > 0) || !(plan.eval_h > 0)) {
    return Error{ErrorCode::kBadPlan, "warm-up must be ≥ 0 h and fit and evaluation windows > 0 h"};
  }
  const double start = record.t_s.front();
  Result<CampaignResult> r = RunOnce(record, options, plan.warmup_h);
  if (!r) return r;
  std::string auto_note;
  if (plan.warmup_auto) {
    // Each refit may still show the tail of the transient (its settling time
    // was estimated from a biased fit): move on until none is found.
    for (int round = 0; round < kMaxWarmupRounds; ++round) {
      const Robustness& rb = r->robust;
      double settled = 0;
      for (const Transient* t : {&rb.transient_inner, &rb.transient_outer}) {
        if (t->detected) settled = std::max(settled, t->settled_unix_s);
      }
      if (settled == 0) break;
      // Whole half-hours past the settling time, at least half an hour on.
      const double h = std::max(std::ceil(2 * Hours(settled, start)) / 2, rb.warmup_used_h + 0.5);
      if (h > plan.warmup_max_h) {
        auto_note = Format(
            "warm-up \"auto\": the transient settles at ≈ %.1f h, beyond "
            "warmup_max_h = %.3g h; the fit window starts at %.3g h",
            Hours(settled, start), plan.warmup_max_h, rb.warmup_used_h);
        break;
      }
      Result<CampaignResult> again = RunOnce(record, options, h);
      if (!again) {
        auto_note = "warm-up \"auto\": a fit window from " + Format("%.3g h", h) + " failed (" +
                    std::string(again.error().name()) + "); the fit window starts at " +
                    Format("%.3g h", rb.warmup_used_h);
        break;
      }
      r = std::move(again);
      auto_note = Format(
          "warm-up \"auto\": a transient was found; the fit window starts at "
          "%.3g h instead of %.3g h",
          h, plan.warmup_h);
    }
  }
  Conclude(options, start, &r.value());
  if (!auto_note.empty()) {
    Warning w;
    w.code = "warmup_auto";
    w.message = auto_note;
    w.value = r->robust.warmup_used_h;
    r.value().warnings.push_back(std::move(w));
  }
  return r;
}

}  // namespace servodrift::core
