-- Accounts and access: users with org-wide roles, server-side sessions, API tokens and
-- one-time login links (secrets stored only as SHA-256 hashes), owners and grants, and an
-- append-only audit log.

CREATE TABLE users (
    name          TEXT    PRIMARY KEY COLLATE NOCASE,
    role          TEXT    NOT NULL CHECK (role IN ('viewer', 'editor', 'admin')),
    -- Argon2id PHC string; NULL: no password (tokens and login links only).
    password_hash TEXT,
    created_at    TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE sessions (
    secret_sha256 TEXT    PRIMARY KEY,
    user_name     TEXT    NOT NULL REFERENCES users (name) ON DELETE CASCADE ON UPDATE CASCADE,
    csrf_token    TEXT    NOT NULL,
    created_at    TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    expires_ms    INTEGER NOT NULL
);

CREATE TABLE tokens (
    id            TEXT    PRIMARY KEY,
    user_name     TEXT    NOT NULL REFERENCES users (name) ON DELETE CASCADE ON UPDATE CASCADE,
    name          TEXT    NOT NULL,
    secret_sha256 TEXT    NOT NULL UNIQUE,
    created_at    TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    expires_ms    INTEGER,
    last_used_at  TEXT
);
CREATE INDEX tokens_by_user ON tokens (user_name);

CREATE TABLE login_links (
    secret_sha256 TEXT    PRIMARY KEY,
    user_name     TEXT    NOT NULL REFERENCES users (name) ON DELETE CASCADE ON UPDATE CASCADE,
    expires_ms    INTEGER NOT NULL
);

-- Owners: NULL for what was stored before accounts existed (admins manage it).
ALTER TABLE jobs ADD COLUMN owner TEXT;
-- A hash of the body a job's idempotency key came with; the key column holds the key
-- scoped by its owner.
ALTER TABLE jobs ADD COLUMN idempotency_sha256 TEXT;

ALTER TABLE scenarios ADD COLUMN owner TEXT;
ALTER TABLE scenarios ADD COLUMN visibility TEXT NOT NULL DEFAULT 'team'
    CHECK (visibility IN ('team', 'private'));

CREATE TABLE scenario_grants (
    scenario_id TEXT NOT NULL REFERENCES scenarios (id) ON DELETE CASCADE,
    user_name   TEXT NOT NULL REFERENCES users (name) ON DELETE CASCADE ON UPDATE CASCADE,
    level       TEXT NOT NULL CHECK (level IN ('read', 'edit', 'manage')),
    PRIMARY KEY (scenario_id, user_name)
);

-- An imported version's author and date in the file it came from.
ALTER TABLE scenario_versions ADD COLUMN original_author TEXT;
ALTER TABLE scenario_versions ADD COLUMN original_created_at TEXT;

CREATE TABLE audit (
    seq     INTEGER PRIMARY KEY AUTOINCREMENT,
    at      TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    actor   TEXT    NOT NULL,
    action  TEXT    NOT NULL,
    object  TEXT,
    address TEXT,
    detail  TEXT
);
CREATE TRIGGER audit_is_append_only_update BEFORE UPDATE ON audit
BEGIN
    SELECT RAISE(ABORT, 'the audit log is append-only');
END;
CREATE TRIGGER audit_is_append_only_delete BEFORE DELETE ON audit
BEGIN
    SELECT RAISE(ABORT, 'the audit log is append-only');
END;
