// The whole test procedure on one record (DOMAIN.md §4): discard the
// warm-up, fit on the fit window, evaluate the nominal curve over the
// evaluation window, drift coefficients, Allan deviation, acceptance.
#pragma once

#include <optional>

#include "core/acceptance.h"
#include "core/allan.h"
#include "core/evaluation.h"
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
  Limits limits;
};

struct CampaignResult {
  WindowInfo fit_window;
  WindowInfo eval_window;
  ModelFit model;
  DriftFit drift;
  Evaluation evaluation;
  std::optional<AllanResult> allan;  // of the fit window's drift rate
  Acceptance acceptance;
};

// Errors: those of ValidateSeries and FitModel, plus "empty_window" when the
// evaluation window holds no sample.
Result<CampaignResult> RunCampaign(const Series& record,
                                   const CampaignOptions& options);

}  // namespace servodrift::core
