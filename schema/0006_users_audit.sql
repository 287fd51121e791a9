-- 0006: named API keys with roles, the append-only hash-chained audit log
-- and QA sign-offs of a campaign's verdict (21 CFR Part 11-style records:
-- who, when, what, before and after, never overwritten).
--
-- api_keys: a key is 32 random bytes shown once at creation (hex); only its
-- SHA-256 is kept. Revoking sets revoked_at; a key is never deleted, so the
-- audit log's actors stay resolvable.
CREATE TABLE api_keys (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  role TEXT NOT NULL CHECK (role IN ('viewer', 'operator', 'qa', 'admin')),
  key_hash BLOB NOT NULL UNIQUE,  -- SHA-256 of the key (32 bytes)
  created_at REAL NOT NULL,       -- Unix seconds
  created_by TEXT NOT NULL,       -- the actor who created it
  revoked_at REAL,                -- NULL while the key works
  last_used_at REAL               -- updated at most once a minute
);

-- audit_log: one row per write of the API. hash = SHA-256 (hex) of prev_hash
-- and the canonical row (storage/audit_log.h AuditRowHash); the first row's
-- prev_hash is 64 zeros. Rows are only ever appended: the triggers refuse
-- UPDATE and DELETE.
CREATE TABLE audit_log (
  seq INTEGER PRIMARY KEY,
  at REAL NOT NULL,        -- Unix seconds
  actor TEXT NOT NULL,     -- key name ("admin": the bootstrap token)
  role TEXT NOT NULL,      -- the actor's role at the time
  action TEXT NOT NULL,    -- "run.create", "profile.put", ...
  target TEXT NOT NULL,    -- "run:12", "profile:ESG-01", ...
  before_json TEXT NOT NULL DEFAULT 'null',
  after_json TEXT NOT NULL DEFAULT 'null',
  prev_hash TEXT NOT NULL,
  hash TEXT NOT NULL
);
CREATE INDEX audit_log_target ON audit_log(target, seq);
CREATE INDEX audit_log_actor ON audit_log(actor, seq);
CREATE TRIGGER audit_log_no_update BEFORE UPDATE ON audit_log
BEGIN
  SELECT RAISE(ABORT, 'audit_log is append-only: rows cannot be changed');
END;
CREATE TRIGGER audit_log_no_delete BEFORE DELETE ON audit_log
BEGIN
  SELECT RAISE(ABORT, 'audit_log is append-only: rows cannot be deleted');
END;

-- signoffs: a QA decision on a campaign's verdict. A new sign-off of the run
-- supersedes the earlier ones (the newest is the current one); none is ever
-- changed or deleted.
CREATE TABLE signoffs (
  id INTEGER PRIMARY KEY,
  run_id INTEGER NOT NULL REFERENCES runs(id),
  fit_id INTEGER NOT NULL REFERENCES fits(id),
  decision TEXT NOT NULL CHECK (decision IN ('accept', 'reject')),
  reason TEXT NOT NULL CHECK (length(reason) > 0),
  actor TEXT NOT NULL,
  role TEXT NOT NULL,
  verdict TEXT NOT NULL,  -- the fit's verdict when it was signed off
  at REAL NOT NULL
);
CREATE INDEX signoffs_run ON signoffs(run_id, id);
CREATE TRIGGER signoffs_no_update BEFORE UPDATE ON signoffs
BEGIN
  SELECT RAISE(ABORT, 'signoffs are append-only: rows cannot be changed');
END;
CREATE TRIGGER signoffs_no_delete BEFORE DELETE ON signoffs
BEGIN
  SELECT RAISE(ABORT, 'signoffs are append-only: rows cannot be deleted');
END;
