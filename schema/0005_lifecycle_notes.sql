-- 0005: a run's lifecycle and notes (issue 14, items 2 and 4).
-- Who ended a run and why (POST /api/v1/runs/{id}/finish, or the scheduler's
-- idle timeout); archive and soft delete with who and when (the samples of a
-- deleted run are purged once its retention grace period has passed; restore
-- clears both marks before that); who last edited the metadata; and the wall
-- time of the last commit that stored samples (the idle timeout's clock, so a
-- backfilled run of old samples is not "idle" at once).
ALTER TABLE runs ADD COLUMN finish_reason TEXT;
ALTER TABLE runs ADD COLUMN finished_by TEXT;
ALTER TABLE runs ADD COLUMN archived_at REAL;
ALTER TABLE runs ADD COLUMN archived_by TEXT;
ALTER TABLE runs ADD COLUMN deleted_at REAL;
ALTER TABLE runs ADD COLUMN deleted_by TEXT;
ALTER TABLE runs ADD COLUMN metadata_updated_at REAL;
ALTER TABLE runs ADD COLUMN metadata_updated_by TEXT;
ALTER TABLE runs ADD COLUMN last_ingest_at REAL;
CREATE INDEX runs_deleted ON runs(deleted_at) WHERE deleted_at IS NOT NULL;

-- Notes on a run: at an instant (t_to_s NULL) or over a time range, in sample
-- time (Unix s), shown on the run's plots and listed in its reports.
CREATE TABLE notes (
  id         INTEGER PRIMARY KEY,
  run_id     INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  t_from_s   REAL NOT NULL,
  t_to_s     REAL CHECK (t_to_s IS NULL OR t_to_s >= t_from_s),
  text       TEXT NOT NULL,
  author     TEXT NOT NULL,
  created_at REAL NOT NULL
);
CREATE INDEX notes_by_run ON notes(run_id, t_from_s, id);
CREATE INDEX notes_by_time ON notes(t_from_s);
