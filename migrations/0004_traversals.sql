-- Traversals logged on the robot (Sec. IV-E), imported with a study: one
-- row per steady-state segment, its condition and commanded direction, and
-- what the distance recovery found (locomotion::hardware::Recovery, JSON).
CREATE TABLE traversals (
    id INTEGER PRIMARY KEY,
    study_id INTEGER NOT NULL REFERENCES studies(id) ON DELETE CASCADE,
    condition TEXT NOT NULL,
    direction TEXT NOT NULL CHECK (direction IN ('forward', 'backward', 'lateral')),
    name TEXT NOT NULL,
    data TEXT NOT NULL,
    created_at INTEGER NOT NULL,
    UNIQUE (study_id, condition, direction, name)
);
