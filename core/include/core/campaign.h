// The whole test procedure on one record (DOMAIN.md §4): discard the
// warm-up, fit on the fit window, evaluate the nominal curve over the
// evaluation window, drift coefficients, Allan deviation, acceptance.
#pragma once

#include <optional>

#include "core/acceptance.h"
#include "core/allan.h"
#include "core/evaluation.h"
#include "core/exact_fit.h"
#include "core/identification.h"
#include "core/result.h"
#include "core/series.h"
#include "core/window.h"

namespace servodrift::core {

// Windows are measured from the first sample of the record.
struct Plan {
  double warmup_h = 24;
  double fit_h = 24;
  double eval_h = 24;
};

struct CampaignOptions {
  Plan plan;
  FitOptions fit;
  ExactFitOptions exact;
  Limits limits;
};

struct CampaignResult {
  WindowInfo fit_window;
  WindowInfo eval_window;
  ModelFit model;
  DriftFit drift;
  Evaluation evaluation;
  // Overlapping Allan deviation of each axis's random drift over the fit and
  // evaluation windows: the exact-kinematics drift rate (DOMAIN §5) minus
  // the fitted deterministic model a0 + a1 θx + a2 θy (resp. b…), binned to
  // τ0 = max(nominal interval, 1 s). Absent when the record is too short.
  std::optional<AllanResult> allan_inner;
  std::optional<AllanResult> allan_outer;
  // The same from the evaluation window's residuals (ResidualRates): the
  // random drift as the paper defines it, independent of the drift model.
  // The residuals are those the verdict judges (verdict_from_exact).
  std::optional<AllanResult> allan_residual_inner;
  std::optional<AllanResult> allan_residual_outer;
  // Exact-kinematics prediction (core/METHOD.md §5.4): the output-error fit
  // on the fit window and its residuals over the evaluation window. `exact`
  // is absent when disabled or when the fit failed (exact_error says why).
  std::optional<ExactFit> exact;
  std::optional<Error> exact_error;
  Evaluation exact_evaluation;
  // True when the residual-std checks judged the exact prediction's
  // residuals rather than the paper-form curve's (rule of core/METHOD.md
  // §5.3).
  bool verdict_from_exact = false;
  Acceptance acceptance;
};

// Errors: those of ValidateSeries and FitModel, plus "empty_window" when the
// evaluation window holds no sample.
Result<CampaignResult> RunCampaign(const Series& record, const CampaignOptions& options);

}  // namespace servodrift::core
