-- One rerun recording (.rrd) per (run, protocol, commanded speed): the
-- first evaluation episode in full, made by a worker built with pdwlab's
-- `rerun` feature under the scale key `rerun_recording`. The file lives in
-- the run's artifact directory (a recording is megabytes, and the server
-- hands it out whole); a re-evaluation replaces it.
CREATE TABLE recordings (
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    protocol TEXT NOT NULL,
    speed REAL NOT NULL,
    path TEXT NOT NULL,
    bytes INTEGER NOT NULL,
    created_at INTEGER NOT NULL,
    PRIMARY KEY (run_id, protocol, speed)
);
