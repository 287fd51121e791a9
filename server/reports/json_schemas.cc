// JSON Schemas of the fit JSON and the report JSON (reports/json_schemas.h).
#include "reports/json_schemas.h"

namespace servodrift::server {

using nlohmann::json;

json FitSchemas() {
  return json::parse(R"json({
  "Fit": {"type": "object"},
  "FitSeries": {"type": "object"}
})json");
}

json ReportSchemas() {
  return json::parse(R"json({
  "Report": {"type": "object"},
  "ReportSummary": {"type": "object"}
})json");
}

}  // namespace servodrift::server
