// The numbers a gyro's history reads from its stored fits: per coefficient
// (a0, ωd, a day-3 residual std, the warm-up settling time, …) its value and
// standard error, extracted by SQLite JSON paths from the fit JSON (README
// "JSON contract") without loading whole results
// (StoreReader::ListGyroFitValues, ListModelCampaignValues). One table of
// where each coefficient lives, used by the gyro history
// (api/gyro_history.h) and the fleet control charts (reports/model_spc.h).
// Pure; thread-safe.
#pragma once

#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "storage/store.h"

namespace servodrift::server {

// Where one coefficient lives in the fit JSON, as SQLite JSON paths.
struct HistoryCoefficient {
  const char* key;    // "a0_deg_per_h", … (GyroHistoryKeys' order)
  const char* unit;   // "deg/h", "1/h", "rad/s", "arcsec", "h"
  const char* value;  // path of the value
  // Its `_se`; for a residual std, which has none, the bounds of its stored
  // 95 % chi-square interval instead (core/METHOD.md §5.2).
  const char* se = nullptr;
  const char* ci_low = nullptr;
  const char* ci_high = nullptr;
  // The warm-up settling time: a value only where the plan detected
  // settling (options.warmup_h "auto" and a start below warmup_max_h), with
  // the fixed SE kHistoryWarmupSeH (core/METHOD.md §9.4).
  bool warmup_auto = false;
};

// Whether a stored fit may decide: "ok", current and not stale.
bool UsableFit(const FitRecord& f);

// The fit that decides a run in its history (and in a comparison): its
// usable result of the campaign window, else its newest usable manual fit;
// an index into `fits` (one run's, oldest first), nullopt when there is none.
std::optional<std::size_t> DecisiveFit(std::span<const FitRecord> fits);

// SE of a settling time, h: the detector's measured error (within 0.6 h of
// the truth, METHOD.md §6.3) taken as one SD, which covers the rounding up
// to half hours too. Conservative: a larger SE only hides run-to-run spread.
inline constexpr double kHistoryWarmupSeH = 0.6;

// Every coefficient of the history, in the gyro history's order: the drift
// coefficients, ωd, the day-3 residual std per axis and warmup_h.
const std::vector<HistoryCoefficient>& HistoryCoefficients();

// The coefficient named `key`; nullptr when there is none.
const HistoryCoefficient* FindHistoryCoefficient(std::string_view key);

// A value and its SE; se is NaN when the fit has none for it.
struct ValueSe {
  double value = 0;
  double se = 0;
};

// The JSON paths of a list of coefficients, for ListGyroFitValues /
// ListModelCampaignValues, and the coefficients read back from one fit's
// answer (the JSON array of the values at those paths). Per coefficient
// the paths are its value, then its se (or ci_low, ci_high; for a
// warmup_auto one, the plan's options.warmup_h and options.warmup_max_h).
class HistoryExtractor {
 public:
  explicit HistoryExtractor(std::vector<const HistoryCoefficient*> coefficients);

  const std::vector<std::string>& paths() const { return paths_; }
  std::size_t size() const { return coefficients_.size(); }
  const HistoryCoefficient& coefficient(std::size_t i) const { return *coefficients_[i]; }

  // Coefficient `i` of one fit's extracted `values`: nullopt when its value
  // is missing or not a finite number (a settling time also when the plan
  // was not "auto" or the start reached warmup_max_h: censored). A residual
  // std's SE is taken from its 95 % interval, (high − low)/(2 z_0.975);
  // se is NaN when the SE (or a bound) is missing.
  std::optional<ValueSe> Extract(const nlohmann::json& values, std::size_t i) const;

  // The values at paths() of a parsed fit JSON, as the store's extraction
  // answers them (null where a path is absent): for a caller that holds
  // the whole fit.
  nlohmann::json ValuesOf(const nlohmann::json& fit) const;

 private:
  std::vector<const HistoryCoefficient*> coefficients_;
  std::vector<std::string> paths_;
  std::vector<std::size_t> first_;  // where each coefficient's values start
};

}  // namespace servodrift::server
