// Presentation of a campaign result: the JSON contract of `servodrift fit`
// (also answered by the HTTP API) and the human Table-1 report.
#pragma once

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/campaign.h"

namespace servodrift::server {

// The fit JSON (see README "JSON contract"). Every estimate carries `_se`.
// Non-finite numbers are never emitted: they become null.
nlohmann::json CampaignToJson(const core::CampaignResult& r, const core::CampaignOptions& opt);

// A window's description: from, to, samples, coverage, nominal interval, and
// its gaps (at most 100 listed; gap_count and longest_gap_s exact).
nlohmann::json WindowToJson(const core::WindowInfo& w);

// Warnings as the contract's list: {code, message, from?, to?, value?}.
nlohmann::json WarningsToJson(const std::vector<core::Warning>& warnings);

// The paper's Table-1 layout (residual mean/std per axis, arcsec) followed by
// the fitted model and drift coefficients with standard errors and the
// verdict.
std::string CampaignToTable(const core::CampaignResult& r, const core::CampaignOptions& opt);

// One column of a side-by-side report: a labelled result, or the error that
// prevented it (exactly one of result / error is set).
struct TableColumn {
  std::string label;  // e.g. "paper", "refined"
  const core::CampaignResult* result = nullptr;
  std::optional<core::Error> error;
};

// The same report with one column per method (e.g. paper vs refined on one
// record). `opt` supplies the plan and limits, shared by all columns.
// Precondition: columns is not empty.
std::string ComparisonTable(const std::vector<TableColumn>& columns,
                            const core::CampaignOptions& opt);

}  // namespace servodrift::server
