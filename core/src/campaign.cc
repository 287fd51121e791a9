// The test procedure of DOMAIN.md §4 on one record.
#include "core/campaign.h"

#include <algorithm>
#include <cmath>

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

}  // namespace

Result<CampaignResult> RunCampaign(const Series& record, const CampaignOptions& options) {
  if (Result<bool> v = ValidateSeries(record); !v) return v.error();
  if (record.empty()) return Error{"empty_input", "the record holds no samples"};
  const Plan& plan = options.plan;
  if (!(plan.warmup_h >= 0) || !(plan.fit_h > 0) || !(plan.eval_h > 0)) {
    return Error{"bad_plan", "warm-up must be ≥ 0 h and fit and evaluation windows > 0 h"};
  }
  const double start = record.t_s.front();
  const double nominal = NominalInterval(record);
  const double fit_from = start + plan.warmup_h * kSecondsPerHour;
  const double fit_to = fit_from + plan.fit_h * kSecondsPerHour;
  const double eval_to = fit_to + plan.eval_h * kSecondsPerHour;

  CampaignResult r;
  r.fit_window = DescribeWindow(record, fit_from, fit_to, nominal);
  r.eval_window = DescribeWindow(record, fit_to, eval_to, nominal);
  const Series fit_samples = Slice(record, r.fit_window);
  Result<ModelFit> model = FitModel(fit_samples, fit_from, options.fit);
  if (!model) return model.error();
  r.model = std::move(model).value();
  Result<DriftFit> drift = FitDriftCoefficients(fit_samples);
  if (!drift) return drift.error();
  r.drift = std::move(drift).value();

  if (r.eval_window.samples == 0) {
    return Error{"empty_window", "the evaluation window holds no sample"};
  }
  const Series eval_samples = Slice(record, r.eval_window);
  r.evaluation = Evaluate(r.model, eval_samples);
  RunExact(fit_samples, eval_samples, options.exact, r);

  // Random drift over the fit and evaluation windows (days 2–3).
  WindowInfo both = DescribeWindow(record, fit_from, eval_to, nominal);
  const DriftRateSeries rates = ExactDriftRates(Slice(record, both), &r.drift);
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

}  // namespace servodrift::core
