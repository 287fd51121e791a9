// The whole test procedure on one record (core/METHOD.md §1): discard the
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
#include "core/robust.h"
#include "core/series.h"
#include "core/warnings.h"
#include "core/window.h"

namespace servodrift::core {

// Windows are measured from the first sample of the record.
struct Plan {
  double warmup_h = 24;
  double fit_h = 24;
  double eval_h = 24;
  // warmup_h = "auto": when a warm-up transient is found in the fit window
  // (core/METHOD.md §6.3), the fit window starts at its estimated settling
  // time instead, if that is within warmup_max_h of the record start.
  bool warmup_auto = false;
  double warmup_max_h = 36;
};

struct CampaignOptions {
  Plan plan;
  FitOptions fit;
  ExactFitOptions exact;
  Limits limits;
  RobustOptions robust;
};

// What the robustness stages found and did (core/METHOD.md §6).
struct Robustness {
  GlitchScan glitches;                  // over the fit and evaluation windows
  std::size_t glitches_fit = 0;         // of them, in the fit window
  std::size_t glitches_eval = 0;        // in the evaluation window
  std::vector<LevelShift> shifts_fit;   // modelled (removed from later samples)
  std::vector<LevelShift> shifts_eval;  // reported, not removed
  Transient transient_inner, transient_outer;
  Harmonics harmonics_inner, harmonics_outer;  // in the fit residuals
  // Day-3 statistics over every sample, glitches included; Evaluation's
  // inner/outer exclude them and are the verdict's statistic.
  ResidualStats raw_inner, raw_outer;
  // The warm-up actually used (differs from the plan under warmup_auto).
  double warmup_used_h = 0;
};

struct CampaignResult {
  WindowInfo fit_window;
  WindowInfo eval_window;
  ModelFit model;
  DriftFit drift;
  Evaluation evaluation;
  // Overlapping Allan deviation of each axis's random drift over the fit and
  // evaluation windows: the exact-kinematics drift rate (core/METHOD.md §3) minus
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
  Robustness robust;
  std::vector<Warning> warnings;
};

// Errors: those of ValidateSeries and FitModel, plus "empty_window" when the
// evaluation window holds no sample.
Result<CampaignResult> RunCampaign(const Series& record, const CampaignOptions& options);

}  // namespace servodrift::core
