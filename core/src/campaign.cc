// The test procedure of DOMAIN.md §4 on one record.
#include "core/campaign.h"

#include <algorithm>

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
  r.evaluation = Evaluate(r.model, Slice(record, r.eval_window));

  // Random drift over the fit and evaluation windows (days 2–3).
  WindowInfo both = DescribeWindow(record, fit_from, eval_to, nominal);
  const DriftRateSeries rates = ExactDriftRates(Slice(record, both), &r.drift);
  const double tau0 = std::max(nominal, 1.0);
  r.allan_inner = AllanOf(rates.t_s, rates.x_deg_per_h, tau0);
  r.allan_outer = AllanOf(rates.t_s, rates.y_deg_per_h, tau0);
  const DriftRateSeries residual_rates = ResidualRates(r.evaluation);
  r.allan_residual_inner = AllanOf(residual_rates.t_s, residual_rates.x_deg_per_h, tau0);
  r.allan_residual_outer = AllanOf(residual_rates.t_s, residual_rates.y_deg_per_h, tau0);

  r.acceptance = Judge(options.limits, r.evaluation, r.model, &r.drift);
  return r;
}

}  // namespace servodrift::core
