-- Idempotency keys of study submissions (`Idempotency-Key` on
-- POST /api/studies): a submission sent again with the same key and body
-- answers the study it created instead of creating another.
CREATE TABLE submission_keys (
    key TEXT PRIMARY KEY,
    request_sha256 TEXT NOT NULL,
    study_id INTEGER NOT NULL REFERENCES studies(id) ON DELETE CASCADE,
    runs INTEGER NOT NULL,
    created_at INTEGER NOT NULL
);
