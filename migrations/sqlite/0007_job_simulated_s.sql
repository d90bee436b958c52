-- The simulated duration of a job's scenario, s: what the job list shows of the scenario,
-- kept beside it so that a list reads no scenario document (issue 12).
ALTER TABLE jobs ADD COLUMN simulated_s REAL;
UPDATE jobs SET simulated_s = json_extract(scenario, '$.duration_s');
