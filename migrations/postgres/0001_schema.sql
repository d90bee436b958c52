-- csdlab on PostgreSQL (issue 16): the schema that SQLite's migrations 0001-0013 built up,
-- in one step, with the same tables, columns and meanings (see migrations/sqlite for the
-- history and each column's comment). Types map one to one: INTEGER -> BIGINT, REAL ->
-- DOUBLE PRECISION, BLOB -> BYTEA, a 0/1 flag -> BOOLEAN; times stay ISO 8601 text in UTC
-- with milliseconds, as SQLite's strftime('%Y-%m-%dT%H:%M:%fZ') writes them, so that both
-- backends serve the same strings.

-- Now as the text every *_at column holds.
CREATE FUNCTION csdlab_now() RETURNS TEXT LANGUAGE SQL VOLATILE AS $$
    SELECT to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"')
$$;

-- Now as Unix milliseconds, by the database's clock: every node's leases are timed by the
-- one clock they share, not by their own.
CREATE FUNCTION csdlab_now_ms() RETURNS BIGINT LANGUAGE SQL VOLATILE AS $$
    SELECT (extract(epoch FROM clock_timestamp()) * 1000)::BIGINT
$$;

-- SQLite's NOCASE: names that differ only in case are the same name.
CREATE COLLATION nocase (provider = icu, locale = 'und-u-ks-level2', deterministic = false);

CREATE TABLE users (
    name          TEXT COLLATE nocase PRIMARY KEY,
    role          TEXT NOT NULL CHECK (role IN ('viewer', 'editor', 'admin')),
    password_hash TEXT,
    created_at    TEXT NOT NULL DEFAULT csdlab_now()
);

CREATE TABLE sessions (
    secret_sha256 TEXT   PRIMARY KEY,
    user_name     TEXT   COLLATE nocase NOT NULL
                  REFERENCES users (name) ON DELETE CASCADE ON UPDATE CASCADE,
    csrf_token    TEXT   NOT NULL,
    created_at    TEXT   NOT NULL DEFAULT csdlab_now(),
    expires_ms    BIGINT NOT NULL
);

CREATE TABLE tokens (
    id            TEXT   PRIMARY KEY,
    user_name     TEXT   COLLATE nocase NOT NULL
                  REFERENCES users (name) ON DELETE CASCADE ON UPDATE CASCADE,
    name          TEXT   NOT NULL,
    secret_sha256 TEXT   NOT NULL UNIQUE,
    created_at    TEXT   NOT NULL DEFAULT csdlab_now(),
    expires_ms    BIGINT,
    last_used_at  TEXT
);
CREATE INDEX tokens_by_user ON tokens (user_name);

CREATE TABLE login_links (
    secret_sha256 TEXT   PRIMARY KEY,
    user_name     TEXT   COLLATE nocase NOT NULL
                  REFERENCES users (name) ON DELETE CASCADE ON UPDATE CASCADE,
    expires_ms    BIGINT NOT NULL
);

CREATE TABLE scenarios (
    id             TEXT   PRIMARY KEY,
    name           TEXT   COLLATE nocase NOT NULL UNIQUE,
    description    TEXT   NOT NULL,
    tags           TEXT   NOT NULL,
    author         TEXT   NOT NULL,
    created_at     TEXT   NOT NULL,
    updated_at     TEXT   NOT NULL,
    latest_version BIGINT NOT NULL,
    touched        BIGINT NOT NULL UNIQUE,
    owner          TEXT,
    visibility     TEXT   NOT NULL DEFAULT 'team' CHECK (visibility IN ('team', 'private')),
    name_key       TEXT   UNIQUE,
    name_skeleton  TEXT   UNIQUE,
    kind           TEXT   NOT NULL DEFAULT 'scenario' CHECK (kind IN ('scenario', 'study'))
);

CREATE TABLE scenario_versions (
    scenario_id         TEXT   NOT NULL REFERENCES scenarios (id) ON DELETE CASCADE,
    version             BIGINT NOT NULL CHECK (version >= 1),
    name                TEXT   NOT NULL,
    description         TEXT   NOT NULL,
    tags                TEXT   NOT NULL,
    author              TEXT   NOT NULL,
    created_at          TEXT   NOT NULL,
    scenario            TEXT   NOT NULL,
    original_author     TEXT,
    original_created_at TEXT,
    PRIMARY KEY (scenario_id, version)
);

CREATE FUNCTION scenario_versions_are_immutable() RETURNS TRIGGER LANGUAGE plpgsql AS $$
BEGIN
    RAISE EXCEPTION 'scenario versions are immutable';
END;
$$;
CREATE TRIGGER scenario_versions_are_immutable BEFORE UPDATE ON scenario_versions
    FOR EACH ROW EXECUTE FUNCTION scenario_versions_are_immutable();

CREATE TABLE scenario_grants (
    scenario_id TEXT NOT NULL REFERENCES scenarios (id) ON DELETE CASCADE,
    user_name   TEXT COLLATE nocase NOT NULL
                REFERENCES users (name) ON DELETE CASCADE ON UPDATE CASCADE,
    level       TEXT NOT NULL CHECK (level IN ('read', 'edit', 'manage')),
    PRIMARY KEY (scenario_id, user_name)
);

CREATE TABLE audit (
    seq     BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    at      TEXT   NOT NULL DEFAULT csdlab_now(),
    actor   TEXT   NOT NULL,
    action  TEXT   NOT NULL,
    object  TEXT,
    address TEXT,
    detail  TEXT
);
CREATE FUNCTION audit_is_append_only() RETURNS TRIGGER LANGUAGE plpgsql AS $$
BEGIN
    RAISE EXCEPTION 'the audit log is append-only';
END;
$$;
CREATE TRIGGER audit_is_append_only BEFORE UPDATE OR DELETE ON audit
    FOR EACH ROW EXECUTE FUNCTION audit_is_append_only();

CREATE TABLE studies (
    seq              BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id               TEXT   NOT NULL UNIQUE,
    name             TEXT   NOT NULL,
    owner            TEXT   NOT NULL,
    status           TEXT   NOT NULL CHECK (status IN ('running', 'succeeded', 'cancelled')),
    definition       TEXT   NOT NULL,
    base             TEXT   NOT NULL,
    columns          TEXT   NOT NULL,
    scenario_id      TEXT,
    scenario_version BIGINT,
    keep_traces      TEXT   NOT NULL CHECK (keep_traces IN ('none', 'failed', 'all')),
    probes           BIGINT,
    boundary         TEXT,
    created_at       TEXT   NOT NULL DEFAULT csdlab_now(),
    finished_at      TEXT,
    saved_id         TEXT,
    saved_version    BIGINT
);

CREATE TABLE jobs (
    seq                BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id                 TEXT   NOT NULL UNIQUE,
    status             TEXT   NOT NULL
                       CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    analysis           TEXT   NOT NULL CHECK (analysis IN ('transient', 'characteristic')),
    label              TEXT,
    scenario           TEXT   NOT NULL,
    scenario_id        TEXT,
    scenario_version   BIGINT,
    idempotency_key    TEXT   UNIQUE,
    progress           DOUBLE PRECISION NOT NULL DEFAULT 0,
    attempts           BIGINT NOT NULL DEFAULT 0,
    lease_owner        TEXT,
    lease_expires_ms   BIGINT,
    created_at         TEXT   NOT NULL DEFAULT csdlab_now(),
    started_at         TEXT,
    finished_at        TEXT,
    duration_s         DOUBLE PRECISION,
    error              TEXT,
    metrics            TEXT,
    verdicts           TEXT,
    disturbances       TEXT,
    characteristic     TEXT,
    owner              TEXT,
    idempotency_sha256 TEXT,
    cost_steps         BIGINT NOT NULL DEFAULT 0,
    crashed_runs       BIGINT NOT NULL DEFAULT 0,
    simulated_s        DOUBLE PRECISION,
    pinned             BOOLEAN NOT NULL DEFAULT FALSE,
    trace_dropped_at   TEXT,
    study_id           TEXT   REFERENCES studies (id) ON DELETE CASCADE,
    study_member       BIGINT,
    receipt            TEXT,
    rerun_of_study     TEXT,
    rerun_of_member    BIGINT,
    accuracy           TEXT
);
CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE INDEX jobs_by_scenario ON jobs (scenario_id, scenario_version);
CREATE INDEX jobs_by_study ON jobs (study_id);

CREATE TABLE trace_blocks (
    job_id   TEXT    NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    block    BIGINT  NOT NULL,
    first_s  DOUBLE PRECISION NOT NULL,
    last_s   DOUBLE PRECISION NOT NULL,
    samples  BIGINT  NOT NULL,
    data     BYTEA   NOT NULL,
    encoding BIGINT  NOT NULL DEFAULT 0,
    PRIMARY KEY (job_id, block)
);

CREATE TABLE study_members (
    study_id         TEXT   NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    idx              BIGINT NOT NULL,
    round            BIGINT NOT NULL DEFAULT 0,
    parameters       TEXT   NOT NULL,
    status           TEXT   NOT NULL
                     CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    attempts         BIGINT NOT NULL DEFAULT 0,
    crashed_runs     BIGINT NOT NULL DEFAULT 0,
    lease_owner      TEXT,
    lease_expires_ms BIGINT,
    result           TEXT,
    passed_mask      BIGINT,
    job_id           TEXT   REFERENCES jobs (id) ON DELETE SET NULL,
    receipt          TEXT,
    duration_s       DOUBLE PRECISION,
    PRIMARY KEY (study_id, idx)
);
CREATE INDEX study_members_by_status ON study_members (status, study_id, idx);
CREATE INDEX study_members_retries ON study_members (study_id, idx)
    WHERE status = 'queued' AND crashed_runs > 0;

CREATE TABLE study_member_values (
    study_id TEXT   NOT NULL,
    idx      BIGINT NOT NULL,
    name     TEXT   NOT NULL,
    value    DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (study_id, idx, name),
    FOREIGN KEY (study_id, idx) REFERENCES study_members (study_id, idx) ON DELETE CASCADE
);
CREATE INDEX study_member_values_by_value ON study_member_values (study_id, name, value);

-- The nodes that serve this database (issue 16): each says who it is when it starts and
-- beats while it lives; a node whose beat is older than its lease time is gone.
CREATE TABLE nodes (
    id          TEXT   PRIMARY KEY,
    role        TEXT   NOT NULL CHECK (role IN ('api', 'worker', 'all')),
    host        TEXT   NOT NULL,
    pid         BIGINT NOT NULL,
    version     TEXT   NOT NULL,
    workers     BIGINT NOT NULL,
    started_at  TEXT   NOT NULL DEFAULT csdlab_now(),
    seen_ms     BIGINT NOT NULL,
    stopped_at  TEXT
);
