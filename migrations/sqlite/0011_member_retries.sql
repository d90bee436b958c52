-- Members a dead process held (queued again with a crashed run counted) are claimed one
-- at a time; this finds them without reading the study's whole queue.
CREATE INDEX study_members_retries ON study_members (study_id, idx)
    WHERE status = 'queued' AND crashed_runs > 0;
