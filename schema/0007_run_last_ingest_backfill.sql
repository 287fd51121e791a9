-- 0007: runs written before 0005 have no last_ingest_at (the wall-clock time
-- of the newest write that stored samples, kept by Store::InsertSamples in
-- the same UPDATE as sample_count / last_t_us). A run's last-sample age and
-- stalled state (GET /api/v1/runs/{id} "stream", storage/run_activity.h) and
-- the idle timeout read it, so such runs take the newest of their creation
-- time and their newest sample's own time: for a real-time stream that is
-- when it arrived.
UPDATE runs SET last_ingest_at = MAX(created_at, last_t_us / 1e6)
WHERE last_t_us IS NOT NULL AND last_ingest_at IS NULL;
