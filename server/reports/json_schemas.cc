// JSON Schemas of the fit JSON and the report JSON (reports/json_schemas.h).
// Closed (additionalProperties: false) where README's JSON contract lists
// every field; open where it says "{ ... }" (allan, diagnostics, noise
// terms), with the fields it names typed.
#include "reports/json_schemas.h"

namespace servodrift::server {

using nlohmann::json;

json FitSchemas() {
  return json::parse(R"json({
  "ResidualStats": {
    "type": "object", "additionalProperties": false, "required": ["mean_arcsec", "std_arcsec", "max_abs_arcsec"],
    "properties": {
      "mean_arcsec": {"type": "number"}, "std_arcsec": {"type": "number"}, "max_abs_arcsec": {"type": "number"},
      "n": {"type": "integer"}, "n_effective": {"type": "number"},
      "std_ci_low_arcsec": {"type": ["number", "null"]}, "std_ci_high_arcsec": {"type": ["number", "null"]},
      "noise": {"type": "object"}
    }
  },
  "ResidualPair": {
    "type": "object", "additionalProperties": false, "required": ["inner", "outer"],
    "properties": {"inner": {"$ref": "#/components/schemas/ResidualStats"}, "outer": {"$ref": "#/components/schemas/ResidualStats"}}
  },
  "FitWindow": {
    "type": "object", "additionalProperties": false, "required": ["from", "to", "samples", "coverage"],
    "properties": {
      "from": {"type": "number"}, "to": {"type": "number"}, "samples": {"type": "integer", "minimum": 0},
      "coverage": {"type": "number", "minimum": 0, "maximum": 1}, "nominal_interval_s": {"type": ["number", "null"]},
      "gap_count": {"type": "integer", "minimum": 0},
      "gaps": {"type": "array", "items": {"type": "object", "additionalProperties": false, "required": ["from", "to", "duration_s"],
               "properties": {"from": {"type": "number"}, "to": {"type": "number"}, "duration_s": {"type": "number"}}}},
      "gaps_truncated": {"type": "boolean"}, "longest_gap_s": {"type": ["number", "null"]}
    }
  },
  "Warnings": {
    "type": "array", "description": "What the record holds that the fit and verdict had to handle; codes may be added",
    "items": {
      "type": "object", "additionalProperties": false, "required": ["code", "message"],
      "properties": {
        "code": {"type": "string", "examples": ["outliers", "level_shift", "warmup_unsettled", "model_inadequate", "warmup_auto", "angle_unit", "low_coverage"]},
        "message": {"type": "string"}, "from": {"type": "number"}, "to": {"type": "number"}, "value": {"type": "number"}
      }
    }
  },
  "FitVerdict": {
    "type": "object", "required": ["result"],
    "properties": {
      "result": {"type": "string", "enum": ["pass", "marginal", "fail", "insufficient_data", "unknown"]},
      "limits": {"type": "object"}, "checks": {"type": "array", "items": {"type": "object"}},
      "reasons": {"type": "array", "items": {"type": "string"}},
      "residuals_from": {"type": "string", "enum": ["exact", "model"]},
      "min_coverage": {"type": "number"}
    }
  },
  "Fit": {
    "type": "object", "additionalProperties": false, "required": ["id", "run_id", "method", "verdict", "warnings"],
    "description": "The fit JSON contract (README \"JSON contract\"): a fitted window, or the insufficient_data object (status insufficient_data, fit_window, eval_window); GET adds the storage fields (trigger, created_at, stale, status)",
    "properties": {
      "id": {"type": "integer"}, "run_id": {"type": "integer"},
      "method": {"type": "string", "enum": ["refined", "paper"]},
      "status": {"type": "string"}, "trigger": {"type": "string"}, "window_key": {"type": ["string", "null"]},
      "created_at": {"type": ["number", "null"]}, "stale": {"type": "boolean"}, "limits_source": {"type": "string"},
      "windows": {"type": "object", "additionalProperties": false, "required": ["fit", "eval"],
                  "properties": {"fit": {"$ref": "#/components/schemas/FitWindow"}, "eval": {"$ref": "#/components/schemas/FitWindow"}}},
      "model": {"type": "object", "required": ["omega_d_rad_s", "zeta", "sigma_per_s", "inner", "outer"],
                "properties": {"omega_d_rad_s": {"type": "number"}, "zeta": {"type": "number"}, "sigma_per_s": {"type": "number"},
                               "omega_d_over_sidereal": {"type": "number"},
                               "inner": {"type": "object", "required": ["alpha0_deg", "alpha1_deg_per_h", "alpha2_deg", "phi_rad"],
                                         "properties": {"alpha0_deg": {"type": "number"}, "alpha1_deg_per_h": {"type": "number"},
                                                        "alpha2_deg": {"type": "number"}, "phi_rad": {"type": "number"}}},
                               "outer": {"type": "object", "required": ["beta0_deg", "beta1_deg_per_h", "beta2_deg", "phi_rad"],
                                         "properties": {"beta0_deg": {"type": "number"}, "beta1_deg_per_h": {"type": "number"},
                                                        "beta2_deg": {"type": "number"}, "phi_rad": {"type": "number"}}}}},
      "drift": {"type": "object", "required": ["a0_deg_per_h", "a1_per_h", "a2_per_h", "b0_deg_per_h", "b1_per_h", "b2_per_h"],
                "properties": {"a0_deg_per_h": {"type": "number"}, "a1_per_h": {"type": "number"}, "a2_per_h": {"type": "number"},
                               "b0_deg_per_h": {"type": "number"}, "b1_per_h": {"type": "number"}, "b2_per_h": {"type": "number"}}},
      "residuals": {"$ref": "#/components/schemas/ResidualPair"},
      "exact": {"oneOf": [
        {"type": "object", "required": ["error"], "properties": {"error": {"type": "object"}}},
        {"type": "object", "required": ["t0_unix_s", "iterations", "converged", "residuals"],
         "properties": {"t0_unix_s": {"type": "number"}, "iterations": {"type": "integer"}, "converged": {"type": "boolean"},
                        "bins": {"type": "integer"}, "fit_residuals": {"$ref": "#/components/schemas/ResidualPair"},
                        "residuals": {"$ref": "#/components/schemas/ResidualPair"}}}]},
      "allan": {"type": "object"}, "diagnostics": {"type": "object"},
      "verdict": {"$ref": "#/components/schemas/FitVerdict"},
      "warnings": {"$ref": "#/components/schemas/Warnings"},
      "input": {"type": "object", "properties": {"angle_unit": {"type": "string", "enum": ["deg", "rad", "arcsec"]}}},
      "robustness": {"type": "object",
                     "properties": {"glitches": {"type": "object"}, "level_shifts": {"type": "array"}, "transient": {"type": "object"},
                                    "harmonics": {"type": "object"}, "raw_residuals": {"$ref": "#/components/schemas/ResidualPair"},
                                    "warmup_used_h": {"type": ["number", "null"]}}},
      "options": {"type": "object"},
      "software": {"type": "object", "additionalProperties": false, "properties": {"name": {"type": "string"}, "version": {"type": "string"}}},
      "min_coverage": {"type": "number"},
      "fit_window": {"$ref": "#/components/schemas/FitWindow"}, "eval_window": {"$ref": "#/components/schemas/FitWindow"}
    }
  },
  "AngleSeries": {
    "type": "object", "required": ["t", "theta_x", "theta_y"],
    "properties": {"t": {"type": "array", "items": {"type": ["number", "null"]}},
                   "theta_x": {"type": "array", "items": {"type": ["number", "null"]}},
                   "theta_y": {"type": "array", "items": {"type": ["number", "null"]}},
                   "curve": {"type": "string"}}
  },
  "FitSeries": {
    "type": "object", "additionalProperties": false, "required": ["fit_id", "raw_series", "nominal_series", "residual_series"],
    "description": "Figure data of a fit; a member is null when the fit has none",
    "properties": {
      "fit_id": {"type": "integer"},
      "raw_series": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/AngleSeries"}]},
      "nominal_series": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/AngleSeries"}]},
      "residual_series": {"oneOf": [{"type": "null"}, {
        "type": "object", "additionalProperties": false, "required": ["t", "inner_arcsec", "outer_arcsec", "source_count"],
        "properties": {"t": {"type": "array", "items": {"type": ["number", "null"]}},
                       "inner_arcsec": {"type": "array", "items": {"type": ["number", "null"]}},
                       "outer_arcsec": {"type": "array", "items": {"type": ["number", "null"]}},
                       "source_count": {"type": "integer", "minimum": 0}}}]}
    }
  }
})json");
}

json ReportSchemas() {
  return json::parse(R"json({
  "ReportSummary": {
    "type": "object", "additionalProperties": false,
    "required": ["campaigns", "gyros", "pass", "marginal", "fail", "unknown"],
    "properties": {
      "campaigns": {"type": "integer", "minimum": 0}, "gyros": {"type": "integer", "minimum": 0},
      "pass": {"type": "integer", "minimum": 0}, "marginal": {"type": "integer", "minimum": 0},
      "fail": {"type": "integer", "minimum": 0}, "unknown": {"type": "integer", "minimum": 0},
      "not_evaluated": {"type": "integer", "minimum": 0}, "with_warnings": {"type": "integer", "minimum": 0}
    }
  },
  "ReportCampaign": {
    "type": "object", "required": ["serial", "table", "run", "fit", "verdict"],
    "properties": {
      "serial": {"type": "string"}, "gyro_model": {"type": ["string", "null"]},
      "table": {"type": "object"}, "run": {"type": "object"}, "fit": {"type": "object"},
      "windows": {"type": "object"}, "residuals": {"type": ["object", "null"]},
      "model": {"type": ["object", "null"]}, "drift": {"type": ["object", "null"]},
      "diagnostics": {"type": ["object", "null"]}, "verdict": {"type": "object"},
      "warnings": {"type": "array"}, "method": {"type": ["string", "null"]}, "options": {"type": ["object", "null"]},
      "software": {"type": ["object", "null"]}, "samples_sha256": {"type": "string"},
      "allan": {"type": ["object", "null"]}, "history": {"type": "array", "items": {"type": "object"}},
      "change": {"type": ["object", "null"]}, "figures": {"type": "object"}, "error": {"type": "object"}
    }
  },
  "Report": {
    "type": "object", "additionalProperties": false, "required": ["format", "meta", "summary", "campaigns"],
    "description": "The report JSON (reports/report_builder.h): every number finite or null",
    "properties": {
      "format": {"const": "servodrift-report/1"},
      "meta": {
        "type": "object", "additionalProperties": false,
        "required": ["kind", "software_version", "generated_at", "since", "until", "figure_points"],
        "properties": {
          "kind": {"type": "string", "enum": ["nightly", "on_demand", "run"]}, "software_version": {"type": "string"},
          "generated_at": {"type": ["number", "null"]}, "since": {"type": ["number", "null"]},
          "until": {"type": ["number", "null"]}, "figure_points": {"type": "integer"}, "run_id": {"type": "integer"}
        }
      },
      "summary": {"$ref": "#/components/schemas/ReportSummary"},
      "campaigns": {"type": "array", "items": {"$ref": "#/components/schemas/ReportCampaign"}},
      "not_evaluated": {"type": "array", "items": {"type": "object"}}
    }
  }
})json");
}

}  // namespace servodrift::server
