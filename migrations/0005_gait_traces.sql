-- One evaluation episode per (run, protocol, commanded speed), pose by pose
-- (locomotion::gait::GaitTrace, JSON), for the dashboard's stride viewer.
-- Stored whole in the row: a trace is at most a few megabytes, and a
-- re-evaluation replaces it.
CREATE TABLE gait_traces (
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    protocol TEXT NOT NULL,
    speed REAL NOT NULL,
    frames INTEGER NOT NULL,
    fell INTEGER NOT NULL,
    data BLOB NOT NULL,
    created_at INTEGER NOT NULL,
    PRIMARY KEY (run_id, protocol, speed)
);
