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
      "not_evaluated": {"type": "integer", "minimum": 0}, "with_warnings": {"type": "integer", "minimum": 0},
      "notes": {"type": "integer", "minimum": 0, "description": "How many notes the report lists"},
      "out_of_control_models": {"type": "array", "items": {"type": "string"},
                                "description": "The gyro models whose fleet charts fire a rule (period reports)"}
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
      "change": {"type": ["object", "null"]}, "figures": {"type": "object"}, "error": {"type": "object"},
      "signoff": {"oneOf": [{"type": "null"}, {
        "type": "object", "additionalProperties": false,
        "required": ["id", "fit_id", "decision", "reason", "actor", "role", "verdict", "at", "this_fit"],
        "description": "The run's current QA sign-off; this_fit: it signs this campaign's fit off",
        "properties": {"id": {"type": "integer"}, "fit_id": {"type": "integer"},
                       "decision": {"type": "string", "enum": ["accept", "reject"]}, "reason": {"type": "string"},
                       "actor": {"type": "string"}, "role": {"type": "string"}, "verdict": {"type": "string"},
                       "at": {"type": ["number", "null"]}, "this_fit": {"type": "boolean"}}}]},
      "history_stats": {
        "type": "object", "description": "Per coefficient with standard errors, over the gyro's campaigns: repeatability and aging (core/METHOD.md)",
        "additionalProperties": {
          "type": "object", "additionalProperties": false, "required": ["campaigns", "repeatability", "aging"],
          "properties": {
            "campaigns": {"type": "integer", "minimum": 1},
            "repeatability": {"oneOf": [
              {"$ref": "#/components/schemas/HistoryStatError"},
              {"type": "object", "additionalProperties": false,
               "required": ["tau", "tau_ci_low", "tau_ci_high", "mean", "mean_se", "p", "reading"],
               "properties": {"tau": {"type": ["number", "null"]}, "tau_ci_low": {"type": ["number", "null"]},
                              "tau_ci_high": {"type": ["number", "null"]}, "mean": {"type": ["number", "null"]},
                              "mean_se": {"type": ["number", "null"]}, "p": {"type": ["number", "null"]},
                              "reading": {"type": "string"}}}]},
            "aging": {"oneOf": [
              {"$ref": "#/components/schemas/HistoryStatError"},
              {"type": "object", "additionalProperties": false,
               "required": ["slope_per_30d", "slope_per_30d_se", "slope_ci_low", "slope_ci_high", "p", "max_abs_jump"],
               "properties": {"slope_per_30d": {"type": ["number", "null"]}, "slope_per_30d_se": {"type": ["number", "null"]},
                              "slope_ci_low": {"type": ["number", "null"]}, "slope_ci_high": {"type": ["number", "null"]},
                              "p": {"type": ["number", "null"]}, "max_abs_jump": {"type": ["number", "null"]},
                              "limits": {"type": "object", "additionalProperties": false, "required": ["slope_per_30d", "jump"],
                                         "description": "The gyro model's profile aging limits (limits.aging); null: none",
                                         "properties": {"slope_per_30d": {"type": ["number", "null"]}, "jump": {"type": ["number", "null"]}}},
                              "slope_exceeds": {"type": "boolean"}, "jump_exceeds": {"type": "boolean"}}}]}
          }
        }
      }
    }
  },
  "HistoryStatError": {
    "type": "object", "additionalProperties": false, "required": ["error", "message"],
    "description": "Too few campaigns (or no spread) for the statistic",
    "properties": {"error": {"type": "string"}, "message": {"type": "string"}}
  },
  "ReportNote": {
    "type": "object", "additionalProperties": false,
    "required": ["id", "run_id", "serial", "t_from", "t_to", "text", "author", "created_at"],
    "properties": {"id": {"type": "integer"}, "run_id": {"type": "integer"}, "serial": {"type": "string"},
                   "t_from": {"type": ["number", "null"]}, "t_to": {"type": ["number", "null"]}, "text": {"type": "string"},
                   "author": {"type": "string"}, "created_at": {"type": ["number", "null"]}}
  },
  "SpcCapability": {
    "type": "object", "additionalProperties": false,
    "required": ["lower", "upper", "n", "mean", "sigma_within", "sigma_overall", "cp", "cpk", "pp", "ppk",
                 "cpk_ci_low", "cpk_ci_high", "confidence"],
    "properties": {
      "lower": {"type": ["number", "null"]}, "upper": {"type": ["number", "null"]}, "n": {"type": "integer", "minimum": 0},
      "mean": {"type": ["number", "null"]}, "sigma_within": {"type": ["number", "null"]}, "sigma_overall": {"type": ["number", "null"]},
      "cp": {"type": ["number", "null"]}, "cpk": {"type": ["number", "null"]}, "pp": {"type": ["number", "null"]},
      "ppk": {"type": ["number", "null"]}, "cpk_ci_low": {"type": ["number", "null"]}, "cpk_ci_high": {"type": ["number", "null"]},
      "confidence": {"type": "number"}
    }
  },
  "SpcMetric": {
    "type": "object", "additionalProperties": false,
    "required": ["unit", "label", "points", "chart", "mr", "violations", "out_of_control", "capability", "capability_reason", "limit"],
    "description": "One metric's I-MR chart over the model's campaigns (core/METHOD.md §9); chart and mr null (with error) when it cannot be drawn",
    "properties": {
      "unit": {"type": "string"}, "label": {"type": "string"},
      "points": {"type": "array", "items": {
        "type": "object", "additionalProperties": false, "required": ["serial", "run", "fit", "t", "value", "se"],
        "properties": {"serial": {"type": "string"}, "run": {"type": "integer"}, "fit": {"type": "integer"},
                       "t": {"type": ["number", "null"]}, "value": {"type": ["number", "null"]}, "se": {"type": ["number", "null"]}}}},
      "chart": {"oneOf": [{"type": "null"}, {
        "type": "object", "additionalProperties": false, "required": ["n", "centre", "sigma_within", "sigma_overall", "lcl", "ucl"],
        "properties": {"n": {"type": "integer", "minimum": 0}, "centre": {"type": ["number", "null"]},
                       "sigma_within": {"type": ["number", "null"]}, "sigma_overall": {"type": ["number", "null"]},
                       "lcl": {"type": ["number", "null"]}, "ucl": {"type": ["number", "null"]}}}]},
      "mr": {"oneOf": [{"type": "null"}, {
        "type": "object", "additionalProperties": false, "required": ["values", "centre", "ucl", "lcl", "above"],
        "properties": {"values": {"type": "array", "items": {"type": ["number", "null"]}, "description": "Moving ranges; the first is null"},
                       "centre": {"type": ["number", "null"]}, "ucl": {"type": ["number", "null"]}, "lcl": {"type": ["number", "null"]},
                       "above": {"type": "array", "items": {"type": "integer"}, "description": "Indices of points whose moving range is above ucl"}}}]},
      "violations": {"type": "array", "items": {
        "type": "object", "additionalProperties": false, "required": ["rule", "name", "indices", "serials", "runs"],
        "properties": {"rule": {"type": "integer", "minimum": 1, "maximum": 8}, "name": {"type": "string"},
                       "indices": {"type": "array", "items": {"type": "integer"}},
                       "serials": {"type": "array", "items": {"type": "string"}},
                       "runs": {"type": "array", "items": {"type": "integer"}}}}},
      "out_of_control": {"type": "boolean"},
      "capability": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/SpcCapability"}]},
      "capability_reason": {"type": ["string", "null"], "description": "Why there is no capability"},
      "limit": {"oneOf": [{"type": "null"}, {
        "type": "object", "additionalProperties": false, "required": ["key", "value", "source", "two_sided"],
        "properties": {"key": {"type": "string"}, "value": {"type": ["number", "null"]},
                       "source": {"type": "string", "enum": ["profile", "default"]}, "two_sided": {"type": "boolean"}}}]},
      "error": {"type": "object", "additionalProperties": false, "required": ["code", "message"],
                "properties": {"code": {"type": "string"}, "message": {"type": "string"}}}
    }
  },
  "ModelSpc": {
    "type": "object", "additionalProperties": false,
    "required": ["model", "since", "until", "campaigns", "truncated", "gyros", "out_of_control", "profile", "analysis", "metrics"],
    "description": "A gyro model's fleet control charts over its campaigns (reports/model_spc.h)",
    "properties": {
      "model": {"type": "string"}, "since": {"type": ["number", "null"]}, "until": {"type": ["number", "null"]},
      "campaigns": {"type": "integer", "minimum": 0}, "truncated": {"type": "boolean"},
      "gyros": {"type": "integer", "minimum": 0}, "out_of_control": {"type": "boolean"},
      "profile": {"type": "object", "additionalProperties": false, "required": ["source", "limits"],
                  "properties": {"source": {"type": "string", "enum": ["profile", "none"]}, "limits": {"type": ["object", "null"]}}},
      "analysis": {"type": "object", "additionalProperties": false, "required": ["software_version", "inputs_sha256", "rules", "alpha"],
                   "properties": {"software_version": {"type": "string"}, "inputs_sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
                                  "rules": {"type": "array", "items": {"type": "integer", "minimum": 1, "maximum": 8}},
                                  "alpha": {"type": "number"}}},
      "metrics": {"type": "object", "additionalProperties": {"$ref": "#/components/schemas/SpcMetric"},
                  "propertyNames": {"enum": ["a0", "b0", "std_x", "std_y", "warmup_h"]}}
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
          "until": {"type": ["number", "null"]}, "figure_points": {"type": "integer"}, "run_id": {"type": "integer"},
          "since_from": {"const": "first_campaign", "description": "Set when since was not given"},
          "timezone": {"type": "string", "description": "IANA zone the HTML prints its times in (absent in reports made before it was recorded: UTC)"}
        }
      },
      "summary": {"$ref": "#/components/schemas/ReportSummary"},
      "campaigns": {"type": "array", "items": {"$ref": "#/components/schemas/ReportCampaign"}},
      "not_evaluated": {"type": "array", "items": {"type": "object"}},
      "models": {"type": "array", "items": {"$ref": "#/components/schemas/ModelSpc"},
                 "description": "Period reports: the fleet control charts of each gyro model of the campaigns"},
      "notes": {"type": "array", "items": {"$ref": "#/components/schemas/ReportNote"},
                "description": "A run report's notes, or the notes in [since, until) of the runs not deleted"}
    }
  }
})json");
}

}  // namespace servodrift::server
