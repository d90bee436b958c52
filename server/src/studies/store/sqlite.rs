//! The SQLite implementation.

use crate::db::{SqliteDatabase, StoreResult, now_ms};
use crate::jobs::store::sqlite::insert_member_job;
use sqlx::{QueryBuilder, Sqlite, SqlitePool};
use std::collections::BTreeMap;

use super::*;

#[derive(Debug, Clone)]
pub struct StudyStore {
    writer: SqlitePool,
    reader: SqlitePool,
}

impl StudyStore {
    pub fn new(database: &SqliteDatabase) -> StudyStore {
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
             scenario_id, scenario_version, keep_traces, probes, saved_id, saved_version) \
             VALUES (?, ?, ?, 'running', ?, ?, ?, ?, ?, ?, ?, ?, ?)",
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
        .bind(study.saved.map(|(id, _)| id))
        .bind(study.saved.map(|(_, version)| version))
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
        let Some((name, descending)) = &query.sort else {
            let mut sql = select_members("FROM study_members m WHERE TRUE");
            push_filters(&mut sql, id, query);
            sql.push(" ORDER BY m.idx");
            push_page(&mut sql, query.limit, query.offset);
            return Ok(sql.build_query_as().fetch_all(&self.reader).await?);
        };
        // Members with the value first, walked in value order along the value index (ties
        // in the same direction by index, so that nothing is sorted: 6 ms against 150 ms
        // for the join sorted whole, on 10,000 members), then those without it (not run
        // yet, or failed) by index.
        let with_value = |sql: &mut QueryBuilder<Sqlite>| {
            push_filters(sql, id, query);
            sql.push(" AND v.study_id = ")
                .push_bind(id.to_string())
                .push(" AND v.name = ")
                .push_bind(name.clone());
        };
        const VALUED: &str = "FROM study_member_values v JOIN study_members m \
                              ON m.study_id = v.study_id AND m.idx = v.idx WHERE TRUE";
        let mut sql = select_members(VALUED);
        with_value(&mut sql);
        sql.push(if *descending {
            " ORDER BY v.value DESC, v.idx DESC"
        } else {
            " ORDER BY v.value, v.idx"
        });
        push_page(&mut sql, query.limit, query.offset);
        let mut page: Vec<MemberRow> = sql.build_query_as().fetch_all(&self.reader).await?;
        let short = query.limit - page.len() as i64;
        if short <= 0 {
            return Ok(page);
        }
        // The page runs past the members with the value: how many are there?
        let valued = if page.is_empty() {
            let mut count = QueryBuilder::new(format!("SELECT count(*) {VALUED}"));
            with_value(&mut count);
            count
                .build_query_scalar::<i64>()
                .fetch_one(&self.reader)
                .await?
        } else {
            query.offset + page.len() as i64
        };
        let mut sql = select_members(
            "FROM study_members m WHERE NOT EXISTS (SELECT 1 FROM study_member_values v \
             WHERE v.study_id = m.study_id AND v.idx = m.idx AND v.name = ",
        );
        sql.push_bind(name.clone()).push(")");
        push_filters(&mut sql, id, query);
        sql.push(" ORDER BY m.idx");
        push_page(&mut sql, short, (query.offset - valued).max(0));
        page.extend(
            sql.build_query_as::<MemberRow>()
                .fetch_all(&self.reader)
                .await?,
        );
        Ok(page)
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

    /// Claims a group of queued members (or members whose lease ran out) of the oldest
    /// running study that has any, for `owner`: up to `most`, and no more than a
    /// `share`-th of what the study has queued, so that `share` workers all get some. A
    /// member a dead process held (its `crashed_runs` above 0) is claimed alone: if it is
    /// what takes the process down, the next crash is counted against it only, not
    /// against a whole group.
    pub async fn claim(
        &self,
        owner: &str,
        lease_ms: i64,
        most: i64,
        share: i64,
        crashes: Crashes<'_>,
    ) -> StoreResult<Claimed> {
        let now = now_ms();
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        // Members whose worker stopped renewing their lease are queued again first, a
        // crashed run counted, or fail at the most (few: the index on status finds the
        // running ones).
        let rescued: Vec<(String, String)> = sqlx::query_as(
            "UPDATE study_members SET \
             status = CASE WHEN crashed_runs + 1 >= ?1 THEN 'failed' ELSE 'queued' END, \
             result = CASE WHEN crashed_runs + 1 >= ?1 THEN ?2 ELSE result END, \
             crashed_runs = crashed_runs + 1, lease_owner = NULL, lease_expires_ms = NULL \
             WHERE status = 'running' AND lease_expires_ms < ?3 RETURNING study_id, status",
        )
        .bind(crashes.max)
        .bind(crashes.result())
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        let poisoned = rescued
            .into_iter()
            .filter(|(_, status)| status == "failed")
            .map(|(study, _)| study)
            .collect();
        // Studies in creation order, the first with a queued member: CROSS JOIN keeps the
        // studies the outer loop (SQLite does not reorder it), so the planner walks them by
        // seq and, per study, the (status, study_id, idx) index: a few rows read whatever
        // the queue holds (4 µs against 1.25 ms for a plain JOIN, which sorted every
        // queued member, on a 10,000-member queue).
        let study: Option<String> = sqlx::query_scalar(
            "SELECT s.id FROM studies s CROSS JOIN study_members m \
             ON m.study_id = s.id AND m.status = 'queued' \
             WHERE s.status = 'running' ORDER BY s.seq LIMIT 1",
        )
        .fetch_optional(&mut *tx)
        .await?;
        let Some(study) = study else {
            tx.commit().await?;
            return Ok(Claimed {
                members: Vec::new(),
                poisoned,
            });
        };
        let retry: Option<i64> = sqlx::query_scalar(
            "SELECT idx FROM study_members WHERE study_id = ? AND status = 'queued' \
             AND crashed_runs > 0 ORDER BY idx LIMIT 1",
        )
        .bind(&study)
        .fetch_optional(&mut *tx)
        .await?;
        let (first, limit) = match retry {
            Some(idx) => (idx, 1),
            None => {
                let queued: i64 = sqlx::query_scalar(
                    "SELECT count(*) FROM study_members WHERE status = 'queued' AND study_id = ?",
                )
                .bind(&study)
                .fetch_one(&mut *tx)
                .await?;
                (0, (queued / share.max(1)).clamp(1, most.max(1)))
            }
        };
        let members = sqlx::query_as(concat!(
            "UPDATE study_members SET status = 'running', lease_owner = ?1, \
             lease_expires_ms = ?2, attempts = attempts + 1 \
             WHERE study_id = ?3 AND idx IN ( \
               SELECT idx FROM study_members WHERE status = 'queued' AND study_id = ?3 \
               AND idx >= ?4 ORDER BY idx LIMIT ?5) \
             RETURNING ",
            member_columns!()
        ))
        .bind(owner)
        .bind(now + lease_ms)
        .bind(&study)
        .bind(first)
        .bind(limit)
        .fetch_all(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Claimed { members, poisoned })
    }

    /// Settles, in one transaction, what `owner` holds of a claimed group: records the
    /// finished members' results (and their kept runs, as jobs), renews the lease of the
    /// ones still running, and gives back the ones it will not run. Members `owner` no
    /// longer holds (the study was cancelled or deleted, or the lease passed to another
    /// worker) are left alone; `held` says whether it still held all it named.
    pub async fn settle(
        &self,
        study_id: &str,
        owner: &str,
        tokens: &Tokens,
        finished: &[(i64, FinishedMember<'_>)],
        leases: Leases<'_>,
    ) -> StoreResult<Settled> {
        let named: Vec<i64> = finished
            .iter()
            .map(|(idx, _)| *idx)
            .chain(leases.running.iter().copied())
            .chain(leases.unstarted.iter().copied())
            .chain(leases.interrupted.iter().copied())
            .collect();
        if named.is_empty() {
            return Ok(Settled {
                held: true,
                recorded: 0,
            });
        }
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let mut sql: QueryBuilder<Sqlite> = QueryBuilder::new(
            "SELECT idx, attempts FROM study_members WHERE status = 'running' AND study_id = ",
        );
        sql.push_bind(study_id.to_string())
            .push(" AND lease_owner = ")
            .push_bind(owner.to_string())
            .push(" AND idx IN ");
        push_list(&mut sql, &named);
        let held: std::collections::HashSet<i64> = sql
            .build_query_as::<(i64, i64)>()
            .fetch_all(&mut *tx)
            .await?
            .into_iter()
            .filter(|&(idx, attempts)| tokens.holds(idx, attempts))
            .map(|(idx, _)| idx)
            .collect();
        let mut recorded = 0;
        let mut values: Vec<(i64, String, f64)> = Vec::new();
        for (idx, finished) in finished.iter().filter(|(i, _)| held.contains(i)) {
            let job_id = finished.kept.as_ref().map(|job| job.id);
            // The job first: the member refers to it.
            if let Some(job) = &finished.kept {
                insert_member_job(&mut tx, *job).await?;
            }
            let status = match finished.result {
                MemberResult::Succeeded { .. } => "succeeded",
                MemberResult::Failed { .. } => "failed",
            };
            sqlx::query(
                "UPDATE study_members SET status = ?1, result = ?2, passed_mask = ?3, \
                 receipt = ?4, duration_s = ?5, job_id = ?6, lease_owner = NULL, \
                 lease_expires_ms = NULL WHERE study_id = ?7 AND idx = ?8",
            )
            .bind(status)
            .bind(serde_json::to_string(finished.result).expect("a result serialises"))
            .bind(passed_mask(finished.result))
            .bind(finished.receipt)
            .bind(finished.duration_s)
            .bind(job_id)
            .bind(study_id)
            .bind(idx)
            .execute(&mut *tx)
            .await?;
            values.extend(
                sortable_values(finished.result)
                    .into_iter()
                    .map(|(name, value)| (*idx, name, value)),
            );
            recorded += 1;
        }
        // Batched: four binds a row, well under SQLite's 32,766.
        for chunk in values.chunks(1000) {
            let mut sql: QueryBuilder<Sqlite> =
                QueryBuilder::new("INSERT INTO study_member_values (study_id, idx, name, value) ");
            sql.push_values(chunk, |mut row, (idx, name, value)| {
                row.push_bind(study_id.to_string())
                    .push_bind(*idx)
                    .push_bind(name.clone())
                    .push_bind(*value);
            });
            sql.build().execute(&mut *tx).await?;
        }
        let held_of = |list: &[i64]| -> Vec<i64> {
            list.iter().copied().filter(|i| held.contains(i)).collect()
        };
        let renew = held_of(leases.running);
        if !renew.is_empty() {
            let mut sql: QueryBuilder<Sqlite> =
                QueryBuilder::new("UPDATE study_members SET lease_expires_ms = ");
            sql.push_bind(now_ms() + leases.lease_ms)
                .push(" WHERE study_id = ")
                .push_bind(study_id.to_string())
                .push(" AND idx IN ");
            push_list(&mut sql, &renew);
            sql.build().execute(&mut *tx).await?;
        }
        // Never started: back as if never claimed. Interrupted (a shutdown): back, with the
        // attempt counted.
        for (list, attempts) in [
            (held_of(leases.unstarted), "attempts - 1"),
            (held_of(leases.interrupted), "attempts"),
        ] {
            if list.is_empty() {
                continue;
            }
            let mut sql: QueryBuilder<Sqlite> = QueryBuilder::new(format!(
                "UPDATE study_members SET status = 'queued', lease_owner = NULL, \
                 lease_expires_ms = NULL, attempts = {attempts} WHERE study_id = "
            ));
            sql.push_bind(study_id.to_string()).push(" AND idx IN ");
            push_list(&mut sql, &list);
            sql.build().execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(Settled {
            held: held.len() == named.len(),
            recorded,
        })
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

    /// Adds boundary round `round` (members numbered after the last) if the study is still
    /// as the round was computed from: `round` − 1 its last round, `finished` members
    /// finished and none queued or running. Otherwise nothing, and false: two workers that
    /// finish a round's last members at once add it once, and one that read the members
    /// before the other added the round (and perhaps ran it) cannot add a stale copy of it.
    pub async fn add_round(
        &self,
        id: &str,
        round: i64,
        finished: usize,
        members: &[String],
    ) -> StoreResult<bool> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let (last, done, open, next_idx): (i64, i64, i64, i64) = sqlx::query_as(
            "SELECT coalesce(max(round), 0), \
             coalesce(sum(status IN ('succeeded', 'failed')), 0), \
             coalesce(sum(status IN ('queued', 'running')), 0), \
             coalesce(max(idx) + 1, 0) FROM study_members WHERE study_id = ?",
        )
        .bind(id)
        .fetch_one(&mut *tx)
        .await?;
        if last != round - 1 || done != finished as i64 || open > 0 {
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
    /// runs took the process down `crashes.max` times fail. One server owns a database
    /// file, so every running member belongs to a dead process. (requeued, failed)
    pub async fn recover_running(&self, crashes: Crashes<'_>) -> StoreResult<(u64, u64)> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let failed = sqlx::query(
            "UPDATE study_members SET status = 'failed', result = ?1, \
             crashed_runs = crashed_runs + 1, lease_owner = NULL, lease_expires_ms = NULL \
             WHERE status = 'running' AND crashed_runs + 1 >= ?2",
        )
        .bind(crashes.result())
        .bind(crashes.max)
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

/// `SELECT` of a member's columns `from` (which ends in a `WHERE`).
fn select_members(from: &str) -> QueryBuilder<Sqlite> {
    let columns = member_columns!()
        .split(", ")
        .map(|c| format!("m.{c}"))
        .collect::<Vec<_>>()
        .join(", ");
    QueryBuilder::new(format!("SELECT {columns} {from}"))
}

/// The study and the page's filters, as `AND` conditions on `m`.
fn push_filters(sql: &mut QueryBuilder<Sqlite>, id: &str, query: &MemberQuery) {
    sql.push(" AND m.study_id = ").push_bind(id.to_string());
    if let Some(status) = &query.status {
        sql.push(" AND m.status = ").push_bind(status.clone());
    }
    if let Some((bit, passed)) = query.verdict {
        sql.push(" AND m.status = 'succeeded' AND (m.passed_mask & ")
            .push_bind(1i64 << bit)
            .push(if passed { ") != 0" } else { ") = 0" });
    }
}

fn push_page(sql: &mut QueryBuilder<Sqlite>, limit: i64, offset: i64) {
    sql.push(" LIMIT ")
        .push_bind(limit)
        .push(" OFFSET ")
        .push_bind(offset);
}

/// `(a, b, …)` of binds.
fn push_list(sql: &mut QueryBuilder<Sqlite>, list: &[i64]) {
    sql.push("(");
    let mut items = sql.separated(", ");
    for i in list {
        items.push_bind(*i);
    }
    sql.push(")");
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
