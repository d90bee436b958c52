-- Studies (issue 13): a family of scenarios, its members, and their results.
CREATE TABLE studies (
    -- Insertion order: the list cursor.
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT    NOT NULL UNIQUE,
    name             TEXT    NOT NULL,
    owner            TEXT    NOT NULL,
    status           TEXT    NOT NULL
                     CHECK (status IN ('running', 'succeeded', 'cancelled')),
    -- The definition as sent, JSON.
    definition       TEXT    NOT NULL,
    -- The resolved base scenario (every default filled in), JSON: each member is this
    -- with its values set.
    base             TEXT    NOT NULL,
    -- The paths the members set, a JSON list: the members table's parameter columns.
    columns          TEXT    NOT NULL,
    -- The archived scenario and version of the base, if it came from the archive.
    scenario_id      TEXT,
    scenario_version INTEGER,
    keep_traces      TEXT    NOT NULL CHECK (keep_traces IN ('none', 'failed', 'all')),
    -- A boundary search's probes per round, fixed at creation.
    probes           INTEGER,
    -- A boundary search's findings (JSON list of curve points) once it is done.
    boundary         TEXT,
    created_at       TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at      TEXT
);

CREATE TABLE study_members (
    study_id         TEXT    NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    idx              INTEGER NOT NULL,
    -- A boundary search's round; 0 for every other design.
    round            INTEGER NOT NULL DEFAULT 0,
    -- The values the member sets, a JSON list in the study's column order (null: unset).
    parameters       TEXT    NOT NULL,
    status           TEXT    NOT NULL
                     CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    attempts         INTEGER NOT NULL DEFAULT 0,
    crashed_runs     INTEGER NOT NULL DEFAULT 0,
    lease_owner      TEXT,
    lease_expires_ms INTEGER,
    -- Metrics and verdicts (succeeded) or the error (failed), JSON.
    result           TEXT,
    -- Bit i set: the member ran and passed verdict i of sim-core's VERDICT_NAMES.
    passed_mask      INTEGER,
    -- The job that holds the member's trace, when it was kept (or re-run).
    job_id           TEXT    REFERENCES jobs (id) ON DELETE SET NULL,
    receipt          TEXT,
    duration_s       REAL,
    PRIMARY KEY (study_id, idx)
);

-- The members' queue across studies, in order.
CREATE INDEX study_members_by_status ON study_members (status, study_id, idx);

-- Each finished member's metrics and verdict margins by name, one row each, so that a
-- study sorts its members by any of them and finds each one's extremes by index.
CREATE TABLE study_member_values (
    study_id TEXT    NOT NULL,
    idx      INTEGER NOT NULL,
    name     TEXT    NOT NULL,
    value    REAL    NOT NULL,
    PRIMARY KEY (study_id, idx, name),
    FOREIGN KEY (study_id, idx) REFERENCES study_members (study_id, idx) ON DELETE CASCADE
) WITHOUT ROWID;

CREATE INDEX study_member_values_by_value ON study_member_values (study_id, name, value);

-- A job that holds a study member's kept trace (or a re-run of it): hidden from the job
-- list, deleted with its study.
ALTER TABLE jobs ADD COLUMN study_id TEXT REFERENCES studies (id) ON DELETE CASCADE;
ALTER TABLE jobs ADD COLUMN study_member INTEGER;
