-- What a job costs the queue, and how often a process died while running it (issue 12).

-- Integration steps the job runs (sim-core's `ValidScenario::steps`): the queue's cost is
-- the sum over its queued jobs.
ALTER TABLE jobs ADD COLUMN cost_steps INTEGER NOT NULL DEFAULT 0;

-- Starts that found the job `running`: each is a process that died during its run. A
-- graceful shutdown puts its runs back in the queue and does not count.
ALTER TABLE jobs ADD COLUMN crashed_runs INTEGER NOT NULL DEFAULT 0;

-- Jobs still to run get their cost; a finished job's cost is never read.
UPDATE jobs SET cost_steps = CAST(round(
    CASE analysis
        WHEN 'transient' THEN
            json_extract(scenario, '$.duration_s') / json_extract(scenario, '$.solver.step_s')
        ELSE
            json_array_length(scenario, '$.characteristic.input_rpm')
            * json_array_length(scenario, '$.characteristic.load_torque_nm')
            * round(json_extract(scenario, '$.characteristic.run_s')
                    / json_extract(scenario, '$.solver.step_s'))
    END) AS INTEGER)
WHERE status IN ('queued', 'running');
