-- The nodes that serve this database (issue 16): each says who it is when it starts and
-- beats while it lives; a node whose beat is older than its lease time is gone. On SQLite
-- there is one node per file, but it is listed the same way.
CREATE TABLE nodes (
    id          TEXT    PRIMARY KEY,
    role        TEXT    NOT NULL CHECK (role IN ('api', 'worker', 'all')),
    host        TEXT    NOT NULL,
    pid         INTEGER NOT NULL,
    version     TEXT    NOT NULL,
    workers     INTEGER NOT NULL,
    started_at  TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    seen_ms     INTEGER NOT NULL,
    stopped_at  TEXT
);
