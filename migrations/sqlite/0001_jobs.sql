-- Simulation jobs: the durable queue and the results of each run.
CREATE TABLE jobs (
    -- Insertion order: the queue order and the list cursor.
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT    NOT NULL UNIQUE,
    status           TEXT    NOT NULL
                     CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    analysis         TEXT    NOT NULL CHECK (analysis IN ('transient', 'characteristic')),
    label            TEXT,
    -- The resolved scenario (every default filled in) as JSON: what the job runs.
    scenario         TEXT    NOT NULL,
    -- The archived scenario this job ran, if it came from the archive (issue 5).
    scenario_id      TEXT,
    scenario_version INTEGER,
    idempotency_key  TEXT    UNIQUE,
    progress         REAL    NOT NULL DEFAULT 0,
    -- Runs started, interrupted ones included.
    attempts         INTEGER NOT NULL DEFAULT 0,
    -- The worker that holds the job while it runs, and until when (Unix ms).
    lease_owner      TEXT,
    lease_expires_ms INTEGER,
    created_at       TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    started_at       TEXT,
    finished_at      TEXT,
    -- Wall time of the run that finished the job, s.
    duration_s       REAL,
    error            TEXT,
    -- Results as JSON: transient jobs fill the first three, characteristic jobs the last.
    metrics          TEXT,
    verdicts         TEXT,
    disturbances     TEXT,
    characteristic   TEXT
);

CREATE INDEX jobs_by_status ON jobs (status, seq);

-- A transient job's trace in blocks of consecutive samples. Each block's data is
-- channel-major: for every channel of MODEL.md §7 in order, `samples` little-endian f64.
CREATE TABLE trace_chunks (
    job_id  TEXT    NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    chunk   INTEGER NOT NULL,
    first_s REAL    NOT NULL,
    last_s  REAL    NOT NULL,
    samples INTEGER NOT NULL,
    data    BLOB    NOT NULL,
    PRIMARY KEY (job_id, chunk)
);
