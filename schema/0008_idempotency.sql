-- 0008: answers of POSTs that create (runs, tables, fits, reports) kept by
-- their Idempotency-Key for 24 h, so a client repeating a request gets the
-- first answer instead of a second resource. Keyed per route: the method and
-- the request path ("POST /api/v1/runs/7/fits"). body_sha256 is the SHA-256
-- of the request body: the same key with another body is a conflict. Rows
-- older than 24 h are deleted when a new one is saved.
CREATE TABLE idempotency_keys (
  route        TEXT NOT NULL,
  key          TEXT NOT NULL,
  body_sha256  BLOB NOT NULL,
  status       INTEGER NOT NULL,
  content_type TEXT NOT NULL,
  response     TEXT NOT NULL,
  created_at   REAL NOT NULL,
  PRIMARY KEY (route, key)
);
CREATE INDEX idempotency_keys_by_age ON idempotency_keys(created_at);
