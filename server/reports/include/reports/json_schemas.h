// JSON Schemas (2020-12, as OpenAPI 3.1 components) of what this room
// writes: the fit JSON contract (fit_format.h, README "JSON contract") and
// the report JSON (report_builder.h). The api room puts them under
// components/schemas of GET /api/v1/openapi.json; their $refs point there
// ("#/components/schemas/<name>").
#pragma once

#include <nlohmann/json.hpp>

namespace servodrift::server {

// {"Fit": ..., "Warnings": ..., "FitSeries": ..., ...}: the fit JSON (a
// fitted window, or the insufficient_data object), as GET /api/v1/fits/{fid}
// serves it with its storage fields; its figure series.
nlohmann::json FitSchemas();

// {"Report": ..., "ReportSummary": ..., ...}: the report JSON.
nlohmann::json ReportSchemas();

}  // namespace servodrift::server
