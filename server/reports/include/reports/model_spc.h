// Fleet statistical process control of one gyro model (core/spc.h,
// core/METHOD.md §9): every campaign of the model's gyros in campaign order
// (StoreReader::ListModelCampaignValues), per metric an individuals and
// moving-range chart, the Nelson rules and the capability against the
// model's acceptance profile. The answer of GET /api/v1/models/{model}/spc
// and the "models" section of the period reports; the I-MR chart as SVG.
#pragma once

#include <cmath>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"

namespace servodrift::server {

class StoreReader;

struct ModelSpcOptions {
  // Metric keys (ModelSpcMetricKeys), in the answer's order.
  std::vector<std::string> metrics = {"a0", "b0", "std_x", "std_y"};
  // Campaigns with fit_from in [since, until), Unix s.
  double since = -std::numeric_limits<double>::infinity();
  double until = std::numeric_limits<double>::infinity();
  std::vector<int> rules;  // Nelson rules 1–8; empty: all eight
  double alpha = 0.05;     // the Cpk interval is at 1 − α
  int max_campaigns = 20000;
};

// The metrics: "a0", "b0" (°/h, drift constants with their SEs), "std_x",
// "std_y" (″, day-3 residual std of the inner / outer axis; SE from the
// stored 95 % interval), "warmup_h" (h, the settling time a warmup_h "auto"
// campaign chose; other campaigns have none).
const std::vector<std::string>& ModelSpcMetricKeys();

// Options from the query parameters `metrics` (comma list of keys), `since`,
// `until` (Unix s), `rules` (comma list of 1–8, or "all", or "we" for the
// Western Electric rules = Nelson 1, 2, 5, 6) and `alpha`. Error
// "bad_param" naming the parameter.
core::Result<ModelSpcOptions> ParseModelSpcQuery(const std::map<std::string, std::string>& query);

// The control charts of `model` (contract in README "Fleet control charts"):
//   {model, since, until, campaigns, gyros, out_of_control, profile {source,
//    limits}, analysis {software_version, inputs_sha256, rules},
//    metrics: {key: {unit, label, points [{serial, run, fit, t, value, se}],
//      chart {n, centre, sigma_within, sigma_overall, lcl, ucl} | null,
//      mr {values (null first), centre, ucl, lcl, above (point indices)},
//      violations [{rule, name, indices, serials, runs}] (rules that fired),
//      out_of_control, capability {...} | null, capability_reason, error}}}
// inputs_sha256 is the SHA-256 over every used campaign's run id, fit id and
// extracted values and the profile's limits text: the same inputs give the
// same hash. "not_found" when the model has no gyro; storage errors.
// Not thread-safe on `reader`.
core::Result<nlohmann::json> ModelSpcJson(StoreReader& reader, std::string_view model,
                                          const ModelSpcOptions& options);

// GET /api/v1/models: {"models": [{model, gyros, campaigns, has_profile}]}.
core::Result<nlohmann::json> ModelsJson(StoreReader& reader);

// The I-MR chart of one metric of ModelSpcJson as an inline SVG (two
// panels: individuals with centre, ±3σ and specification limits, points that
// fire a rule marked red; moving ranges with MR̄ and UCL). "" when the metric
// has no chart.
std::string ModelSpcSvg(const nlohmann::json& metric, std::string_view title);

}  // namespace servodrift::server
