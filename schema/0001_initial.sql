-- 0001: the service's initial schema (issue 3 §2).
-- Units: times are Unix seconds UTC (REAL) except sample keys, which are
-- integer microseconds (*_us); angles are degrees. Tokens are stored only as
-- their SHA-256 (32-byte BLOB).

CREATE TABLE IF NOT EXISTS schema_migrations (
  version    INTEGER PRIMARY KEY,
  name       TEXT NOT NULL,
  applied_at REAL NOT NULL
);

CREATE TABLE servo_tables (
  id           INTEGER PRIMARY KEY,
  name         TEXT NOT NULL UNIQUE,
  latitude_deg REAL NOT NULL CHECK (latitude_deg BETWEEN -90 AND 90),
  token_hash   BLOB NOT NULL,
  created_at   REAL NOT NULL
);

CREATE TABLE gyros (
  id     INTEGER PRIMARY KEY,
  serial TEXT NOT NULL UNIQUE,
  model  TEXT NOT NULL DEFAULT ''
);

CREATE TABLE runs (
  id            INTEGER PRIMARY KEY,
  gyro_id       INTEGER NOT NULL REFERENCES gyros(id),
  table_id      INTEGER NOT NULL REFERENCES servo_tables(id),
  plan_json     TEXT NOT NULL,
  limits_json   TEXT NOT NULL DEFAULT '{}',
  status        TEXT NOT NULL DEFAULT 'active'
                CHECK (status IN ('active', 'finished', 'aborted')),
  token_hash    BLOB NOT NULL,
  metadata_json TEXT NOT NULL DEFAULT '{}',
  created_at    REAL NOT NULL,
  finished_at   REAL,
  -- Maintained by the writer with every sample batch, so reading a run's
  -- size does not scan its blocks.
  sample_count  INTEGER NOT NULL DEFAULT 0,
  first_t_us    INTEGER,
  last_t_us     INTEGER
);
CREATE INDEX runs_by_table ON runs(table_id, status, id);
CREATE INDEX runs_by_gyro ON runs(gyro_id, id);

-- Samples in blocks: `data` holds `count` records of 24 bytes, sorted by t,
-- keys unique: int64 t_us, float64 theta_x_deg, float64 theta_y_deg, all
-- little-endian. Blocks of a run never overlap: block_start_us/block_end_us
-- are the first/last key. The summaries let queries skip decoding.
-- A rowid table on purpose: in a WITHOUT ROWID table the whole row is the
-- b-tree key, and SQLite then reads every overflow page of `data` even when
-- only the summaries are selected (measured: 300 ms vs 2 ms for 2 500 blocks).
CREATE TABLE sample_blocks (
  run_id         INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  block_start_us INTEGER NOT NULL,
  block_end_us   INTEGER NOT NULL,
  count          INTEGER NOT NULL CHECK (count > 0),
  x_min REAL NOT NULL, x_max REAL NOT NULL, x_mean REAL NOT NULL,
  y_min REAL NOT NULL, y_max REAL NOT NULL, y_mean REAL NOT NULL,
  -- keys of the extremes, so decimation keeps their order
  x_min_us INTEGER NOT NULL, x_max_us INTEGER NOT NULL,
  y_min_us INTEGER NOT NULL, y_max_us INTEGER NOT NULL,
  data  BLOB NOT NULL,  -- last, so the summaries sit before the overflow pages
  PRIMARY KEY (run_id, block_start_us),
  CHECK (block_end_us >= block_start_us)
);

CREATE TABLE fits (
  id          INTEGER PRIMARY KEY,
  run_id      INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  method      TEXT NOT NULL,
  trigger     TEXT NOT NULL DEFAULT 'manual',
  fit_from    REAL NOT NULL,
  fit_to      REAL NOT NULL,
  eval_from   REAL NOT NULL,
  eval_to     REAL NOT NULL,
  result_json TEXT NOT NULL,
  created_at  REAL NOT NULL,
  stale       INTEGER NOT NULL DEFAULT 0 CHECK (stale IN (0, 1))
);
CREATE INDEX fits_by_run ON fits(run_id, id);

CREATE TABLE jobs (
  id           INTEGER PRIMARY KEY,
  run_id       INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  kind         TEXT NOT NULL,
  window_from  REAL NOT NULL,
  window_to    REAL NOT NULL,
  payload_json TEXT NOT NULL DEFAULT '{}',
  state        TEXT NOT NULL DEFAULT 'queued'
               CHECK (state IN ('queued', 'running', 'done', 'failed')),
  attempts     INTEGER NOT NULL DEFAULT 0,
  result_json  TEXT NOT NULL DEFAULT '',
  created_at   REAL NOT NULL,
  updated_at   REAL NOT NULL
);
CREATE INDEX jobs_by_state ON jobs(state, id);

CREATE TABLE reports (
  id         INTEGER PRIMARY KEY,
  since      REAL NOT NULL,
  until      REAL NOT NULL,
  json       TEXT NOT NULL,
  html       TEXT NOT NULL,
  created_at REAL NOT NULL
);
