-- Reproducibility receipts (issue 13): what ran and what it produced, JSON (receipt.rs).
ALTER TABLE jobs ADD COLUMN receipt TEXT;

-- A job that re-runs a study member with its trace: shown in the job list like any job
-- (study_id stays NULL) and kept when the study is deleted, so no foreign key.
ALTER TABLE jobs ADD COLUMN rerun_of_study TEXT;
ALTER TABLE jobs ADD COLUMN rerun_of_member INTEGER;
