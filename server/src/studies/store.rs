//! The SQL of `studies`, `study_members` and `study_member_values`. A study and its
//! members are inserted in one transaction; a member's results, and the next boundary
//! round, each in one; a worker's writes are conditional on still holding the lease.

use std::collections::BTreeMap;

use serde_json::Value;
use sqlx::{QueryBuilder, Sqlite, SqlitePool};

use super::results::{At, Counts, Extreme, MemberResult, PassFail};
use crate::db::{Database, StoreResult, now_ms};
use crate::jobs::store::{MemberJob, insert_member_job};

#[derive(Debug, Clone)]
pub struct StudyStore {
    writer: SqlitePool,
    reader: SqlitePool,
}

/// A study to insert.
pub struct NewStudy<'a> {
    pub id: &'a str,
    pub name: &'a str,
    pub owner: &'a str,
    pub definition: &'a str,
    pub base: &'a str,
    pub columns: &'a str,
    pub scenario_id: Option<&'a str>,
    pub scenario_version: Option<i64>,
    pub keep_traces: &'a str,
    pub probes: Option<u32>,
}

/// A study as stored.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct StudyRow {
    pub seq: i64,
    pub id: String,
    pub name: String,
    pub owner: String,
    pub status: String,
    pub definition: String,
    pub base: String,
    pub columns: String,
    pub scenario_id: Option<String>,
    pub scenario_version: Option<i64>,
    pub keep_traces: String,
    pub probes: Option<i64>,
    pub boundary: Option<String>,
    pub created_at: String,
    pub finished_at: Option<String>,
    pub members_total: i64,
}

/// A member's values as stored: a JSON list in the study's column order, null for a
/// path the member leaves as the base has it.
pub fn values_text(values: &[Option<Value>]) -> String {
    let values: Vec<&Value> = values
        .iter()
        .map(|v| v.as_ref().unwrap_or(&Value::Null))
        .collect();
    serde_json::to_string(&values).expect("values serialise")
}

impl MemberRow {
    /// The member's values, read back from [`values_text`]'s list.
    pub fn values(&self) -> Vec<Option<Value>> {
        serde_json::from_str::<Vec<Value>>(&self.parameters)
            .unwrap_or_default()
            .into_iter()
            .map(|v| (!v.is_null()).then_some(v))
            .collect()
    }
}

impl StudyRow {
    /// The parameter paths, as stored: the members table's columns.
    pub fn columns(&self) -> Vec<String> {
        serde_json::from_str(&self.columns).unwrap_or_default()
    }
}

/// The columns of [`StudyRow`] (a macro, so that queries are `concat!`ed literals).
macro_rules! study_columns {
    () => {
        "seq, id, name, owner, status, definition, base, columns, scenario_id, \
         scenario_version, keep_traces, probes, boundary, created_at, finished_at, \
         (SELECT count(*) FROM study_members m WHERE m.study_id = studies.id) AS members_total"
    };
}

/// A member as stored.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct MemberRow {
    pub study_id: String,
    pub idx: i64,
    pub round: i64,
    pub parameters: String,
    pub status: String,
    pub attempts: i64,
    pub result: Option<String>,
    pub job_id: Option<String>,
    pub receipt: Option<String>,
    pub duration_s: Option<f64>,
}

/// The columns of [`MemberRow`].
macro_rules! member_columns {
    () => {
        "study_id, idx, round, parameters, status, attempts, result, job_id, receipt, duration_s"
    };
}

/// Which members a page holds and in which order.
#[derive(Debug, Clone, Default)]
pub struct MemberQuery {
    pub status: Option<String>,
    /// Bit of the verdict in `VERDICT_NAMES`, and whether it passed.
    pub verdict: Option<(u32, bool)>,
    /// A metric or `<verdict>_margin` to sort by, and whether descending.
    pub sort: Option<(String, bool)>,
    pub offset: i64,
    pub limit: i64,
}

/// The mask of verdicts a result passed: bit i for `VERDICT_NAMES[i]`.
pub fn passed_mask(result: &MemberResult) -> Option<i64> {
    match result {
        MemberResult::Succeeded { verdicts, .. } => Some(
            sim_core::VERDICT_NAMES
                .iter()
                .enumerate()
                .filter(|(_, name)| verdicts.iter().any(|v| &v.name == *name && v.passed))
                .map(|(i, _)| 1 << i)
                .sum(),
        ),
        MemberResult::Failed { .. } => None,
    }
}

/// The sortable values of a result: every metric by its path, every verdict's worst margin
/// as `<verdict>_margin`.
pub fn sortable_values(result: &MemberResult) -> Vec<(String, f64)> {
    match result {
        MemberResult::Succeeded { metrics, verdicts } => metrics
            .iter()
            .map(|(name, &value)| (name.clone(), value))
            .chain(
                verdicts
                    .iter()
                    .filter_map(|v| Some((format!("{}_margin", v.name), v.worst_margin?))),
            )
            .filter(|(_, value)| value.is_finite())
            .collect(),
        MemberResult::Failed { .. } => Vec::new(),
    }
}

impl StudyStore {
    pub fn new(database: &Database) -> StudyStore {
        StudyStore {
            writer: database.writer.clone(),
            reader: database.reader.clone(),
        }
    }

    /// Inserts the study and its first members (JSON lists of values), all or nothing.
    pub async fn insert(&self, study: NewStudy<'_>, members: &[String]) -> StoreResult<StudyRow> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        sqlx::query(
            "INSERT INTO studies (id, name, owner, status, definition, base, columns, \
             scenario_id, scenario_version, keep_traces, probes) \
             VALUES (?, ?, ?, 'running', ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(study.id)
        .bind(study.name)
        .bind(study.owner)
        .bind(study.definition)
        .bind(study.base)
        .bind(study.columns)
        .bind(study.scenario_id)
        .bind(study.scenario_version)
        .bind(study.keep_traces)
        .bind(study.probes.map(i64::from))
        .execute(&mut *tx)
        .await?;
        insert_members(&mut tx, study.id, 0, 0, members).await?;
        let row = sqlx::query_as(concat!(
            "SELECT ",
            study_columns!(),
            " FROM studies WHERE id = ?"
        ))
        .bind(study.id)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(row)
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<StudyRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            study_columns!(),
            " FROM studies WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.reader)
        .await?)
    }

    /// Studies newest first, after the cursor's `seq`.
    pub async fn list(&self, before_seq: Option<i64>, fetch: i64) -> StoreResult<Vec<StudyRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            study_columns!(),
            " FROM studies WHERE seq < ? ORDER BY seq DESC LIMIT ?"
        ))
        .bind(before_seq.unwrap_or(i64::MAX))
        .bind(fetch)
        .fetch_all(&self.reader)
        .await?)
    }

    pub async fn counts(&self, id: &str) -> StoreResult<Counts> {
        let rows: Vec<(String, i64)> = sqlx::query_as(
            "SELECT status, count(*) FROM study_members WHERE study_id = ? GROUP BY status",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        let mut counts = Counts::default();
        for (status, n) in rows {
            let n = n as u64;
            match status.as_str() {
                "queued" => counts.queued = n,
                "running" => counts.running = n,
                "succeeded" => counts.succeeded = n,
                "failed" => counts.failed = n,
                _ => counts.cancelled = n,
            }
        }
        Ok(counts)
    }

    /// Passed and failed per verdict, over the members that ran.
    pub async fn verdict_tally(&self, id: &str) -> StoreResult<BTreeMap<String, PassFail>> {
        let mut tally = BTreeMap::new();
        for (bit, name) in sim_core::VERDICT_NAMES.iter().enumerate() {
            let (passed, ran): (i64, i64) = sqlx::query_as(
                "SELECT coalesce(sum(passed_mask & ?1 != 0), 0), count(*) FROM study_members \
                 WHERE study_id = ?2 AND status = 'succeeded'",
            )
            .bind(1i64 << bit)
            .bind(id)
            .fetch_one(&self.reader)
            .await?;
            if ran > 0 {
                tally.insert(
                    name.to_string(),
                    PassFail {
                        passed: passed as u64,
                        failed: (ran - passed) as u64,
                    },
                );
            }
        }
        Ok(tally)
    }

    /// Each value's smallest and largest, with the member that reached it (the first by
    /// index on a tie), read off the index.
    pub async fn extremes(&self, id: &str) -> StoreResult<BTreeMap<String, Extreme>> {
        // SQLite takes a bare column of a min()/max() query from the row that gave it.
        let lowest: Vec<(String, f64, i64)> = sqlx::query_as(
            "SELECT name, min(value), idx FROM study_member_values WHERE study_id = ? \
             GROUP BY name",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        let highest: Vec<(String, f64, i64)> = sqlx::query_as(
            "SELECT name, max(value), idx FROM study_member_values WHERE study_id = ? \
             GROUP BY name",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        Ok(lowest
            .into_iter()
            .zip(highest)
            .map(|((name, min, min_at), (_, max, max_at))| {
                let at = |value, member: i64| At {
                    value,
                    member: member as u32,
                };
                (
                    name,
                    Extreme {
                        min: at(min, min_at),
                        max: at(max, max_at),
                    },
                )
            })
            .collect())
    }

    /// One page of members.
    pub async fn members(&self, id: &str, query: &MemberQuery) -> StoreResult<Vec<MemberRow>> {
        let columns = member_columns!()
            .split(", ")
            .map(|c| format!("m.{c}"))
            .collect::<Vec<_>>()
            .join(", ");
        let mut sql: QueryBuilder<Sqlite> =
            QueryBuilder::new(format!("SELECT {columns} FROM study_members m "));
        if let Some((name, _)) = &query.sort {
            sql.push("LEFT JOIN study_member_values v ON v.study_id = m.study_id AND v.idx = m.idx AND v.name = ")
                .push_bind(name.clone());
        }
        sql.push(" WHERE m.study_id = ").push_bind(id.to_string());
        if let Some(status) = &query.status {
            sql.push(" AND m.status = ").push_bind(status.clone());
        }
        if let Some((bit, passed)) = query.verdict {
            sql.push(" AND m.status = 'succeeded' AND (m.passed_mask & ")
                .push_bind(1i64 << bit)
                .push(if passed { ") != 0" } else { ") = 0" });
        }
        match &query.sort {
            // Members without the value (not run yet, or failed) sort last either way.
            Some((_, descending)) => sql.push(if *descending {
                " ORDER BY v.value IS NULL, v.value DESC, m.idx"
            } else {
                " ORDER BY v.value IS NULL, v.value, m.idx"
            }),
            None => sql.push(" ORDER BY m.idx"),
        };
        sql.push(" LIMIT ")
            .push_bind(query.limit)
            .push(" OFFSET ")
            .push_bind(query.offset);
        Ok(sql.build_query_as().fetch_all(&self.reader).await?)
    }

    /// Members in index order from `from_idx`, `limit` of them (the CSV streams these).
    pub async fn members_from(
        &self,
        id: &str,
        from_idx: i64,
        limit: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            member_columns!(),
            " FROM study_members WHERE study_id = ? AND idx >= ? \
             ORDER BY idx LIMIT ?"
        ))
        .bind(id)
        .bind(from_idx)
        .bind(limit)
        .fetch_all(&self.reader)
        .await?)
    }

    /// One member, by its index.
    pub async fn member(&self, id: &str, idx: i64) -> StoreResult<Option<MemberRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            member_columns!(),
            " FROM study_members WHERE study_id = ? AND idx = ?"
        ))
        .bind(id)
        .bind(idx)
        .fetch_optional(&self.reader)
        .await?)
    }

    /// Points a member at the job that holds its trace (a re-run); false if it is gone.
    pub async fn link_job(&self, id: &str, idx: i64, job_id: &str) -> StoreResult<bool> {
        let updated =
            sqlx::query("UPDATE study_members SET job_id = ? WHERE study_id = ? AND idx = ?")
                .bind(job_id)
                .bind(id)
                .bind(idx)
                .execute(&self.writer)
                .await?;
        Ok(updated.rows_affected() == 1)
    }

    /// Every finished member's values and result (a boundary search's next round follows
    /// from them).
    pub async fn finished(&self, id: &str) -> StoreResult<Vec<MemberRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            member_columns!(),
            " FROM study_members WHERE study_id = ? \
             AND status IN ('succeeded', 'failed') ORDER BY idx"
        ))
        .bind(id)
        .fetch_all(&self.writer)
        .await?)
    }

    /// Claims up to `limit` queued members (or members whose lease ran out) of the oldest
    /// running study that has any, for `owner`.
    pub async fn claim(
        &self,
        owner: &str,
        lease_ms: i64,
        limit: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        let now = now_ms();
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        // Members whose worker stopped renewing their lease are queued again first (few:
        // the index on status finds the running ones).
        sqlx::query(
            "UPDATE study_members SET status = 'queued', lease_owner = NULL, \
             lease_expires_ms = NULL WHERE status = 'running' AND lease_expires_ms < ?",
        )
        .bind(now)
        .execute(&mut *tx)
        .await?;
        // Studies in creation order, each one's queued members by index: CROSS JOIN keeps
        // the studies the outer loop (SQLite does not reorder it), so the planner walks them
        // by seq and, per study, the (status, study_id, idx) index, and stops at the limit:
        // a claim reads a few rows whatever the queue holds (4 µs against 1.25 ms for a plain
        // JOIN, which sorted every queued member, on a 10,000-member queue).
        let claimed = sqlx::query_as(concat!(
            "UPDATE study_members SET status = 'running', lease_owner = ?1, \
             lease_expires_ms = ?2, attempts = attempts + 1 \
             WHERE (study_id, idx) IN ( \
               SELECT m.study_id, m.idx FROM studies s \
               CROSS JOIN study_members m ON m.study_id = s.id AND m.status = 'queued' \
               WHERE s.status = 'running' ORDER BY s.seq, m.idx LIMIT ?3) \
             RETURNING ",
            member_columns!()
        ))
        .bind(owner)
        .bind(now + lease_ms)
        .bind(limit)
        .fetch_all(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(claimed)
    }

    /// Extends the lease of members `owner` runs; false if it lost any of them.
    pub async fn heartbeat(
        &self,
        study_id: &str,
        idx: &[i64],
        owner: &str,
        lease_ms: i64,
    ) -> StoreResult<bool> {
        let mut sql: QueryBuilder<Sqlite> =
            QueryBuilder::new("UPDATE study_members SET lease_expires_ms = ");
        sql.push_bind(now_ms() + lease_ms)
            .push(" WHERE study_id = ")
            .push_bind(study_id.to_string())
            .push(" AND status = 'running' AND lease_owner = ")
            .push_bind(owner.to_string())
            .push(" AND idx IN (");
        let mut list = sql.separated(", ");
        for i in idx {
            list.push_bind(*i);
        }
        sql.push(")");
        let updated = sql.build().execute(&self.writer).await?.rows_affected();
        Ok(updated == idx.len() as u64)
    }

    /// Records a member's result if `owner` still holds it, and its kept run as a job in
    /// the same transaction; false if it does not hold it (the study was cancelled, or the
    /// lease passed to another worker).
    pub async fn finish_member(
        &self,
        study_id: &str,
        idx: i64,
        owner: &str,
        finished: FinishedMember<'_>,
    ) -> StoreResult<bool> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let job_id = finished.kept.as_ref().map(|job| job.id);
        // The job first (the member refers to it); a member no longer ours rolls it back.
        if let Some(job) = finished.kept {
            insert_member_job(&mut tx, job).await?;
        }
        let status = match finished.result {
            MemberResult::Succeeded { .. } => "succeeded",
            MemberResult::Failed { .. } => "failed",
        };
        let updated = sqlx::query(
            "UPDATE study_members SET status = ?1, result = ?2, passed_mask = ?3, receipt = ?4, \
             duration_s = ?5, job_id = ?6, lease_owner = NULL, lease_expires_ms = NULL \
             WHERE study_id = ?7 AND idx = ?8 AND status = 'running' AND lease_owner = ?9",
        )
        .bind(status)
        .bind(serde_json::to_string(finished.result).expect("a result serialises"))
        .bind(passed_mask(finished.result))
        .bind(finished.receipt)
        .bind(finished.duration_s)
        .bind(job_id)
        .bind(study_id)
        .bind(idx)
        .bind(owner)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if updated == 0 {
            return Ok(false);
        }
        for (name, value) in sortable_values(finished.result) {
            sqlx::query(
                "INSERT INTO study_member_values (study_id, idx, name, value) VALUES (?, ?, ?, ?)",
            )
            .bind(study_id)
            .bind(idx)
            .bind(name)
            .bind(value)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(true)
    }

    /// Whether any member of the study is still queued or running.
    pub async fn unfinished(&self, id: &str) -> StoreResult<bool> {
        Ok(sqlx::query_scalar(
            "SELECT EXISTS (SELECT 1 FROM study_members WHERE study_id = ? \
             AND status IN ('queued', 'running'))",
        )
        .bind(id)
        .fetch_one(&self.writer)
        .await?)
    }

    /// The highest round the study has.
    pub async fn last_round(&self, id: &str) -> StoreResult<i64> {
        Ok(sqlx::query_scalar(
            "SELECT coalesce(max(round), 0) FROM study_members WHERE study_id = ?",
        )
        .bind(id)
        .fetch_one(&self.writer)
        .await?)
    }

    /// Adds boundary round `round` (members numbered from `first_idx`) unless it exists:
    /// two workers that finish a round's last members at once add it once.
    pub async fn add_round(&self, id: &str, round: i64, members: &[String]) -> StoreResult<bool> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let (exists, next_idx): (i64, i64) = sqlx::query_as(
            "SELECT coalesce(sum(round = ?1), 0), coalesce(max(idx) + 1, 0) FROM study_members \
             WHERE study_id = ?2",
        )
        .bind(round)
        .bind(id)
        .fetch_one(&mut *tx)
        .await?;
        if exists > 0 {
            return Ok(false);
        }
        insert_members(&mut tx, id, round, next_idx, members).await?;
        tx.commit().await?;
        Ok(true)
    }

    /// Marks a running study finished, with the boundary's findings if it searched one.
    pub async fn complete(&self, id: &str, boundary: Option<&str>) -> StoreResult<bool> {
        Ok(sqlx::query(
            "UPDATE studies SET status = 'succeeded', boundary = ?1, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             WHERE id = ?2 AND status = 'running'",
        )
        .bind(boundary)
        .bind(id)
        .execute(&self.writer)
        .await?
        .rows_affected()
            > 0)
    }

    /// Cancels a running study and its unfinished members; false if it was not running.
    pub async fn cancel(&self, id: &str) -> StoreResult<bool> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let cancelled = sqlx::query(
            "UPDATE studies SET status = 'cancelled', \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             WHERE id = ? AND status = 'running'",
        )
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected()
            > 0;
        if cancelled {
            sqlx::query(
                "UPDATE study_members SET status = 'cancelled', lease_owner = NULL, \
                 lease_expires_ms = NULL WHERE study_id = ? AND status IN ('queued', 'running')",
            )
            .bind(id)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(cancelled)
    }

    /// Deletes the study, its members and their values; false if there was none.
    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        Ok(sqlx::query("DELETE FROM studies WHERE id = ?")
            .bind(id)
            .execute(&self.writer)
            .await?
            .rows_affected()
            > 0)
    }

    /// At start: members a dead process was running go back to the queue, but those whose
    /// runs took the process down `max_crashes` times fail with `error`. (requeued, failed)
    pub async fn recover_running(&self, max_crashes: i64, error: &str) -> StoreResult<(u64, u64)> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let failed = sqlx::query(
            "UPDATE study_members SET status = 'failed', result = ?1, \
             crashed_runs = crashed_runs + 1, lease_owner = NULL, lease_expires_ms = NULL \
             WHERE status = 'running' AND crashed_runs + 1 >= ?2",
        )
        .bind(
            serde_json::to_string(&MemberResult::Failed {
                error: error.to_string(),
            })
            .expect("serialises"),
        )
        .bind(max_crashes)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let requeued = sqlx::query(
            "UPDATE study_members SET status = 'queued', crashed_runs = crashed_runs + 1, \
             lease_owner = NULL, lease_expires_ms = NULL WHERE status = 'running'",
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok((requeued, failed))
    }

    /// A shutdown interrupted the member's run: back in the queue, not counted a crash.
    pub async fn requeue(&self, study_id: &str, idx: i64, owner: &str) -> StoreResult<bool> {
        Ok(sqlx::query(
            "UPDATE study_members SET status = 'queued', \
             lease_owner = NULL, lease_expires_ms = NULL \
             WHERE study_id = ? AND idx = ? AND status = 'running' AND lease_owner = ?",
        )
        .bind(study_id)
        .bind(idx)
        .bind(owner)
        .execute(&self.writer)
        .await?
        .rows_affected()
            > 0)
    }

    /// Running studies with nothing queued or running: a crash came between a round's last
    /// member and the next round.
    pub async fn stalled(&self) -> StoreResult<Vec<String>> {
        Ok(sqlx::query_scalar(
            "SELECT id FROM studies s WHERE status = 'running' AND NOT EXISTS ( \
             SELECT 1 FROM study_members m WHERE m.study_id = s.id \
             AND m.status IN ('queued', 'running'))",
        )
        .fetch_all(&self.writer)
        .await?)
    }
}

/// A member's run, to record.
pub struct FinishedMember<'a> {
    pub result: &'a MemberResult,
    pub receipt: Option<&'a str>,
    pub duration_s: f64,
    /// The member's run kept as a job, with its trace (`keep_traces`).
    pub kept: Option<MemberJob<'a>>,
}

async fn insert_members(
    tx: &mut sqlx::SqliteConnection,
    id: &str,
    round: i64,
    first_idx: i64,
    members: &[String],
) -> sqlx::Result<()> {
    // Batched: one statement inserts up to 500 members (SQLite binds at most 32,766).
    for (chunk_no, chunk) in members.chunks(500).enumerate() {
        let mut sql: QueryBuilder<Sqlite> = QueryBuilder::new(
            "INSERT INTO study_members (study_id, idx, round, parameters, status) ",
        );
        sql.push_values(chunk.iter().enumerate(), |mut row, (k, parameters)| {
            row.push_bind(id.to_string())
                .push_bind(first_idx + (chunk_no * 500 + k) as i64)
                .push_bind(round)
                .push_bind(parameters.clone())
                .push("'queued'");
        });
        sql.build().execute(&mut *tx).await?;
    }
    Ok(())
}
