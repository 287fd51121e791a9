-- 0002: the campaign scheduler (issue 4 §1–§2): acceptance profiles per gyro
-- model, one current result per scheduled window, durable window jobs, report
-- kinds. Plans gain min_coverage and rolling inside runs.plan_json (no column).

-- Limits of a gyro model (the JSON of core::Limits, as a run's limits_json).
-- A run without limits of its own is judged against its gyro model's profile.
CREATE TABLE acceptance_profiles (
  model       TEXT PRIMARY KEY,
  limits_json TEXT NOT NULL,
  updated_at  REAL NOT NULL
);

-- Scheduled results: window_key names the window of the run's plan
-- ("campaign", "day-1", ...; NULL for manual fits); status says whether the
-- fit ran; current = 0 for results replaced by a re-run.
ALTER TABLE fits ADD COLUMN window_key TEXT;
ALTER TABLE fits ADD COLUMN status TEXT NOT NULL DEFAULT 'ok'
  CHECK (status IN ('ok', 'insufficient_data', 'failed'));
ALTER TABLE fits ADD COLUMN current INTEGER NOT NULL DEFAULT 1 CHECK (current IN (0, 1));
-- Exactly one current result per window, enforced by the database.
-- The figure series of a fit (residual_series, raw_series, nominal_series:
-- about 1 MB of JSON), apart from result_json so that listing runs and fits,
-- which parse result_json, stays cheap.
ALTER TABLE fits ADD COLUMN series_json TEXT NOT NULL DEFAULT '{}';
CREATE UNIQUE INDEX fits_current_window ON fits(run_id, window_key)
  WHERE current = 1 AND window_key IS NOT NULL;

-- A window has at most one queued or running job.
ALTER TABLE jobs ADD COLUMN window_key TEXT;
CREATE UNIQUE INDEX jobs_active_window ON jobs(run_id, window_key)
  WHERE window_key IS NOT NULL AND state IN ('queued', 'running');

ALTER TABLE reports ADD COLUMN kind TEXT NOT NULL DEFAULT 'on_demand'
  CHECK (kind IN ('nightly', 'on_demand', 'run'));
ALTER TABLE reports ADD COLUMN run_id INTEGER REFERENCES runs(id) ON DELETE CASCADE;
CREATE INDEX reports_by_run ON reports(run_id, id) WHERE run_id IS NOT NULL;
