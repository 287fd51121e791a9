// Presentation of a campaign result: the JSON contract of `servodrift fit`
// (issue #2 §3, used by the HTTP API later) and the human Table-1 report.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "core/campaign.h"

namespace servodrift::server {

// The fit JSON (see README "JSON contract"). Every estimate carries `_se`.
nlohmann::json CampaignToJson(const core::CampaignResult& r, const core::CampaignOptions& opt);

// {"error": {"code": ..., "message": ...}}
nlohmann::json ErrorToJson(const core::Error& e);

// The paper's Table-1 layout (residual mean/std per axis, arcsec) followed by
// the fitted model and drift coefficients with standard errors and the
// verdict.
std::string CampaignToTable(const core::CampaignResult& r, const core::CampaignOptions& opt);

}  // namespace servodrift::server
