-- The team-shared scenario archive (issue 5). A scenario is a named line of immutable
-- versions; the scenarios row holds what the archive lists and searches (the latest
-- version's name, description and tags).
CREATE TABLE scenarios (
    id             TEXT    PRIMARY KEY,
    -- Unique per archive, ignoring case: "Leaky pump" and "leaky PUMP" clash.
    name           TEXT    NOT NULL UNIQUE COLLATE NOCASE,
    description    TEXT    NOT NULL,
    -- JSON array of strings.
    tags           TEXT    NOT NULL,
    -- Who created version 1.
    author         TEXT    NOT NULL,
    created_at     TEXT    NOT NULL,
    updated_at     TEXT    NOT NULL,
    latest_version INTEGER NOT NULL,
    -- Bumped on every change: the list order (newest change first) and its cursor, free
    -- of clock resolution.
    touched        INTEGER NOT NULL UNIQUE
);

CREATE TABLE scenario_versions (
    scenario_id TEXT    NOT NULL REFERENCES scenarios (id) ON DELETE CASCADE,
    version     INTEGER NOT NULL CHECK (version >= 1),
    name        TEXT    NOT NULL,
    description TEXT    NOT NULL,
    tags        TEXT    NOT NULL,
    author      TEXT    NOT NULL,
    created_at  TEXT    NOT NULL,
    -- The resolved scenario (validated, every default filled in) as JSON.
    scenario    TEXT    NOT NULL,
    PRIMARY KEY (scenario_id, version)
);

-- A version, once written, never changes.
CREATE TRIGGER scenario_versions_are_immutable BEFORE UPDATE ON scenario_versions
BEGIN
    SELECT RAISE(ABORT, 'scenario versions are immutable');
END;

-- Jobs keep scenario_id and scenario_version (0001) without a foreign key on purpose:
-- deleting a scenario leaves the jobs that ran it, with their own copy of the document.
CREATE INDEX jobs_by_scenario ON jobs (scenario_id, scenario_version);
