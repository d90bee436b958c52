-- One word for the pieces a trace is stored in: blocks (the code said "chunk" and "block").
ALTER TABLE trace_chunks RENAME TO trace_blocks;
ALTER TABLE trace_blocks RENAME COLUMN chunk TO block;
