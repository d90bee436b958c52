-- Scenario names are unique after Unicode NFKC and full case folding (name_key: "ÄBC" and
-- "äbc" clash, which NOCASE, ASCII only, misses), and no two look alike (name_skeleton,
-- the confusable skeleton of Unicode TS #39: Cyrillic "а" for Latin "a"). SQLite can
-- compute neither, so the server does (server/src/text.rs); rows written before this
-- migration get theirs when the server next starts (ArchiveStore::fill_name_keys).
ALTER TABLE scenarios ADD COLUMN name_key TEXT;
ALTER TABLE scenarios ADD COLUMN name_skeleton TEXT;
CREATE UNIQUE INDEX scenarios_by_name_key ON scenarios (name_key);
CREATE UNIQUE INDEX scenarios_by_name_skeleton ON scenarios (name_skeleton);
