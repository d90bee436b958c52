-- A submission in one round trip: the idempotency lookup, the queue caps and the insert,
-- under the advisory lock every node's submissions take (its key is "csdljobq" as a
-- number; only this function takes it). Called as a statement of its own, so that its
-- transaction, and the lock, end with it: the lock is held for the function's work and
-- the commit, not for round trips to the node. Each statement below takes its snapshot
-- after the lock (READ COMMITTED, a volatile function), so it sees every submission
-- committed before.
--
-- outcome 'created' or 'existing' names the job by job_seq; 'full' gives the queue's
-- load: queued jobs, and the steps they run.
CREATE FUNCTION csdlab_enqueue(
    new_id TEXT, new_analysis TEXT, new_label TEXT, new_scenario TEXT,
    new_simulated_s DOUBLE PRECISION, new_scenario_id TEXT, new_scenario_version BIGINT,
    new_owner TEXT, new_key TEXT, new_key_sha256 TEXT, new_cost_steps BIGINT,
    new_rerun_of_study TEXT, new_rerun_of_member BIGINT,
    cap_jobs BIGINT, cap_steps DOUBLE PRECISION,
    OUT outcome TEXT, OUT job_seq BIGINT, OUT queued BIGINT,
    OUT queued_steps DOUBLE PRECISION)
LANGUAGE plpgsql VOLATILE AS $$
BEGIN
    PERFORM pg_advisory_xact_lock(7166181848881521265);
    IF new_key IS NOT NULL THEN
        SELECT seq INTO job_seq FROM jobs WHERE idempotency_key = new_key;
        IF FOUND THEN
            outcome := 'existing';
            RETURN;
        END IF;
    END IF;
    -- As a float, like SQLite's total(): a sum of huge costs cannot overflow.
    SELECT count(*), coalesce(sum(cost_steps), 0)::float8 INTO queued, queued_steps
        FROM jobs WHERE status = 'queued';
    IF queued >= cap_jobs OR (queued > 0 AND queued_steps + new_cost_steps > cap_steps) THEN
        outcome := 'full';
        RETURN;
    END IF;
    INSERT INTO jobs (id, status, analysis, label, scenario, simulated_s, scenario_id,
                      scenario_version, owner, idempotency_key, idempotency_sha256,
                      cost_steps, rerun_of_study, rerun_of_member)
        VALUES (new_id, 'queued', new_analysis, new_label, new_scenario, new_simulated_s,
                new_scenario_id, new_scenario_version, new_owner, new_key, new_key_sha256,
                new_cost_steps, new_rerun_of_study, new_rerun_of_member)
        RETURNING seq INTO job_seq;
    outcome := 'created';
END $$;
