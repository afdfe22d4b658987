-- pdwlab's store, version 1. Times are unix seconds; lease expiries unix ms.

-- A submitted study: its definition as sent and as parsed, and the sweep.
CREATE TABLE studies (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    title TEXT NOT NULL,
    scale TEXT NOT NULL,
    -- The definition as submitted (TOML text, or JSON text) and its format.
    source TEXT NOT NULL,
    source_format TEXT NOT NULL CHECK (source_format IN ('toml', 'json')),
    -- The parsed definition, as JSON (conditions and scales after defaults).
    definition TEXT NOT NULL,
    seeds TEXT NOT NULL,
    overrides TEXT NOT NULL,
    created_at INTEGER NOT NULL
);

CREATE TABLE conditions (
    id INTEGER PRIMARY KEY,
    study_id INTEGER NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    -- Position in the definition, for display order.
    position INTEGER NOT NULL,
    name TEXT NOT NULL,
    label TEXT NOT NULL,
    spec TEXT NOT NULL,
    UNIQUE (study_id, name)
);

CREATE TABLE runs (
    id INTEGER PRIMARY KEY,
    study_id INTEGER NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    condition_id INTEGER NOT NULL REFERENCES conditions (id) ON DELETE CASCADE,
    seed INTEGER NOT NULL,
    scale TEXT NOT NULL,
    -- The resolved run (locomotion's RunSpec) the worker trains.
    spec TEXT NOT NULL,
    status TEXT NOT NULL DEFAULT 'queued'
        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    attempts INTEGER NOT NULL DEFAULT 0,
    max_attempts INTEGER NOT NULL,
    lease_holder TEXT,
    lease_token TEXT,
    lease_expires_ms INTEGER,
    checkpoint_update INTEGER,
    updates_done INTEGER NOT NULL DEFAULT 0,
    updates_total INTEGER NOT NULL,
    env_steps INTEGER NOT NULL DEFAULT 0,
    elapsed_s REAL NOT NULL DEFAULT 0,
    error TEXT,
    created_at INTEGER NOT NULL,
    started_at INTEGER,
    finished_at INTEGER,
    UNIQUE (study_id, condition_id, seed, scale)
);
CREATE INDEX runs_by_status ON runs (status, id);
CREATE INDEX runs_by_study ON runs (study_id);

-- One row per logged PPO update; (run, update) is the idempotence key.
CREATE TABLE curves (
    run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    "update" INTEGER NOT NULL,
    data TEXT NOT NULL,
    PRIMARY KEY (run_id, "update")
) WITHOUT ROWID;

-- One row per evaluation episode; (run, protocol, speed, episode) is the
-- idempotence key.
CREATE TABLE episodes (
    run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    protocol TEXT NOT NULL,
    speed REAL NOT NULL,
    episode INTEGER NOT NULL,
    data TEXT NOT NULL,
    PRIMARY KEY (run_id, protocol, speed, episode)
) WITHOUT ROWID;

-- Files under the data directory (checkpoints), newest per kind wins.
CREATE TABLE artifacts (
    id INTEGER PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    kind TEXT NOT NULL,
    "update" INTEGER NOT NULL,
    path TEXT NOT NULL,
    bytes INTEGER NOT NULL,
    created_at INTEGER NOT NULL,
    UNIQUE (run_id, kind, "update")
);
