-- Study definitions saved in the archive beside scenarios (issue 13): the same names,
-- versions, tags and access; a version's document is then the checked definition. A study
-- run from the archive records the definition's id and version.
ALTER TABLE scenarios ADD COLUMN kind TEXT NOT NULL DEFAULT 'scenario'
    CHECK (kind IN ('scenario', 'study'));
ALTER TABLE studies ADD COLUMN saved_id TEXT;
ALTER TABLE studies ADD COLUMN saved_version INTEGER;
