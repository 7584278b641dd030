-- 0002: tables of the REST service: background jobs and API keys.

CREATE TABLE jobs (
    id               INTEGER PRIMARY KEY,
    kind             TEXT NOT NULL,
    params           TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(params)),
    status           TEXT NOT NULL DEFAULT 'queued'
        CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    cancel_requested INTEGER NOT NULL DEFAULT 0 CHECK (cancel_requested IN (0, 1)),
    progress_done    INTEGER NOT NULL DEFAULT 0 CHECK (progress_done >= 0),
    progress_total   INTEGER CHECK (progress_total IS NULL OR progress_total >= 0),
    worker           TEXT,
    heartbeat_at     REAL,
    error            TEXT,
    result           TEXT CHECK (result IS NULL OR json_valid(result)),
    created_at       REAL NOT NULL,
    updated_at       REAL NOT NULL
);
CREATE INDEX jobs_status ON jobs(status, id);

-- Only a hash of each key is stored; the server hashes what a client presents.
CREATE TABLE api_keys (
    id         INTEGER PRIMARY KEY,
    key_hash   TEXT NOT NULL UNIQUE,
    role       TEXT NOT NULL CHECK (role IN ('robot', 'tutor', 'admin')),
    label      TEXT NOT NULL DEFAULT '',
    created_at REAL NOT NULL,
    revoked_at REAL
);
