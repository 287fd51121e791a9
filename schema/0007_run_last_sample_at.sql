-- 0007: the wall-clock time (Unix seconds) of the newest write that stored
-- new samples in a run, kept by Store::InsertSamples in the same UPDATE as
-- sample_count / last_t_us, so a run's last-sample age and its stalled state
-- (GET /api/v1/runs/{id} "stream") survive a restart. Runs written before
-- this migration take the newest of their creation time and their newest
-- sample's own time: for a real-time stream that is when it arrived.
ALTER TABLE runs ADD COLUMN last_sample_at REAL;
UPDATE runs SET last_sample_at = MAX(created_at, last_t_us / 1e6) WHERE last_t_us IS NOT NULL;
