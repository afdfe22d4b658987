-- Every lease a run was given, so that a token that is not the run's can
-- be told apart: one that lapsed (the run moved on) from one never issued.
CREATE TABLE issued_leases (
    token TEXT PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    issued_at INTEGER NOT NULL
);
