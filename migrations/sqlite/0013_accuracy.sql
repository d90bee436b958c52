-- Issue 19: how accurate a transient job's result is (sim_core::Accuracy as JSON: the step
-- and where it came from, the tolerance, the estimated frequency error). NULL for a
-- characteristic, a failed run, and jobs from before.
ALTER TABLE jobs ADD COLUMN accuracy TEXT;
