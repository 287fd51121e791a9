// Warnings of a campaign: what the record holds that the fit and the verdict
// had to handle (core/METHOD.md §6). Stable codes:
//   outliers          isolated single-sample glitches (excluded)
//   level_shift       a step of an axis angle (modelled in the fit window,
//                     reported in the evaluation window)
//   warmup_unsettled  a transient still present in the fit window
//   model_inadequate  structure at the cone frequency or its harmonics left
//                     in the evaluation residuals
#pragma once

#include <optional>
#include <string>

namespace servodrift::core {

struct Warning {
  std::string code;
  std::string message;           // human-readable, with units
  std::optional<double> from_s;  // Unix s: where it starts (or the event time)
  std::optional<double> to_s;    // Unix s: where it ends
  std::optional<double> value;   // the code's headline figure (unit in message)
};

}  // namespace servodrift::core
