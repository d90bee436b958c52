-- Traces at rest compressed (issue 12, item 4): how each block's data is encoded.
-- 0 = raw (every channel `samples` little-endian f64, as every block before this one),
-- 1 = pco (traces/codec.rs).
ALTER TABLE trace_blocks ADD COLUMN encoding INTEGER NOT NULL DEFAULT 0;
-- A pinned job keeps its trace whatever the retention (--trace-retention-days).
ALTER TABLE jobs ADD COLUMN pinned INTEGER NOT NULL DEFAULT 0;
-- When retention dropped the job's trace (its metrics and verdicts stay).
ALTER TABLE jobs ADD COLUMN trace_dropped_at TEXT;
