-- 0003: one row the writer rewrites to find out whether storage takes writes
-- again after a failure (a full disk, an I/O error): while the service is
-- degraded and no other write arrives, the writer commits this row about
-- once a second, and the first success ends the degraded state.
CREATE TABLE writer_probe (
  id INTEGER PRIMARY KEY CHECK (id = 1),
  at REAL NOT NULL  -- Unix seconds of the last successful probe
);
