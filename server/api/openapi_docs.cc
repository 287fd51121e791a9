// HTTP API: the OpenAPI documentation of every route (Router::Describe):
// typed parameters, request and response schemas, the error codes each
// handler may answer with. The schemas are JSON Schema 2020-12 under
// components/schemas; the objects whose contract is closed say
// additionalProperties: false, so tests/web/openapi_validate.mjs catches a
// field the code sends and the document lacks. A route added without a
// Describe call here fails tests/server/api/openapi_docs_test.cc.
#include <string>
#include <utility>
#include <vector>

#include "api/compare.h"
#include "api_impl.h"
#include "reports/history_values.h"
#include "reports/json_schemas.h"

namespace servodrift::server {
namespace {

using core::ErrorCode;

json Ref(const std::string& name) { return {{"$ref", "#/components/schemas/" + name}}; }

// The shared schemas. Conventions of the contract (README "JSON contract"):
// time in Unix seconds, angles in degrees, residuals in arcseconds, rates in
// °/h; a number the service could not compute is null.
const char* const kSchemas = R"json({
  "Num": {"type": ["number", "null"], "description": "A number, or null when it does not apply or could not be computed"},
  "Health": {
    "type": "object", "additionalProperties": false, "required": ["status"],
    "properties": {"status": {"const": "ok"}}
  },
  "Ready": {
    "type": "object", "additionalProperties": false, "required": ["status", "schema_version"],
    "properties": {"status": {"const": "ready"}, "schema_version": {"type": "integer"}}
  },
  "OpenApiDocument": {
    "type": "object", "required": ["openapi", "info", "paths"],
    "properties": {"openapi": {"type": "string"}, "info": {"type": "object"}, "paths": {"type": "object"}},
    "description": "This document (OpenAPI 3.1)"
  },
  "AngleUnit": {"type": "string", "enum": ["deg", "rad", "arcsec"], "description": "The unit samples are sent in (stored in degrees)"},
  "TableCreate": {
    "type": "object", "required": ["name", "latitude_deg"],
    "properties": {
      "name": {"type": "string", "minLength": 1},
      "latitude_deg": {"type": "number", "minimum": -90, "maximum": 90},
      "angle_unit": {"$ref": "#/components/schemas/AngleUnit"}
    }
  },
  "TableCreated": {
    "type": "object", "additionalProperties": false, "required": ["id", "name", "ingest_token"],
    "properties": {"id": {"type": "integer"}, "name": {"type": "string"}, "ingest_token": {"type": "string"}}
  },
  "Table": {
    "type": "object", "additionalProperties": false,
    "required": ["id", "name", "latitude_deg", "angle_unit", "created_at"],
    "properties": {
      "id": {"type": "integer"}, "name": {"type": "string"}, "latitude_deg": {"type": "number"},
      "angle_unit": {"$ref": "#/components/schemas/AngleUnit"}, "created_at": {"$ref": "#/components/schemas/Num"}
    }
  },
  "TableList": {
    "type": "object", "additionalProperties": false, "required": ["tables"],
    "properties": {"tables": {"type": "array", "items": {"$ref": "#/components/schemas/Table"}}}
  },
  "TableToken": {
    "type": "object", "additionalProperties": false, "required": ["table", "token"],
    "properties": {"table": {"type": "string"}, "token": {"type": "string", "description": "The new ingest token"}}
  },
  "Plan": {
    "type": "object", "additionalProperties": false,
    "description": "A run's test plan: warm-up, fit and evaluation windows in hours from the first sample",
    "properties": {
      "warmup_h": {"oneOf": [{"type": "number", "minimum": 0}, {"const": "auto"}]},
      "warmup_max_h": {"type": "number", "exclusiveMinimum": 0, "description": "With warmup_h \"auto\" only (then required)"},
      "fit_h": {"type": "number", "minimum": 0},
      "eval_h": {"type": "number", "minimum": 0},
      "min_coverage": {"type": "number", "minimum": 0, "maximum": 1},
      "rolling": {"type": "boolean"}
    }
  },
  "Limits": {
    "type": "object", "additionalProperties": false,
    "description": "Acceptance limits (core::Limits); a missing key keeps its default",
    "properties": {
      "residual_std_inner_arcsec": {"type": "number"}, "residual_std_outer_arcsec": {"type": "number"},
      "trend_inner_abs_deg_per_h": {"type": "number"}, "trend_outer_abs_deg_per_h": {"type": "number"},
      "a0_abs_deg_per_h": {"type": "number"}, "b0_abs_deg_per_h": {"type": "number"}
    }
  },
  "RunCreate": {
    "type": "object", "required": ["gyro", "table"],
    "properties": {
      "gyro": {"type": "string", "minLength": 1, "description": "The gyro's serial number"},
      "table": {"type": "string", "description": "The servo table's name"},
      "gyro_model": {"type": "string"},
      "plan": {"$ref": "#/components/schemas/Plan"},
      "angle_unit": {"$ref": "#/components/schemas/AngleUnit"},
      "limits": {"$ref": "#/components/schemas/Limits"},
      "metadata": {"type": "object"}
    }
  },
  "RunCreated": {
    "type": "object", "additionalProperties": false, "required": ["id", "ingest_token"],
    "properties": {"id": {"type": "integer"}, "ingest_token": {"type": "string"}}
  },
  "RunStatus": {"type": "string", "enum": ["active", "finished", "aborted"]},
  "Verdict": {"type": ["string", "null"], "description": "pass, marginal, fail, insufficient_data (null before a fit)"},
  "Window": {
    "type": "object", "additionalProperties": false, "required": ["from", "to"],
    "properties": {"from": {"$ref": "#/components/schemas/Num"}, "to": {"$ref": "#/components/schemas/Num"}}
  },
  "FitSummary": {
    "type": "object", "additionalProperties": false,
    "description": "Key numbers of a stored fit",
    "required": ["id", "run_id", "method", "trigger", "window_key", "status", "current", "fit", "eval", "created_at",
                 "stale", "verdict", "residual_std_inner_arcsec", "residual_std_outer_arcsec", "omega_d_over_sidereal",
                 "alpha1_deg_per_h", "beta1_deg_per_h", "a0_deg_per_h", "b0_deg_per_h", "warnings"],
    "properties": {
      "id": {"type": "integer"}, "run_id": {"type": "integer"}, "method": {"type": "string"},
      "trigger": {"type": "string", "description": "manual, scheduled, ..."},
      "window_key": {"type": ["string", "null"], "description": "campaign, day-1, ... (null for a manual fit)"},
      "status": {"type": "string"}, "current": {"type": "boolean"},
      "fit": {"$ref": "#/components/schemas/Window"}, "eval": {"$ref": "#/components/schemas/Window"},
      "created_at": {"$ref": "#/components/schemas/Num"}, "stale": {"type": "boolean"},
      "verdict": {"$ref": "#/components/schemas/Verdict"},
      "residual_std_inner_arcsec": {"$ref": "#/components/schemas/Num"},
      "residual_std_outer_arcsec": {"$ref": "#/components/schemas/Num"},
      "omega_d_over_sidereal": {"$ref": "#/components/schemas/Num"},
      "alpha1_deg_per_h": {"$ref": "#/components/schemas/Num"}, "beta1_deg_per_h": {"$ref": "#/components/schemas/Num"},
      "a0_deg_per_h": {"$ref": "#/components/schemas/Num"}, "b0_deg_per_h": {"$ref": "#/components/schemas/Num"},
      "warnings": {"type": "integer", "minimum": 0, "description": "How many warnings the fit has"}
    }
  },
  "FitList": {
    "type": "object", "additionalProperties": false, "required": ["fits"],
    "properties": {"fits": {"type": "array", "items": {"$ref": "#/components/schemas/FitSummary"}}}
  },
  "Schedule": {
    "type": "object", "additionalProperties": false, "required": ["stage", "progress", "next_window", "windows", "early_verdict"],
    "description": "The run's campaign schedule: stage, progress and the planned windows with their results",
    "properties": {
      "stage": {"type": "string", "description": "waiting_for_data, warming_up, fitting, evaluating, complete, ..."},
      "progress": {
        "type": "object", "additionalProperties": false, "required": ["data_time_h", "plan_total_h", "fraction"],
        "properties": {"data_time_h": {"$ref": "#/components/schemas/Num"}, "plan_total_h": {"$ref": "#/components/schemas/Num"},
                       "fraction": {"$ref": "#/components/schemas/Num"}}
      },
      "next_window": {
        "oneOf": [{"type": "null"}, {
          "type": "object", "additionalProperties": false,
          "required": ["key", "completes_at_data_t", "completes_at_data_h", "eta_wall_s", "stalled_since"],
          "properties": {"key": {"type": "string"}, "completes_at_data_t": {"$ref": "#/components/schemas/Num"},
                         "completes_at_data_h": {"$ref": "#/components/schemas/Num"},
                         "eta_wall_s": {"$ref": "#/components/schemas/Num", "description": "null while the stream is stalled"},
                         "stalled_since": {"type": ["string", "null"], "format": "date-time",
                                           "description": "While the stream is stalled: since when (UTC ISO-8601); else null"}}
        }]
      },
      "windows": {"type": "array", "items": {
        "type": "object", "additionalProperties": false, "required": ["key", "fit", "eval", "complete", "result"],
        "properties": {
          "key": {"type": "string"}, "fit": {"$ref": "#/components/schemas/Window"}, "eval": {"$ref": "#/components/schemas/Window"},
          "complete": {"type": "boolean"},
          "result": {"oneOf": [{"type": "null"}, {
            "type": "object", "additionalProperties": false, "required": ["fit_id", "status", "stale"],
            "properties": {"fit_id": {"type": "integer"}, "status": {"type": "string"}, "stale": {"type": "boolean"}}}]},
          "warmup": {
            "type": "object", "additionalProperties": false, "required": ["auto", "max_h", "used_h"],
            "properties": {"auto": {"const": true}, "max_h": {"$ref": "#/components/schemas/Num"}, "used_h": {"$ref": "#/components/schemas/Num"}}
          }
        }}},
      "early_verdict": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/EarlyVerdict"}],
                        "description": "While the evaluation window streams; null otherwise"}
    }
  },
  "RunList": {
    "type": "object", "additionalProperties": false, "required": ["runs", "next_cursor"],
    "properties": {
      "runs": {"type": "array", "items": {"$ref": "#/components/schemas/Run"}},
      "next_cursor": {"type": ["integer", "null"], "description": "Pass as cursor for the next page; null on the last"}
    }
  },
  "RunFinish": {
    "type": "object", "additionalProperties": false,
    "properties": {"status": {"type": "string", "enum": ["finished", "aborted"], "default": "finished"},
                   "reason": {"type": "string", "maxLength": 500, "description": "Why (at most 500 bytes); kept in the run's lifecycle"}}
  },
  "RunFinished": {
    "type": "object", "additionalProperties": false, "required": ["id", "status", "reason"],
    "properties": {"id": {"type": "integer"}, "status": {"$ref": "#/components/schemas/RunStatus"},
                   "reason": {"type": ["string", "null"]}}
  },
  "SampleCsv": {"type": "string", "description": "CSV with a header naming t (Unix s), theta_x and theta_y (the run's angle unit); , ; or tab delimited"},
  "SampleNdjson": {"type": "string", "description": "One JSON object per line: {\"t\": Unix s, \"theta_x\": angle, \"theta_y\": angle}"},
  "IngestResult": {
    "type": "object", "additionalProperties": false, "required": ["accepted", "duplicates", "rejected", "rejected_total"],
    "description": "What a sample post stored: 200 when every line was stored or a duplicate, 400 when some were rejected (the others are stored)",
    "properties": {
      "accepted": {"type": "integer", "minimum": 0}, "duplicates": {"type": "integer", "minimum": 0},
      "rejected": {"type": "array", "maxItems": 100, "description": "The first 100 rejected lines",
        "items": {"type": "object", "additionalProperties": false, "required": ["line", "error"],
                  "properties": {"line": {"type": "integer"}, "error": {"type": "string"}}}},
      "rejected_total": {"type": "integer", "minimum": 0}
    }
  },
  "Samples": {
    "type": "object", "additionalProperties": false, "required": ["t", "theta_x", "theta_y", "source_count", "decimated"],
    "description": "Samples of a range, min/max decimated to at most max_points",
    "properties": {
      "t": {"type": "array", "items": {"type": "number"}},
      "theta_x": {"type": "array", "items": {"type": "number"}},
      "theta_y": {"type": "array", "items": {"type": "number"}},
      "source_count": {"type": "integer", "minimum": 0, "description": "Stored samples in the range"},
      "decimated": {"type": "boolean"}
    }
  },
  "SamplesCsvExport": {"type": "string", "description": "t,theta_x,theta_y header, then one row per stored sample (degrees), streamed"},
  "LiveEvents": {"type": "string", "description": "Server-Sent Events: retry, then `event: run` (data: a Run) at start and after commits, `event: samples` (id: last t, data: Samples), `: keep-alive` comments"},
  "Gaps": {
    "type": "object", "additionalProperties": false,
    "required": ["run", "first_t", "last_t", "samples", "interval_s", "threshold_s", "gaps", "truncated", "complete_through"],
    "properties": {
      "run": {"type": "integer"}, "first_t": {"$ref": "#/components/schemas/Num"}, "last_t": {"$ref": "#/components/schemas/Num"},
      "samples": {"type": "integer", "minimum": 0}, "interval_s": {"$ref": "#/components/schemas/Num"},
      "threshold_s": {"$ref": "#/components/schemas/Num"},
      "gaps": {"type": "array", "items": {
        "type": "object", "additionalProperties": false, "required": ["from", "to", "missing_s", "missing_samples_est"],
        "properties": {"from": {"$ref": "#/components/schemas/Num"}, "to": {"$ref": "#/components/schemas/Num"},
                       "missing_s": {"$ref": "#/components/schemas/Num"}, "missing_samples_est": {"type": "integer", "minimum": 0}}}},
      "truncated": {"type": "boolean"}, "complete_through": {"$ref": "#/components/schemas/Num"}
    }
  },
  "FitRequest": {
    "type": "object",
    "description": "Windows default to the run's plan; eval.from must equal fit.to",
    "properties": {
      "method": {"type": "string", "enum": ["refined", "paper"], "default": "refined"},
      "fit": {"type": "object", "properties": {"from": {"type": "number"}, "to": {"type": "number"}}},
      "eval": {"type": "object", "properties": {"from": {"type": "number"}, "to": {"type": "number"}}}
    }
  },
  "Residuals": {
    "type": "object", "additionalProperties": false, "required": ["fit_id", "t", "inner_arcsec", "outer_arcsec", "source_count"],
    "properties": {
      "fit_id": {"type": "integer"},
      "t": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}},
      "inner_arcsec": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}},
      "outer_arcsec": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}},
      "source_count": {"type": "integer", "minimum": 0}
    }
  },
  "Profile": {
    "type": "object", "additionalProperties": false, "required": ["model", "limits", "updated_at"],
    "properties": {"model": {"type": "string"}, "limits": {"$ref": "#/components/schemas/ProfileLimits"},
                   "updated_at": {"$ref": "#/components/schemas/Num"}}
  },
  "ProfileList": {
    "type": "object", "additionalProperties": false, "required": ["profiles"],
    "properties": {"profiles": {"type": "array", "items": {"$ref": "#/components/schemas/Profile"}}}
  },
  "ProfilePut": {
    "type": "object", "required": ["limits"],
    "properties": {"limits": {"$ref": "#/components/schemas/ProfileLimits"}}
  },
  "ProfileSet": {
    "type": "object", "additionalProperties": false, "required": ["model", "limits"],
    "properties": {"model": {"type": "string"}, "limits": {"$ref": "#/components/schemas/ProfileLimits"}}
  },
  "ReportCreate": {
    "type": "object",
    "properties": {
      "since": {"type": ["number", "null"], "description": "Unix s, default 0"},
      "until": {"type": ["number", "null"], "description": "Unix s, default now"},
      "timezone": {"type": ["string", "null"], "maxLength": 64, "pattern": "^[A-Za-z0-9/_+-]+$",
                   "examples": ["Europe/Berlin", "UTC"],
                   "description": "IANA zone the report's HTML prints its times in (with abbreviation and UTC offset), recorded as meta.timezone; default the service's timezone; an unknown zone is 400 invalid_argument"}
    }
  },
  "ReportKind": {"type": "string", "enum": ["nightly", "on_demand", "run"]},
  "StoredReport": {
    "type": "object", "additionalProperties": false, "required": ["id", "kind", "since", "until", "created_at", "run_id", "report"],
    "properties": {
      "id": {"type": "integer"}, "kind": {"$ref": "#/components/schemas/ReportKind"},
      "since": {"$ref": "#/components/schemas/Num"}, "until": {"$ref": "#/components/schemas/Num"},
      "created_at": {"$ref": "#/components/schemas/Num", "description": "null in the answer of the POST (set by the store)"},
      "run_id": {"type": ["integer", "null"]},
      "report": {"$ref": "#/components/schemas/Report"}
    }
  },
  "ReportList": {
    "type": "object", "additionalProperties": false, "required": ["reports"],
    "properties": {"reports": {"type": "array", "items": {
      "type": "object", "additionalProperties": false, "required": ["id", "kind", "since", "until", "created_at", "run_id", "summary"],
      "properties": {
        "id": {"type": "integer"}, "kind": {"$ref": "#/components/schemas/ReportKind"},
        "since": {"$ref": "#/components/schemas/Num"}, "until": {"$ref": "#/components/schemas/Num"},
        "created_at": {"$ref": "#/components/schemas/Num"}, "run_id": {"type": ["integer", "null"]},
        "summary": {"$ref": "#/components/schemas/ReportSummary"}
      }}}}
  },
  "Html": {"type": "string", "description": "A self-contained HTML5 page"},
  "Prometheus": {"type": "string", "description": "Prometheus text exposition format 0.0.4"}
})json";

// The routes and fields of a run's lifecycle (lifecycle.cc, runs.cc), API
// keys, the audit log and QA sign-offs (keys.cc, audit.cc), the service's
// display settings (api.cc) and the gyro models (models.cc).
const char* const kLifecycleSchemas = R"json({
  "Lifecycle": {
    "type": "object", "additionalProperties": false,
    "description": "Who finished, archived, deleted or edited the run, and when (null: never)",
    "required": ["finish_reason", "finished_by", "archived_at", "archived_by", "deleted_at", "deleted_by", "purge_after",
                 "metadata_updated_at", "metadata_updated_by", "last_ingest_at"],
    "properties": {
      "finish_reason": {"type": ["string", "null"]}, "finished_by": {"type": ["string", "null"]},
      "archived_at": {"$ref": "#/components/schemas/Num"}, "archived_by": {"type": ["string", "null"]},
      "deleted_at": {"$ref": "#/components/schemas/Num"}, "deleted_by": {"type": ["string", "null"]},
      "purge_after": {"$ref": "#/components/schemas/Num", "description": "When a deleted run's data are purged (deleted_at + deleted_retention_days)"},
      "metadata_updated_at": {"$ref": "#/components/schemas/Num"}, "metadata_updated_by": {"type": ["string", "null"]},
      "last_ingest_at": {"$ref": "#/components/schemas/Num", "description": "Wall time of the last stored sample batch"}
    }
  },
  "RunStream": {
    "type": "object", "additionalProperties": false,
    "description": "The run's sample stream: live, stalled (no sample for stall_after_s while active), idle or finished",
    "required": ["state", "last_sample_t_s", "last_sample_wall", "last_sample_wall_s", "last_sample_age_s", "rate_hz",
                 "expected_interval_s", "stall_after_s", "stalled_since", "stalled_since_s"],
    "properties": {
      "state": {"type": "string", "enum": ["live", "stalled", "idle", "finished"]},
      "last_sample_t_s": {"$ref": "#/components/schemas/Num", "description": "t of the newest sample (Unix s)"},
      "last_sample_wall": {"type": ["string", "null"], "format": "date-time", "description": "When it arrived (UTC ISO-8601)"},
      "last_sample_wall_s": {"$ref": "#/components/schemas/Num"},
      "last_sample_age_s": {"$ref": "#/components/schemas/Num"},
      "rate_hz": {"$ref": "#/components/schemas/Num"},
      "expected_interval_s": {"$ref": "#/components/schemas/Num"},
      "stall_after_s": {"$ref": "#/components/schemas/Num"},
      "stalled_since": {"type": ["string", "null"], "format": "date-time"},
      "stalled_since_s": {"$ref": "#/components/schemas/Num"}
    }
  },
  "EarlyAxis": {
    "type": "object", "additionalProperties": false,
    "required": ["std_so_far", "predicted", "pi_low", "pi_high", "p_fail", "limit", "samples", "expected_samples"],
    "properties": {
      "std_so_far": {"$ref": "#/components/schemas/Num", "description": "Residual std of the evaluation samples so far, arcsec"},
      "predicted": {"$ref": "#/components/schemas/Num", "description": "Median of the predicted final std, arcsec"},
      "pi_low": {"$ref": "#/components/schemas/Num", "description": "2.5 % quantile of the final std"},
      "pi_high": {"$ref": "#/components/schemas/Num", "description": "97.5 % quantile of the final std"},
      "p_fail": {"$ref": "#/components/schemas/Num", "description": "P(final std > limit)"},
      "limit": {"$ref": "#/components/schemas/Num", "description": "The acceptance limit, arcsec"},
      "samples": {"type": "integer", "minimum": 0}, "expected_samples": {"$ref": "#/components/schemas/Num"}
    }
  },
  "EarlyVerdict": {
    "description": "The early at-risk verdict while the evaluation window streams (core/METHOD.md): pending, unavailable (with the error) or ok",
    "oneOf": [
      {"type": "object", "additionalProperties": false, "required": ["status"], "properties": {"status": {"const": "pending"}}},
      {"type": "object", "additionalProperties": false, "required": ["status", "error"],
       "properties": {"status": {"const": "unavailable"}, "error": {"$ref": "#/components/schemas/ErrorObject"}}},
      {"type": "object", "additionalProperties": false,
       "required": ["status", "inner", "outer", "p_fail", "at_risk", "stop_recommended", "evaluated_fraction", "at",
                    "warn_probability", "stop_probability", "min_fraction", "prediction"],
       "properties": {
         "status": {"const": "ok"}, "inner": {"$ref": "#/components/schemas/EarlyAxis"}, "outer": {"$ref": "#/components/schemas/EarlyAxis"},
         "p_fail": {"$ref": "#/components/schemas/Num"}, "at_risk": {"type": "boolean"}, "stop_recommended": {"type": "boolean"},
         "evaluated_fraction": {"$ref": "#/components/schemas/Num"}, "at": {"$ref": "#/components/schemas/Num"},
         "warn_probability": {"type": "number"}, "stop_probability": {"type": "number"}, "min_fraction": {"type": "number"},
         "prediction": {"type": "string", "enum": ["exact", "model"]}}}
    ]
  },
  "ErrorObject": {
    "type": "object", "additionalProperties": false, "required": ["code", "message"],
    "properties": {"code": {"type": "string"}, "message": {"type": "string"}}
  },
  "RunPatch": {
    "type": "object", "additionalProperties": false, "required": ["metadata"],
    "properties": {"metadata": {"type": "object", "description": "Replaces the run's metadata; at most 16384 bytes as JSON"}}
  },
  "RunLifecycleChange": {
    "type": "object", "additionalProperties": false, "required": ["id", "status", "metadata", "lifecycle"],
    "properties": {"id": {"type": "integer"}, "status": {"$ref": "#/components/schemas/RunStatus"},
                   "metadata": {"type": "object"}, "lifecycle": {"$ref": "#/components/schemas/Lifecycle"}}
  },
  "NoteCreate": {
    "type": "object", "additionalProperties": false, "required": ["t_from_s", "text"],
    "properties": {
      "t_from_s": {"type": "number", "description": "Sample time the note is about (Unix s)"},
      "t_to_s": {"type": ["number", "null"], "description": "End of the range (≥ t_from_s); absent or null: an instant"},
      "text": {"type": "string", "minLength": 1, "maxLength": 2000, "description": "At most 2000 bytes; tab and newline allowed"},
      "author": {"type": "string", "minLength": 1, "maxLength": 100, "description": "At most 100 bytes; default: the caller's key name"}
    }
  },
  "Note": {
    "type": "object", "additionalProperties": false, "required": ["id", "run_id", "t_from_s", "t_to_s", "text", "author", "created_at"],
    "properties": {"id": {"type": "integer"}, "run_id": {"type": "integer"}, "t_from_s": {"$ref": "#/components/schemas/Num"},
                   "t_to_s": {"$ref": "#/components/schemas/Num"}, "text": {"type": "string"}, "author": {"type": "string"},
                   "created_at": {"$ref": "#/components/schemas/Num"}}
  },
  "NoteList": {
    "type": "object", "additionalProperties": false, "required": ["run", "notes"],
    "properties": {"run": {"type": "integer"}, "notes": {"type": "array", "items": {"$ref": "#/components/schemas/Note"}}}
  },
  "NoteDeleted": {
    "type": "object", "additionalProperties": false, "required": ["deleted"],
    "properties": {"deleted": {"$ref": "#/components/schemas/Note"}}
  },
  "Role": {"type": "string", "enum": ["viewer", "operator", "qa", "admin"]},
  "KeyCreate": {
    "type": "object", "required": ["name", "role"],
    "properties": {"name": {"type": "string", "pattern": "^[A-Za-z0-9._@-]{1,64}$", "description": "Recorded as the actor in the audit log; never reused"},
                   "role": {"$ref": "#/components/schemas/Role"}}
  },
  "ApiKey": {
    "type": "object", "additionalProperties": false,
    "required": ["id", "name", "role", "created_at", "created_by", "revoked_at", "last_used_at", "active"],
    "properties": {"id": {"type": "integer"}, "name": {"type": "string"}, "role": {"$ref": "#/components/schemas/Role"},
                   "created_at": {"$ref": "#/components/schemas/Num"}, "created_by": {"type": "string"},
                   "revoked_at": {"$ref": "#/components/schemas/Num"}, "last_used_at": {"$ref": "#/components/schemas/Num"},
                   "active": {"type": "boolean"}}
  },
  "KeyCreated": {
    "type": "object", "additionalProperties": false,
    "required": ["id", "name", "role", "created_at", "created_by", "revoked_at", "last_used_at", "active", "key"],
    "properties": {"id": {"type": "integer"}, "name": {"type": "string"}, "role": {"$ref": "#/components/schemas/Role"},
                   "created_at": {"$ref": "#/components/schemas/Num"}, "created_by": {"type": "string"},
                   "revoked_at": {"type": "null"}, "last_used_at": {"type": "null"}, "active": {"const": true},
                   "key": {"type": "string", "description": "The bearer token, shown only in this answer"}}
  },
  "KeyList": {
    "type": "object", "additionalProperties": false, "required": ["keys"],
    "properties": {"keys": {"type": "array", "items": {"$ref": "#/components/schemas/ApiKey"}}}
  },
  "AuditLog": {
    "type": "object", "additionalProperties": false, "required": ["entries", "next_after"],
    "properties": {
      "entries": {"type": "array", "items": {
        "type": "object", "additionalProperties": false,
        "required": ["seq", "at", "actor", "role", "action", "target", "before", "after", "prev_hash", "hash"],
        "properties": {"seq": {"type": "integer"}, "at": {"$ref": "#/components/schemas/Num"}, "actor": {"type": "string"},
                       "role": {"type": "string"}, "action": {"type": "string", "description": "run.finish, key.create, signoff.create, ..."},
                       "target": {"type": "string", "description": "run:ID, key:NAME, ..."},
                       "before": {"description": "The stored JSON before the change (null: none)"},
                       "after": {"description": "The stored JSON after the change (null: none)"},
                       "prev_hash": {"type": "string"}, "hash": {"type": "string", "description": "SHA-256 chaining this entry to prev_hash"}}}},
      "next_after": {"type": ["integer", "null"], "description": "Pass as after for the next page; null when this page is not full"}
    }
  },
  "SignoffCreate": {
    "type": "object", "required": ["decision", "reason"],
    "properties": {"decision": {"type": "string", "enum": ["accept", "reject"]},
                   "reason": {"type": "string", "minLength": 1, "maxLength": 4096},
                   "fit_id": {"type": ["integer", "null"], "description": "A fit of the run; default: its current campaign result"}}
  },
  "Signoff": {
    "type": "object", "additionalProperties": false, "required": ["id", "run_id", "fit_id", "decision", "reason", "actor", "role", "verdict", "at"],
    "properties": {"id": {"type": "integer"}, "run_id": {"type": "integer"}, "fit_id": {"type": "integer"},
                   "decision": {"type": "string", "enum": ["accept", "reject"]}, "reason": {"type": "string"},
                   "actor": {"type": "string"}, "role": {"type": "string"},
                   "verdict": {"type": "string", "description": "The fit's verdict when signed off (unknown if none)"},
                   "at": {"$ref": "#/components/schemas/Num"}}
  },
  "SignoffList": {
    "type": "object", "additionalProperties": false, "required": ["run_id", "current", "signoffs"],
    "properties": {"run_id": {"type": "integer"},
                   "current": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/Signoff"}], "description": "The newest"},
                   "signoffs": {"type": "array", "items": {"$ref": "#/components/schemas/Signoff"}}}
  },
  "DisplayConfig": {
    "type": "object", "additionalProperties": false, "required": ["timezone"],
    "properties": {"timezone": {"type": "string", "description": "IANA time zone the dashboard shows times in, and the default zone of new reports and the nightly report time"}}
  },
  "ModelList": {
    "type": "object", "additionalProperties": false, "required": ["models"],
    "properties": {"models": {"type": "array", "items": {
      "type": "object", "additionalProperties": false, "required": ["model", "gyros", "campaigns", "has_profile"],
      "properties": {"model": {"type": "string"}, "gyros": {"type": "integer", "minimum": 0},
                     "campaigns": {"type": "integer", "minimum": 0}, "has_profile": {"type": "boolean"}}}}}
  }
})json";

// GET /api/v1/gyros/{serial} and its history (gyros.cc, gyro_history.cc).
json GyroSchemas() {
  return json::parse(R"json({
  "Gyro": {
    "type": "object", "additionalProperties": false, "required": ["serial", "model", "runs"],
    "properties": {"serial": {"type": "string"}, "model": {"type": ["string", "null"]},
                   "runs": {"type": "array", "items": {"$ref": "#/components/schemas/GyroRun"}}}
  },
  "GyroHistory": {
    "type": "object", "additionalProperties": false,
    "required": ["serial", "model", "alpha", "campaigns", "coefficients", "skipped_runs", "profile", "alarms"],
    "description": "Per coefficient of the final fits: campaign points, run-to-run repeatability, aging trend (core/METHOD.md)",
    "properties": {
      "serial": {"type": "string"}, "model": {"type": ["string", "null"]}, "alpha": {"type": "number"},
      "aging_period_days": {"type": "number"}, "campaigns": {"type": "integer", "minimum": 0},
      "profile": {"type": ["string", "null"], "description": "The gyro model whose acceptance profile gave limits (null: the model has none)"},
      "alarms": {"type": "array", "items": {"$ref": "#/components/schemas/GyroAgingAlarm"},
                 "description": "Every aging slope and every jump between consecutive campaigns over its limit"},
      "coefficients": {"type": "object", "additionalProperties": {
        "type": "object", "additionalProperties": false, "required": ["unit", "points", "repeatability", "aging"],
        "properties": {"unit": {"type": "string"}, "points": {"type": "array", "items": {"type": "object"}},
                       "repeatability": {"type": ["object", "null"]},
                       "aging": {"oneOf": [{"$ref": "#/components/schemas/GyroAging"},
                                           {"$ref": "#/components/schemas/GyroAgingError"}]}}}},
      "skipped_runs": {"type": "array"}
    }
  },
  "GyroAgingLimits": {
    "type": "object", "additionalProperties": false, "required": ["slope_per_30d", "jump", "slope_source", "jump_source"],
    "description": "The limits the aging was judged against (the coefficient's unit; the slope per 30 days) and where each came from: the gyro model's profile (limits.aging), the query (slope_limit, jump_limit), or none",
    "properties": {"slope_per_30d": {"type": ["number", "null"]}, "jump": {"type": ["number", "null"]},
                   "slope_source": {"type": "string", "enum": ["profile", "query", "none"]},
                   "jump_source": {"type": "string", "enum": ["profile", "query", "none"]}}
  },
  "GyroAging": {
    "type": "object", "additionalProperties": false,
    "required": ["campaigns", "t_ref", "at_ref", "slope_per_30d", "slope_per_30d_se", "slope_ci_low", "slope_ci_high", "t", "df",
                 "p", "tau2_residual", "max_abs_jump", "max_jump", "limits", "slope_exceeds", "jump_exceeds", "jumps_over_limit"],
    "description": "The weighted aging trend (core/METHOD.md §8.4) and its alarms",
    "properties": {
      "campaigns": {"type": "integer", "minimum": 3}, "t_ref": {"$ref": "#/components/schemas/Num"},
      "at_ref": {"$ref": "#/components/schemas/Num"}, "slope_per_30d": {"$ref": "#/components/schemas/Num"},
      "slope_per_30d_se": {"$ref": "#/components/schemas/Num"}, "slope_ci_low": {"$ref": "#/components/schemas/Num"},
      "slope_ci_high": {"$ref": "#/components/schemas/Num"}, "t": {"$ref": "#/components/schemas/Num"},
      "df": {"type": "number"}, "p": {"$ref": "#/components/schemas/Num"}, "tau2_residual": {"$ref": "#/components/schemas/Num"},
      "max_abs_jump": {"$ref": "#/components/schemas/Num"},
      "max_jump": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/GyroRunPair"}]},
      "limits": {"$ref": "#/components/schemas/GyroAgingLimits"},
      "slope_exceeds": {"type": "boolean"}, "jump_exceeds": {"type": "boolean"},
      "jumps_over_limit": {"type": "array", "items": {"$ref": "#/components/schemas/GyroRunPair"}}
    }
  },
  "GyroAgingError": {
    "type": "object", "additionalProperties": false, "required": ["error", "limits"],
    "description": "No trend (too few campaigns, all at one time); the limits that would apply",
    "properties": {"error": {"$ref": "#/components/schemas/ErrorObject"}, "limits": {"$ref": "#/components/schemas/GyroAgingLimits"}}
  },
  "GyroRunPair": {
    "type": "object", "additionalProperties": false, "required": ["from_run", "to_run"],
    "properties": {"from_run": {"type": "integer"}, "to_run": {"type": "integer"}}
  },
  "GyroAgingAlarm": {
    "type": "object", "additionalProperties": false,
    "required": ["coefficient", "kind", "value", "limit", "limit_source", "from_run", "to_run"],
    "description": "slope: the aging slope (per 30 days) over its limit; jump: the change between two consecutive campaigns (later minus earlier) over its limit in absolute value",
    "properties": {"coefficient": {"type": "string"}, "kind": {"type": "string", "enum": ["slope", "jump"]},
                   "value": {"$ref": "#/components/schemas/Num"}, "limit": {"$ref": "#/components/schemas/Num"},
                   "limit_source": {"type": "string", "enum": ["profile", "query"]},
                   "from_run": {"type": ["integer", "null"]}, "to_run": {"type": ["integer", "null"]}}
  }
})json");
}

// A run as the API shows it (runs.cc RunToJson).
const char* const kRunSchema = R"json({
  "type": "object", "additionalProperties": false,
  "required": ["id", "gyro", "table", "plan", "limits", "metadata", "angle_unit", "status", "stage", "schedule",
               "created_at", "finished_at", "samples", "first_t", "last_t", "coverage", "latest_fit", "verdict",
               "lifecycle", "stream", "signoff"],
  "properties": {
    "id": {"type": "integer"},
    "gyro": {"type": "object", "additionalProperties": false, "required": ["serial", "model"],
             "properties": {"serial": {"type": "string"}, "model": {"type": ["string", "null"]}}},
    "table": {"type": "object", "additionalProperties": false, "required": ["id", "name", "latitude_deg"],
              "properties": {"id": {"type": "integer"}, "name": {"type": "string"}, "latitude_deg": {"type": "number"}}},
    "plan": {"$ref": "#/components/schemas/Plan"},
    "limits": {"$ref": "#/components/schemas/Limits"},
    "metadata": {"type": "object", "description": "Free-form; replaced by PATCH /api/v1/runs/{id}"},
    "angle_unit": {"$ref": "#/components/schemas/AngleUnit"},
    "status": {"$ref": "#/components/schemas/RunStatus"},
    "stage": {"type": "string"},
    "schedule": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/Schedule"}]},
    "created_at": {"$ref": "#/components/schemas/Num"},
    "finished_at": {"$ref": "#/components/schemas/Num"},
    "samples": {"type": "integer", "minimum": 0},
    "first_t": {"$ref": "#/components/schemas/Num"},
    "last_t": {"$ref": "#/components/schemas/Num"},
    "coverage": {"$ref": "#/components/schemas/Num"},
    "latest_fit": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/FitSummary"}]},
    "verdict": {"$ref": "#/components/schemas/Verdict"},
    "lifecycle": {"$ref": "#/components/schemas/Lifecycle"},
    "stream": {"$ref": "#/components/schemas/RunStream"},
    "signoff": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/Signoff"}], "description": "The current QA sign-off (null: none)"}
  }
})json";

// GET /api/v1/compare (compare.cc, api/compare.h).
json CompareSchemas() {
  json s = json::parse(R"json({
  "CompareValue": {
    "type": "object", "additionalProperties": false, "required": ["value", "se"],
    "properties": {"value": {"$ref": "#/components/schemas/Num"}, "se": {"$ref": "#/components/schemas/Num"}}
  },
  "CompareAngles": {
    "type": "object", "additionalProperties": false,
    "description": "The run's angles over its whole span, min/max decimated; t_h in hours since the run's first sample (t0)",
    "required": ["t_h", "theta_x", "theta_y", "source_count", "decimated"],
    "properties": {
      "t_h": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}},
      "theta_x": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}, "description": "degrees"},
      "theta_y": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}, "description": "degrees"},
      "source_count": {"type": "integer", "minimum": 0}, "decimated": {"type": "boolean"}
    }
  },
  "CompareResiduals": {
    "type": "object", "additionalProperties": false,
    "description": "The decisive fit's evaluation-window (day-3) residuals the verdict judged, min/max decimated; t_h in hours since the run's first sample",
    "required": ["t_h", "inner_arcsec", "outer_arcsec", "source_count", "decimated"],
    "properties": {
      "t_h": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}},
      "inner_arcsec": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}},
      "outer_arcsec": {"type": "array", "items": {"$ref": "#/components/schemas/Num"}},
      "source_count": {"type": "integer", "minimum": 0}, "decimated": {"type": "boolean"}
    }
  },
  "CompareAllanCurve": {
    "type": "object", "additionalProperties": false, "required": ["confidence", "points"],
    "description": "Overlapping Allan deviation of the random drift (core/METHOD.md §7), its interval at confidence",
    "properties": {
      "confidence": {"$ref": "#/components/schemas/Num"},
      "points": {"type": "array", "items": {
        "type": "object", "additionalProperties": false, "required": ["tau_s", "adev_deg_per_h", "ci_low", "ci_high"],
        "properties": {"tau_s": {"$ref": "#/components/schemas/Num"}, "adev_deg_per_h": {"$ref": "#/components/schemas/Num"},
                       "ci_low": {"$ref": "#/components/schemas/Num"}, "ci_high": {"$ref": "#/components/schemas/Num"}}}}
    }
  },
  "CompareFit": {
    "type": "object", "additionalProperties": false,
    "description": "The member's decisive fit: the run's current ok campaign result (source campaign), else its newest ok manual fit (source manual)",
    "required": ["id", "source", "method", "trigger", "window_key", "fit", "eval", "created_at", "verdict", "residuals_from"],
    "properties": {
      "id": {"type": "integer"}, "source": {"type": "string", "enum": ["campaign", "manual"]},
      "method": {"type": "string"}, "trigger": {"type": "string"}, "window_key": {"type": ["string", "null"]},
      "fit": {"$ref": "#/components/schemas/Window"}, "eval": {"$ref": "#/components/schemas/Window"},
      "created_at": {"$ref": "#/components/schemas/Num"}, "verdict": {"$ref": "#/components/schemas/Verdict"},
      "residuals_from": {"type": ["string", "null"], "enum": ["exact", "model", null], "description": "Whose residuals the verdict judged (and the residual stds and series here are)"}
    }
  },
  "CompareMember": {
    "type": "object", "additionalProperties": false,
    "required": ["run_id", "selected_by", "gyro", "table", "status", "verdict", "t0", "last_t", "samples", "fit", "fit_reason",
                 "coefficients", "angles", "residuals", "allan"],
    "properties": {
      "run_id": {"type": "integer"},
      "selected_by": {"type": "string", "enum": ["run", "gyro"], "description": "Named in runs=, or the latest run with a fit of a gyro of gyros="},
      "gyro": {"type": "object", "additionalProperties": false, "required": ["serial", "model"],
               "properties": {"serial": {"type": "string"}, "model": {"type": ["string", "null"]}}},
      "table": {"type": "string"},
      "status": {"$ref": "#/components/schemas/RunStatus"},
      "verdict": {"$ref": "#/components/schemas/Verdict"},
      "t0": {"$ref": "#/components/schemas/Num", "description": "The run's first sample (Unix s): t_h = 0"},
      "last_t": {"$ref": "#/components/schemas/Num"},
      "samples": {"type": "integer", "minimum": 0},
      "fit": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/CompareFit"}]},
      "fit_reason": {"type": ["string", "null"], "description": "Why the run has no decisive fit (null when it has one)"},
      "coefficients": {"$ref": "#/components/schemas/CompareCoefficients"},
      "angles": {"$ref": "#/components/schemas/CompareAngles"},
      "residuals": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/CompareResiduals"}]},
      "allan": {"oneOf": [{"type": "null"}, {
        "type": "object", "additionalProperties": false, "required": ["inner", "outer"],
        "properties": {"inner": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/CompareAllanCurve"}]},
                       "outer": {"oneOf": [{"type": "null"}, {"$ref": "#/components/schemas/CompareAllanCurve"}]}}}]}
    }
  },
  "CompareCell": {
    "type": "object", "additionalProperties": false, "required": ["run_id", "value", "se", "delta", "delta_se", "z", "p"],
    "description": "One member's value and SE; delta = value - the reference's, delta_se = sqrt(se_ref^2 + se^2), z = delta / delta_se, p its two-sided normal p-value (core/METHOD.md §11); null for the reference and where a value or SE is missing",
    "properties": {
      "run_id": {"type": "integer"}, "value": {"$ref": "#/components/schemas/Num"}, "se": {"$ref": "#/components/schemas/Num"},
      "delta": {"$ref": "#/components/schemas/Num"}, "delta_se": {"$ref": "#/components/schemas/Num"},
      "z": {"$ref": "#/components/schemas/Num"}, "p": {"$ref": "#/components/schemas/Num"}
    }
  },
  "Compare": {
    "type": "object", "additionalProperties": false, "required": ["reference_run_id", "max_points", "members", "table"],
    "properties": {
      "reference_run_id": {"type": "integer", "description": "The first member's run: the deltas are against it"},
      "max_points": {"type": "integer", "minimum": 2, "description": "Points per series at most"},
      "members": {"type": "array", "minItems": 2, "maxItems": 8, "items": {"$ref": "#/components/schemas/CompareMember"}},
      "table": {"type": "array", "items": {
        "type": "object", "additionalProperties": false, "required": ["key", "unit", "members"],
        "properties": {"key": {"type": "string"}, "unit": {"type": "string"},
                       "members": {"type": "array", "items": {"$ref": "#/components/schemas/CompareCell"}}}}}
    }
  }
})json");
  json coefficients = {{"type", "object"},
                       {"additionalProperties", false},
                       {"required", CompareCoefficientKeys()},
                       {"properties", json::object()}};
  for (const std::string& key : CompareCoefficientKeys())
    coefficients["properties"][key] = Ref("CompareValue");
  s["CompareCoefficients"] = std::move(coefficients);
  s["Compare"]["properties"]["table"]["items"]["properties"]["key"]["enum"] =
      CompareCoefficientKeys();
  return s;
}

json Schemas() {
  json s = json::parse(kSchemas);
  for (const json& more : {FitSchemas(), ReportSchemas(), GyroSchemas(),
                           json::parse(kLifecycleSchemas), CompareSchemas()}) {
    for (const auto& [name, schema] : more.items()) s[name] = schema;
  }
  // Run: RunToJson (runs.cc); GyroRun: a run of GET /gyros/{serial} with
  // its fits.
  // ProfileLimits: Limits and the aging alarm limits of the gyro history
  // (reports/aging_limits.h), one object per coefficient key.
  json aging = {{"type", "object"},
                {"additionalProperties", false},
                {"description",
                 "Aging alarm limits of the gyro history, by coefficient: max_slope_per_30d in "
                 "the coefficient's unit per 30 days, max_jump in its unit (between consecutive "
                 "campaigns)"},
                {"properties", json::object()}};
  for (const HistoryCoefficient& c : HistoryCoefficients()) {
    aging["properties"][c.key] = {{"type", "object"},
                                  {"additionalProperties", false},
                                  {"properties",
                                   {{"max_slope_per_30d", {{"type", "number"}, {"minimum", 0}}},
                                    {"max_jump", {{"type", "number"}, {"minimum", 0}}}}}};
  }
  json profile_limits = s["Limits"];
  profile_limits["description"] =
      "Acceptance limits (core::Limits; a missing key keeps its default) and the gyro "
      "history's aging alarm limits";
  profile_limits["properties"]["aging"] = std::move(aging);
  s["ProfileLimits"] = std::move(profile_limits);
  s["Run"] = json::parse(kRunSchema);
  json gyro_run = s["Run"];
  gyro_run["properties"]["fits"] = {{"type", "array"}, {"items", Ref("FitSummary")}};
  gyro_run["required"].push_back("fits");
  s["GyroRun"] = gyro_run;
  return s;
}

// The document's fixed parts: info, tags, schemas.
json DocumentBase() {
  const auto tag = [](const char* name, const char* description) {
    return json{{"name", name}, {"description", description}};
  };
  return {
      {"info",
       {{"summary", "Servo-table drift tests of gyros: ingest, fits, acceptance reports"},
        {"description",
         "The servodrift service: servo tables and runs, sample ingest (HTTP here, TCP on the "
         "ingest port), the drift-model fits of each campaign, acceptance profiles, gyro "
         "histories and acceptance reports. Time is Unix seconds (UTC), angles degrees, "
         "residuals arcseconds, rates deg/h. Every error is {\"error\": {\"code\", "
         "\"message\"}} with a fixed status per code. Read routes need the read token when "
         "one is configured; writes need the admin token; a run's samples also accept its "
         "ingest token."},
        {"license", {{"name", "Proprietary"}, {"identifier", "LicenseRef-servodrift"}}},
        {"contact",
         {{"name", "servodrift maintainers"}, {"url", "https://example.invalid/servodrift"}}}}},
      {"tags", json::array({tag("service", "Health, readiness, metrics and this document"),
                            tag("tables", "Servo tables and their ingest tokens"),
                            tag("runs", "Test runs: one gyro on one table, its samples and gaps"),
                            tag("fits", "Drift-model fits of a run's windows"),
                            tag("profiles", "Acceptance limits per gyro model"),
                            tag("gyros", "A gyro's runs and history over campaigns"),
                            tag("compare", "Runs or gyros side by side, with coefficient deltas"),
                            tag("reports", "Acceptance reports"),
                            tag("models", "Gyro models and their fleet control charts"),
                            tag("keys", "Named API keys and their roles"),
                            tag("audit", "The audit log and QA sign-offs")})},
      {"components", {{"schemas", Schemas()}}},
      // The default of an operation that states none (the operator and qa
      // routes): a bearer token, a named API key of the role x-auth names.
      {"security", json::array({{{"bearer", json::array()}}})},
  };
}

ParamDoc PathParam(std::string name, json schema, std::string description) {
  return ParamDoc{std::move(name), "path", std::move(schema), std::move(description), true};
}

ParamDoc QueryParam(std::string name, json schema, std::string description) {
  return ParamDoc{std::move(name), "query", std::move(schema), std::move(description), false};
}

ResponseDoc Answer(int status, std::string description, std::string media_type, json schema) {
  return ResponseDoc{
      status, std::move(description), {ContentDoc{std::move(media_type), std::move(schema)}}};
}

ResponseDoc JsonAnswer(int status, std::string description, const std::string& schema) {
  return Answer(status, std::move(description), "application/json", Ref(schema));
}

std::vector<ContentDoc> JsonBody(const std::string& schema) {
  return {ContentDoc{"application/json", Ref(schema)}};
}

// Errors shared by many routes.
std::vector<ErrorCode> Codes(std::initializer_list<std::vector<ErrorCode>> lists) {
  std::vector<ErrorCode> out;
  for (const auto& l : lists) out.insert(out.end(), l.begin(), l.end());
  return out;
}
const std::vector<ErrorCode> kRead = {ErrorCode::kStorageUnavailable};
const std::vector<ErrorCode> kWrite = {ErrorCode::kStorageUnavailable, ErrorCode::kQueueFull};
const std::vector<ErrorCode> kJsonBody = {ErrorCode::kBadJson, ErrorCode::kInvalidArgument};
// The Idempotency-Key wrapper of the creating POSTs (idempotency.cc): a bad
// key (400), the key reused with another body (422), the first request
// still in progress (409).
const std::vector<ErrorCode> kIdempotent = {ErrorCode::kBadParam, ErrorCode::kIdempotencyConflict,
                                            ErrorCode::kAlreadyExists};
const char* const kIdempotencyText =
    "With an Idempotency-Key header (1..255 printable ASCII characters without spaces, e.g. a "
    "UUID), a retry with the same key and body within 24 h gets the first answer again "
    "(header Idempotent-Replayed: true) instead of doing the work twice; the same key with "
    "another body is refused (422 idempotency_conflict), and while the first request is in "
    "progress a retry gets 409 already_exists with Retry-After.";
const std::vector<ErrorCode> kFitData = {ErrorCode::kEmptyInput,     ErrorCode::kEmptyWindow,
                                         ErrorCode::kWindowTooShort, ErrorCode::kWindowTooSparse,
                                         ErrorCode::kNoConvergence,  ErrorCode::kNonFinite,
                                         ErrorCode::kUnsorted,       ErrorCode::kCorruptLimits};

}  // namespace

void Api::Impl::DescribeRoutes() {
  router.DescribeDocument(DocumentBase());
  const json id_schema = {{"type", "integer"}, {"minimum", 1}};
  const ParamDoc run_id = PathParam("id", id_schema, "The run's id");
  const ParamDoc fit_id = PathParam("fid", id_schema, "The fit's id");
  const ParamDoc serial = PathParam("serial", {{"type", "string"}, {"minLength", 1}},
                                    "The gyro's serial number (a '/' written %2F)");
  const ParamDoc max_points =
      QueryParam("max_points", {{"type", "integer"}, {"minimum", 2}},
                 "At most this many points (min/max decimated); capped by the service's "
                 "max_max_points");
  const auto describe = [this](const char* method, const char* pattern, RouteDoc doc) {
    router.Describe(method, pattern, std::move(doc));
  };
  const auto not_found = [](std::vector<ErrorCode> more) {
    more.push_back(ErrorCode::kNotFound);
    return more;
  };

  describe("GET", "/healthz",
           {.tag = "service", .responses = {JsonAnswer(200, "The process is up", "Health")}});
  describe("GET", "/readyz",
           {.tag = "service",
            .responses = {JsonAnswer(200, "Database open, migrations applied", "Ready")},
            .errors = {ErrorCode::kNotReady}});
  describe("GET", "/metrics",
           {.tag = "service",
            .responses = {Answer(200, "Prometheus text", "text/plain", Ref("Prometheus"))}});
  describe("GET", "/api/v1/openapi.json",
           {.tag = "service", .responses = {JsonAnswer(200, "This document", "OpenApiDocument")}});

  describe("POST", "/api/v1/tables",
           {.tag = "tables",
            .description = kIdempotencyText,
            .request = JsonBody("TableCreate"),
            .responses = {JsonAnswer(201, "Created, with its ingest token", "TableCreated")},
            .errors = Codes({kJsonBody, kWrite, kIdempotent, {ErrorCode::kAlreadyExists}})});
  describe("GET", "/api/v1/tables",
           {.tag = "tables",
            .responses = {JsonAnswer(200, "The tables", "TableList")},
            .errors = kRead});
  describe(
      "POST", "/api/v1/tables/{name}/token",
      {.tag = "tables",
       .params = {PathParam("name", {{"type", "string"}, {"minLength", 1}}, "The table's name")},
       .responses = {JsonAnswer(200, "The new token", "TableToken")},
       .errors = not_found(kWrite)});

  describe("POST", "/api/v1/runs",
           {.tag = "runs",
            .description = kIdempotencyText,
            .request = JsonBody("RunCreate"),
            .responses = {JsonAnswer(201, "Created, with its ingest token", "RunCreated")},
            .errors = not_found(Codes({kJsonBody, kWrite, kIdempotent}))});
  describe(
      "GET", "/api/v1/runs",
      {.tag = "runs",
       .params =
           {QueryParam("gyro", {{"type", "string"}}, "Only this gyro's runs (serial)"),
            QueryParam("table", {{"type", "string"}}, "Only this table's runs (name)"),
            QueryParam("status", Ref("RunStatus"), "Only runs of this status"),
            QueryParam("verdict",
                       {{"type", "string"},
                        {"examples", {"pass", "marginal", "fail", "insufficient_data"}}},
                       "Only runs whose latest fit has this verdict (any case)"),
            QueryParam("stage", {{"type", "string"}, {"examples", {"evaluating", "complete"}}},
                       "Only runs in this campaign stage (any case; filtered per page, so a "
                       "page may hold fewer than limit runs)"),
            QueryParam("q", {{"type", "string"}, {"maxLength", 128}},
                       "A substring of the serial, gyro model or table name"),
            QueryParam("since",
                       {{"type", "string"}, {"examples", {"1767225600", "2026-01-01T00:00:00Z"}}},
                       "Created at or after (Unix seconds or ISO-8601)"),
            QueryParam("until",
                       {{"type", "string"}, {"examples", {"1767225600", "2026-01-01T00:00:00Z"}}},
                       "Created before (Unix seconds or ISO-8601)"),
            QueryParam(
                "include",
                {{"type", "string"}, {"pattern", "^(archived|deleted)?(,(archived|deleted)?)*$"}},
                "Also list archived and/or deleted runs: archived, deleted or "
                "archived,deleted"),
            QueryParam("limit", {{"type", "integer"}, {"minimum", 1}, {"maximum", 1000}},
                       "Page size (clamped to 1..1000)"),
            QueryParam("cursor", {{"type", "integer"}}, "next_cursor of the previous page")},
       .responses = {JsonAnswer(200, "A page of runs, newest first", "RunList")},
       .errors = Codes({kRead, {ErrorCode::kBadParam}})});
  describe("GET", "/api/v1/runs/{id}",
           {.tag = "runs",
            .params = {run_id},
            .responses = {JsonAnswer(200, "The run", "Run")},
            .errors = not_found(kRead)});
  describe(
      "GET", "/api/v1/runs/{id}/live",
      {.tag = "runs",
       .description = "Events: `retry: 2000`; `event: run` with a Run as data, at start and "
                      "after commits (at most 1/s); `event: samples` with id = the last t "
                      "sent and a Samples object as data; `: keep-alive` comments. Resumes "
                      "after the Last-Event-ID header when an EventSource reconnects.",
       .params = {run_id,
                  QueryParam("after", {{"type", "number"}},
                             "Send samples with t > after (Unix s); default: from now"),
                  max_points},
       .responses = {Answer(200, "The event stream", "text/event-stream", Ref("LiveEvents"))},
       .errors = not_found(Codes({kRead, {ErrorCode::kBadParam, ErrorCode::kTooManyStreams}}))});
  describe("POST", "/api/v1/runs/{id}/finish",
           {.tag = "runs",
            .params = {run_id},
            .request = JsonBody("RunFinish"),
            .request_required = false,
            .responses = {JsonAnswer(200, "The run's new status", "RunFinished")},
            .errors = not_found(Codes({kJsonBody, kWrite, {ErrorCode::kRunNotActive}}))});
  const auto lifecycle = [&](const char* description, std::vector<ErrorCode> errors) {
    return RouteDoc{.tag = "runs",
                    .description = description,
                    .params = {run_id},
                    .responses = {JsonAnswer(200, "The run's status, metadata and lifecycle",
                                             "RunLifecycleChange")},
                    .errors = not_found(Codes({kWrite, std::move(errors)}))};
  };
  describe("PATCH", "/api/v1/runs/{id}",
           {.tag = "runs",
            .params = {run_id},
            .request = JsonBody("RunPatch"),
            .responses = {JsonAnswer(200, "The run's status, metadata and lifecycle",
                                     "RunLifecycleChange")},
            .errors = not_found(Codes({kJsonBody, kWrite, {ErrorCode::kRunDeleted}}))});
  describe("POST", "/api/v1/runs/{id}/archive",
           lifecycle("Archiving an archived run changes nothing.",
                     {ErrorCode::kRunActive, ErrorCode::kRunDeleted}));
  describe("DELETE", "/api/v1/runs/{id}",
           lifecycle("A soft delete: the run is hidden (listed with include=deleted) until "
                     "restored or purged; lifecycle.purge_after says when.",
                     {ErrorCode::kRunActive}));
  describe("POST", "/api/v1/runs/{id}/restore",
           lifecycle("Clears the archived and deleted marks.", {}));
  describe("POST", "/api/v1/runs/{id}/notes",
           {.tag = "runs",
            .params = {run_id},
            .request = JsonBody("NoteCreate"),
            .responses = {JsonAnswer(201, "The stored note", "Note")},
            .errors = not_found(Codes({kJsonBody, kWrite, {ErrorCode::kRunDeleted}}))});
  describe("GET", "/api/v1/runs/{id}/notes",
           {.tag = "runs",
            .params = {run_id},
            .responses = {JsonAnswer(200, "The run's notes by t_from_s", "NoteList")},
            .errors = not_found(kRead)});
  describe("DELETE", "/api/v1/notes/{nid}",
           {.tag = "runs",
            .params = {PathParam("nid", id_schema, "The note's id")},
            .responses = {JsonAnswer(200, "The deleted note", "NoteDeleted")},
            .errors = not_found(kWrite)});
  describe(
      "POST", "/api/v1/runs/{id}/samples",
      {.tag = "runs",
       .description = "Lines that do not parse, and samples that conflict with stored "
                      "ones, are rejected with their line number (400 with the same "
                      "body); the other lines are stored.",
       .params = {run_id},
       .request = {ContentDoc{"text/csv", Ref("SampleCsv")},
                   ContentDoc{"application/x-ndjson", Ref("SampleNdjson")}},
       .responses = {JsonAnswer(200, "Every line stored or a duplicate", "IngestResult"),
                     JsonAnswer(400, "Some lines rejected (the others stored)", "IngestResult")},
       .errors = not_found(
           Codes({kWrite, {ErrorCode::kRunNotActive, ErrorCode::kUnsupportedMediaType}}))});
  describe(
      "GET", "/api/v1/runs/{id}/samples",
      {.tag = "runs",
       .params = {run_id, QueryParam("from", {{"type", "number"}}, "Range start, Unix s"),
                  QueryParam("to", {{"type", "number"}}, "Range end, Unix s"), max_points,
                  QueryParam("format",
                             {{"type", "string"}, {"enum", {"json", "csv"}}, {"default", "json"}},
                             "json: decimated; csv: every sample of the range, streamed")},
       .responses = {ResponseDoc{200,
                                 "Decimated samples (format=json) or the full-resolution CSV "
                                 "(format=csv)",
                                 {ContentDoc{"application/json", Ref("Samples")},
                                  ContentDoc{"text/csv", Ref("SamplesCsvExport")}}}},
       .errors = not_found(Codes({kRead, {ErrorCode::kBadParam}}))});
  describe(
      "GET", "/api/v1/runs/{id}/gaps",
      {.tag = "runs",
       .params = {run_id,
                  QueryParam(
                      "max_gaps",
                      {{"type", "integer"}, {"minimum", 0}, {"maximum", 100000}, {"default", 1000}},
                      "At most this many gaps")},
       .responses = {JsonAnswer(200, "The run's holes", "Gaps")},
       .errors = not_found(Codes({kRead, {ErrorCode::kBadParam}}))});

  describe("POST", "/api/v1/runs/{id}/fits",
           {.tag = "fits",
            .description = kIdempotencyText,
            .params = {run_id},
            .request = JsonBody("FitRequest"),
            .request_required = false,
            .responses = {JsonAnswer(201, "The stored fit (the fit JSON contract)", "Fit")},
            .errors = not_found(Codes({kFitData,
                                       kWrite,
                                       kIdempotent,
                                       {ErrorCode::kBadJson, ErrorCode::kBadMethod,
                                        ErrorCode::kBadWindow, ErrorCode::kBusy}}))});
  describe("GET", "/api/v1/runs/{id}/fits",
           {.tag = "fits",
            .params = {run_id},
            .responses = {JsonAnswer(200, "The run's fits", "FitList")},
            .errors = not_found(kRead)});
  describe("GET", "/api/v1/fits/{fid}",
           {.tag = "fits",
            .params = {fit_id},
            .responses = {JsonAnswer(200, "The fit JSON contract, with its storage fields", "Fit")},
            .errors = not_found(kRead)});
  describe("GET", "/api/v1/fits/{fid}/residuals",
           {.tag = "fits",
            .params = {fit_id, max_points},
            .responses = {JsonAnswer(200, "Day-3 residuals, decimated", "Residuals")},
            .errors = not_found(Codes({kRead, {ErrorCode::kBadParam}}))});
  describe("GET", "/api/v1/fits/{fid}/series",
           {.tag = "fits",
            .params = {fit_id, max_points},
            .responses = {JsonAnswer(200, "The figure series", "FitSeries")},
            .errors = not_found(Codes({kRead, {ErrorCode::kBadParam}}))});

  describe("GET", "/api/v1/profiles",
           {.tag = "profiles",
            .responses = {JsonAnswer(200, "Every profile", "ProfileList")},
            .errors = kRead});
  describe(
      "PUT", "/api/v1/profiles/{model}",
      {.tag = "profiles",
       .params = {PathParam("model", {{"type", "string"}, {"minLength", 1}}, "The gyro model")},
       .request = JsonBody("ProfilePut"),
       .responses = {JsonAnswer(200, "The stored limits", "ProfileSet")},
       .errors = Codes({kJsonBody, kWrite})});

  describe("GET", "/api/v1/gyros/{serial}",
           {.tag = "gyros",
            .params = {serial},
            .responses = {JsonAnswer(200, "The gyro and its runs with their fits", "Gyro")},
            .errors = not_found(kRead)});
  describe(
      "GET", "/api/v1/gyros/{serial}/history",
      {.tag = "gyros",
       .description = "Aging alarms: the limits of the gyro model's acceptance profile "
                      "(limits.aging), each replaced by slope_limit / jump_limit where "
                      "given; every aging object's limits say the source of each.",
       .params = {serial,
                  QueryParam("alpha",
                             {{"type", "number"},
                              {"exclusiveMinimum", 0},
                              {"exclusiveMaximum", 1},
                              {"default", 0.05}},
                             "Level of the tests; intervals at 1 - alpha"),
                  QueryParam(
                      "slope_limit",
                      {{"type", "string"}, {"pattern", "^[a-z0-9_]+:[^,]+(,[a-z0-9_]+:[^,]+)*$"}},
                      "Aging alarm per 30 days, KEY:VALUE[,KEY:VALUE...] in the "
                      "coefficient's unit; replaces the profile's max_slope_per_30d "
                      "for each KEY given"),
                  QueryParam(
                      "jump_limit",
                      {{"type", "string"}, {"pattern", "^[a-z0-9_]+:[^,]+(,[a-z0-9_]+:[^,]+)*$"}},
                      "Run-to-run jump alarm, KEY:VALUE[,KEY:VALUE...]; replaces "
                      "the profile's max_jump for each KEY given")},
       .responses = {JsonAnswer(200, "Per coefficient: campaign points, repeatability, aging",
                                "GyroHistory")},
       .errors = not_found(Codes({kRead, {ErrorCode::kBadParam, ErrorCode::kCorruptLimits}}))});

  describe(
      "GET", "/api/v1/compare",
      {.tag = "compare",
       .description =
           "2 to 8 members in all: the runs= ids in their order, then the gyros= serials in "
           "theirs (a gyro is its newest run, archived included, deleted not, that has a "
           "decisive fit); the first member is the reference of the deltas. A member's "
           "decisive fit is its run's current, not stale, ok result of the campaign window, "
           "else its newest ok manual fit; a run without one is shown with fit null, its "
           "fit_reason and its angles. Times are hours since each run's first sample "
           "(t_h; t0 the first sample's Unix time), so runs of different dates overlay. The "
           "residual stds are those the verdict judged (fit.residuals_from), their SE the "
           "half-width of their 95 % interval / 1.96. Deltas, their combined SE and z: "
           "core/METHOD.md §11.",
       .params = {QueryParam("runs",
                             {{"type", "string"}, {"pattern", "^[1-9][0-9]*(,[1-9][0-9]*)*$"}},
                             "Run ids, comma-separated (each at most once)"),
                  QueryParam("gyros", {{"type", "string"}, {"minLength", 1}},
                             "Gyro serials, comma-separated (a serial holding a comma is named "
                             "by a run id instead)"),
                  QueryParam("max_points", {{"type", "integer"}, {"minimum", 2}, {"default", 2000}},
                             std::string("Points per series at most (angles, residuals; min/max "
                                         "decimated), capped at ") +
                                 std::to_string(kCompareMaxPoints))},
       .responses = {JsonAnswer(200, "The members and the coefficient table", "Compare")},
       .errors = not_found(Codes({kRead, {ErrorCode::kBadParam}}))});

  describe(
      "POST", "/api/v1/reports",
      {.tag = "reports",
       .description = kIdempotencyText,
       .request = JsonBody("ReportCreate"),
       .request_required = false,
       .responses = {JsonAnswer(201, "The stored report", "StoredReport")},
       .errors = Codes({kWrite,
                        kIdempotent,
                        {ErrorCode::kBadJson, ErrorCode::kBadParam, ErrorCode::kInvalidArgument,
                         ErrorCode::kBusy, ErrorCode::kEmptyPeriod}})});
  describe("GET", "/api/v1/reports",
           {.tag = "reports",
            .params = {QueryParam(
                "limit", {{"type", "integer"}, {"minimum", 1}, {"maximum", 1000}, {"default", 50}},
                "At most this many reports")},
            .responses = {JsonAnswer(200, "Stored reports, newest first", "ReportList")},
            .errors = Codes({kRead, {ErrorCode::kBadParam}})});
  const ParamDoc report_id = PathParam("id", id_schema, "The report's id");
  describe("GET", "/api/v1/reports/{id}",
           {.tag = "reports",
            .params = {report_id},
            .responses = {JsonAnswer(200, "The stored report", "StoredReport")},
            .errors = not_found(kRead)});
  router.DescribeAlias(
      "GET", "/api/v1/reports/{id}.html", "/api/v1/reports/{id}",
      {.tag = "reports",
       .description = "The route GET /api/v1/reports/{id} with the id written {id}.html.",
       .params = {report_id},
       .responses = {Answer(200, "The report's page", "text/html", Ref("Html"))},
       .errors = not_found(kRead)});
  describe("GET", "/api/v1/runs/{id}/report",
           {.tag = "reports",
            .params = {run_id},
            .responses = {JsonAnswer(200, "The report of the run's campaign", "Report")},
            .errors = not_found(Codes({kRead, {ErrorCode::kBusy}}))});
  describe("GET", "/api/v1/runs/{id}/report.html",
           {.tag = "reports",
            .params = {run_id},
            .responses = {Answer(200, "The report's page", "text/html", Ref("Html"))},
            .errors = not_found(Codes({kRead, {ErrorCode::kBusy}}))});

  describe(
      "GET", "/api/v1/config",
      {.tag = "service", .responses = {JsonAnswer(200, "The display settings", "DisplayConfig")}});

  describe("GET", "/api/v1/models",
           {.tag = "models",
            .responses = {JsonAnswer(200, "The gyro models of the stored runs", "ModelList")},
            .errors = kRead});
  describe(
      "GET", "/api/v1/models/{model}/spc",
      {.tag = "models",
       .params = {PathParam("model", {{"type", "string"}, {"minLength", 1}},
                            "The gyro model (a '/' written %2F)"),
                  QueryParam("metrics",
                             {{"type", "string"},
                              {"pattern",
                               "^(a0|b0|std_x|std_y|warmup_h)(,(a0|b0|std_x|std_y|warmup_h))*$"},
                              {"default", "a0,b0,std_x,std_y,warmup_h"}},
                             "The metrics to chart, comma-separated"),
                  QueryParam("since", {{"type", "number"}},
                             "Only campaigns whose fit window starts at or after (Unix s)"),
                  QueryParam("until", {{"type", "number"}},
                             "Only campaigns whose fit window starts before (Unix s)"),
                  QueryParam("rules",
                             {{"type", "string"},
                              {"pattern", "^(all|we|[1-8](,[1-8])*)$"},
                              {"default", "all"}},
                             "Nelson rules to test: numbers 1-8, all, or we (Western Electric: "
                             "1, 5, 6, 2)"),
                  QueryParam("alpha",
                             {{"type", "number"},
                              {"exclusiveMinimum", 0},
                              {"exclusiveMaximum", 1},
                              {"default", 0.05}},
                             "Capability intervals at 1 - alpha")},
       .responses = {JsonAnswer(200, "Per metric: I-MR chart, rule violations, capability",
                                "ModelSpc")},
       .errors = not_found(Codes({kRead, {ErrorCode::kBadParam, ErrorCode::kCryptoFailed}}))});

  describe("POST", "/api/v1/keys",
           {.tag = "keys",
            .description = "The key is in this answer only; the service keeps its hash.",
            .request = JsonBody("KeyCreate"),
            .responses = {JsonAnswer(201, "The key, with its secret", "KeyCreated")},
            .errors =
                Codes({kJsonBody, kWrite, {ErrorCode::kAlreadyExists, ErrorCode::kRandomFailed}})});
  describe("GET", "/api/v1/keys",
           {.tag = "keys",
            .responses = {JsonAnswer(200, "Every key, revoked ones too", "KeyList")},
            .errors = kRead});
  describe("DELETE", "/api/v1/keys/{name}",
           {.tag = "keys",
            .params = {PathParam("name", {{"type", "string"}, {"minLength", 1}}, "The key's name")},
            .responses = {JsonAnswer(200, "The revoked key", "ApiKey")},
            .errors = not_found(Codes({kWrite, {ErrorCode::kAlreadyExists}}))});
  describe(
      "GET", "/api/v1/audit",
      {.tag = "audit",
       .params = {QueryParam("after", {{"type", "integer"}}, "Entries with seq > after"),
                  QueryParam("limit", {{"type", "integer"}, {"minimum", 1}, {"maximum", 1000}},
                             "Page size (clamped to 1..1000)"),
                  QueryParam("target", {{"type", "string"}}, "Only this target (run:ID, key:NAME)"),
                  QueryParam("actor", {{"type", "string"}}, "Only this actor (a key's name)")},
       .responses = {JsonAnswer(200, "A page of the audit log", "AuditLog")},
       .errors = Codes({kRead, {ErrorCode::kBadParam}})});
  describe("POST", "/api/v1/runs/{id}/signoff",
           {.tag = "audit",
            .description = "Appended: an earlier sign-off stays in the history; the newest is "
                           "the run's current one.",
            .params = {run_id},
            .request = JsonBody("SignoffCreate"),
            .responses = {JsonAnswer(201, "The stored sign-off", "Signoff")},
            .errors = not_found(Codes({kJsonBody, kWrite}))});
  describe("GET", "/api/v1/runs/{id}/signoffs",
           {.tag = "audit",
            .params = {run_id},
            .responses = {JsonAnswer(200, "The run's sign-offs, oldest first", "SignoffList")},
            .errors = not_found(kRead)});
}

}  // namespace servodrift::server
