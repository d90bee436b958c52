//! The PostgreSQL implementation. Many nodes share the database: a claim takes members
//! with `FOR UPDATE SKIP LOCKED`, so two claims never take the same member; leases run by
//! the database's clock (`csdlab_now_ms()`), the one every node shares; a worker's writes
//! lock the members it holds first, so that no claim or cancel changes them meanwhile.

use sqlx::{PgConnection, PgPool, Postgres, QueryBuilder};

use super::*;
use crate::db::PgDatabase;
use crate::jobs::store::postgres::insert_member_job;

#[derive(Debug, Clone)]
pub struct StudyStore {
    pool: PgPool,
}

/// Running studies a claim looks at, oldest first, when the first one's queued members are
/// all being claimed by others at that moment.
const CLAIM_STUDIES: i64 = 4;

impl StudyStore {
    pub fn new(database: &PgDatabase) -> StudyStore {
        StudyStore {
            pool: database.pool.clone(),
        }
    }

    pub async fn insert(&self, study: NewStudy<'_>, members: &[String]) -> StoreResult<StudyRow> {
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO studies (id, name, owner, status, definition, base, columns, \
             scenario_id, scenario_version, keep_traces, probes, saved_id, saved_version) \
             VALUES ($1, $2, $3, 'running', $4, $5, $6, $7, $8, $9, $10, $11, $12)",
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
            " FROM studies WHERE id = $1"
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
            " FROM studies WHERE id = $1"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub async fn list(&self, before_seq: Option<i64>, fetch: i64) -> StoreResult<Vec<StudyRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            study_columns!(),
            " FROM studies WHERE seq < $1 ORDER BY seq DESC LIMIT $2"
        ))
        .bind(before_seq.unwrap_or(i64::MAX))
        .bind(fetch)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn counts(&self, id: &str) -> StoreResult<Counts> {
        let rows: Vec<(String, i64)> = sqlx::query_as(
            "SELECT status, count(*) FROM study_members WHERE study_id = $1 GROUP BY status",
        )
        .bind(id)
        .fetch_all(&self.pool)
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

    pub async fn verdict_tally(&self, id: &str) -> StoreResult<BTreeMap<String, PassFail>> {
        let mut tally = BTreeMap::new();
        for (bit, name) in sim_core::VERDICT_NAMES.iter().enumerate() {
            let (passed, ran): (i64, i64) = sqlx::query_as(
                "SELECT count(*) FILTER (WHERE passed_mask & $1 <> 0), count(*) \
                 FROM study_members WHERE study_id = $2 AND status = 'succeeded'",
            )
            .bind(1i64 << bit)
            .bind(id)
            .fetch_one(&self.pool)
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

    pub async fn extremes(&self, id: &str) -> StoreResult<BTreeMap<String, Extreme>> {
        // DISTINCT ON keeps each name's first row in the order asked: its smallest (or
        // largest) value, the lowest index on a tie.
        let lowest: Vec<(String, f64, i64)> = sqlx::query_as(
            "SELECT DISTINCT ON (name) name, value, idx FROM study_member_values \
             WHERE study_id = $1 ORDER BY name, value, idx",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        let highest: Vec<(String, f64, i64)> = sqlx::query_as(
            "SELECT DISTINCT ON (name) name, value, idx FROM study_member_values \
             WHERE study_id = $1 ORDER BY name, value DESC, idx",
        )
        .bind(id)
        .fetch_all(&self.pool)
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

    pub async fn members(&self, id: &str, query: &MemberQuery) -> StoreResult<Vec<MemberRow>> {
        let Some((name, descending)) = &query.sort else {
            let mut sql = select_members("FROM study_members m WHERE TRUE");
            push_filters(&mut sql, id, query);
            sql.push(" ORDER BY m.idx");
            push_page(&mut sql, query.limit, query.offset);
            return Ok(sql.build_query_as().fetch_all(&self.pool).await?);
        };
        // As on SQLite: the members with the value first, along the value index, then
        // those without it by index.
        let with_value = |sql: &mut QueryBuilder<Postgres>| {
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
        let mut page: Vec<MemberRow> = sql.build_query_as().fetch_all(&self.pool).await?;
        let short = query.limit - page.len() as i64;
        if short <= 0 {
            return Ok(page);
        }
        let valued = if page.is_empty() {
            let mut count = QueryBuilder::new(format!("SELECT count(*) {VALUED}"));
            with_value(&mut count);
            count
                .build_query_scalar::<i64>()
                .fetch_one(&self.pool)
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
                .fetch_all(&self.pool)
                .await?,
        );
        Ok(page)
    }

    pub async fn members_from(
        &self,
        id: &str,
        from_idx: i64,
        limit: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            member_columns!(),
            " FROM study_members WHERE study_id = $1 AND idx >= $2 ORDER BY idx LIMIT $3"
        ))
        .bind(id)
        .bind(from_idx)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn member(&self, id: &str, idx: i64) -> StoreResult<Option<MemberRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            member_columns!(),
            " FROM study_members WHERE study_id = $1 AND idx = $2"
        ))
        .bind(id)
        .bind(idx)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub async fn link_job(&self, id: &str, idx: i64, job_id: &str) -> StoreResult<bool> {
        let updated =
            sqlx::query("UPDATE study_members SET job_id = $1 WHERE study_id = $2 AND idx = $3")
                .bind(job_id)
                .bind(id)
                .bind(idx)
                .execute(&self.pool)
                .await?;
        Ok(updated.rows_affected() == 1)
    }

    pub async fn finished(&self, id: &str) -> StoreResult<Vec<MemberRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            member_columns!(),
            " FROM study_members WHERE study_id = $1 \
             AND status IN ('succeeded', 'failed') ORDER BY idx"
        ))
        .bind(id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Each statement is atomic on its own: the members a claim takes are the ones its
    /// `FOR UPDATE SKIP LOCKED` locked, still queued when locked (READ COMMITTED re-reads
    /// a row changed meanwhile), so another node's claim at the same moment skips them
    /// and takes the next.
    pub async fn claim(
        &self,
        owner: &str,
        lease_ms: i64,
        most: i64,
        share: i64,
        crashes: Crashes<'_>,
    ) -> StoreResult<Claimed> {
        let poisoned = rescue(&self.pool, crashes)
            .await?
            .into_iter()
            .filter(|(_, status)| status == "failed")
            .map(|(study, _)| study)
            .collect();
        let studies: Vec<String> = sqlx::query_scalar(
            "SELECT s.id FROM studies s WHERE s.status = 'running' AND EXISTS ( \
             SELECT 1 FROM study_members m WHERE m.study_id = s.id AND m.status = 'queued') \
             ORDER BY s.seq LIMIT $1",
        )
        .bind(CLAIM_STUDIES)
        .fetch_all(&self.pool)
        .await?;
        for study in studies {
            let members = self.claim_in(&study, owner, lease_ms, most, share).await?;
            if !members.is_empty() {
                return Ok(Claimed { members, poisoned });
            }
        }
        Ok(Claimed {
            members: Vec::new(),
            poisoned,
        })
    }

    /// Claims in `study`: its first queued member with a crashed run alone, or else a
    /// group of those without.
    async fn claim_in(
        &self,
        study: &str,
        owner: &str,
        lease_ms: i64,
        most: i64,
        share: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        let retry = self
            .take(study, owner, lease_ms, "crashed_runs > 0", 1)
            .await?;
        if !retry.is_empty() {
            return Ok(retry);
        }
        let queued: i64 = sqlx::query_scalar(
            "SELECT count(*) FROM study_members WHERE status = 'queued' AND study_id = $1",
        )
        .bind(study)
        .fetch_one(&self.pool)
        .await?;
        let limit = (queued / share.max(1)).clamp(1, most.max(1));
        self.take(study, owner, lease_ms, "crashed_runs = 0", limit)
            .await
    }

    /// Leases to `owner` up to `limit` of the study's queued members that meet `condition`
    /// (a literal) and no other claim has locked, first by index.
    async fn take(
        &self,
        study: &str,
        owner: &str,
        lease_ms: i64,
        condition: &'static str,
        limit: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        let mut sql: QueryBuilder<Postgres> = QueryBuilder::new(format!(
            "WITH picked AS MATERIALIZED (SELECT idx AS pick FROM study_members \
             WHERE status = 'queued' AND {condition} AND study_id = "
        ));
        sql.push_bind(study.to_string())
            .push(" ORDER BY idx LIMIT ")
            .push_bind(limit)
            .push(
                " FOR UPDATE SKIP LOCKED) UPDATE study_members m SET status = 'running', \
                 attempts = m.attempts + 1, lease_owner = ",
            )
            .push_bind(owner.to_string())
            .push(", lease_expires_ms = csdlab_now_ms() + ")
            .push_bind(lease_ms)
            .push(" FROM picked WHERE m.idx = picked.pick AND m.study_id = ")
            .push_bind(study.to_string())
            .push(concat!(" RETURNING ", member_columns!()));
        let mut members: Vec<MemberRow> = sql.build_query_as().fetch_all(&self.pool).await?;
        members.sort_by_key(|m| m.idx);
        Ok(members)
    }

    /// The members `owner` holds by the claim `tokens` are of are locked first (in index
    /// order, as `cancel` locks them): until the commit, no claim takes them back and no
    /// cancel changes them, so what is written is what was held.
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
        let mut tx = self.pool.begin().await?;
        let held: std::collections::HashSet<i64> = sqlx::query_as::<_, (i64, i64)>(
            "SELECT idx, attempts FROM study_members WHERE study_id = $1 AND status = 'running' \
             AND lease_owner = $2 AND idx = ANY($3) ORDER BY idx FOR UPDATE",
        )
        .bind(study_id)
        .bind(owner)
        .bind(&named)
        .fetch_all(&mut *tx)
        .await?
        .into_iter()
        .filter(|&(idx, attempts)| tokens.holds(idx, attempts))
        .map(|(idx, _)| idx)
        .collect();
        let mut recorded = 0;
        let (mut value_idx, mut value_names, mut value_values) =
            (Vec::new(), Vec::new(), Vec::new());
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
                "UPDATE study_members SET status = $1, result = $2, passed_mask = $3, \
                 receipt = $4, duration_s = $5, job_id = $6, lease_owner = NULL, \
                 lease_expires_ms = NULL WHERE study_id = $7 AND idx = $8",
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
            for (name, value) in sortable_values(finished.result) {
                value_idx.push(*idx);
                value_names.push(name);
                value_values.push(value);
            }
            recorded += 1;
        }
        if !value_idx.is_empty() {
            sqlx::query(
                "INSERT INTO study_member_values (study_id, idx, name, value) \
                 SELECT $1, * FROM unnest($2::BIGINT[], $3::TEXT[], $4::DOUBLE PRECISION[])",
            )
            .bind(study_id)
            .bind(&value_idx)
            .bind(&value_names)
            .bind(&value_values)
            .execute(&mut *tx)
            .await?;
        }
        let held_of = |list: &[i64]| -> Vec<i64> {
            list.iter().copied().filter(|i| held.contains(i)).collect()
        };
        let renew = held_of(leases.running);
        if !renew.is_empty() {
            sqlx::query(
                "UPDATE study_members SET lease_expires_ms = csdlab_now_ms() + $1 \
                 WHERE study_id = $2 AND idx = ANY($3)",
            )
            .bind(leases.lease_ms)
            .bind(study_id)
            .bind(&renew)
            .execute(&mut *tx)
            .await?;
        }
        // Never started: back as if never claimed. Interrupted (a shutdown): back, with the
        // attempt counted.
        for (list, sql) in [
            (
                held_of(leases.unstarted),
                "UPDATE study_members SET status = 'queued', lease_owner = NULL, \
                 lease_expires_ms = NULL, attempts = attempts - 1 \
                 WHERE study_id = $1 AND idx = ANY($2)",
            ),
            (
                held_of(leases.interrupted),
                "UPDATE study_members SET status = 'queued', lease_owner = NULL, \
                 lease_expires_ms = NULL WHERE study_id = $1 AND idx = ANY($2)",
            ),
        ] {
            if list.is_empty() {
                continue;
            }
            sqlx::query(sql)
                .bind(study_id)
                .bind(&list)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(Settled {
            held: held.len() == named.len(),
            recorded,
        })
    }

    pub async fn unfinished(&self, id: &str) -> StoreResult<bool> {
        Ok(sqlx::query_scalar(
            "SELECT EXISTS (SELECT 1 FROM study_members WHERE study_id = $1 \
             AND status IN ('queued', 'running'))",
        )
        .bind(id)
        .fetch_one(&self.pool)
        .await?)
    }

    pub async fn last_round(&self, id: &str) -> StoreResult<i64> {
        Ok(sqlx::query_scalar(
            "SELECT coalesce(max(round), 0) FROM study_members WHERE study_id = $1",
        )
        .bind(id)
        .fetch_one(&self.pool)
        .await?)
    }

    /// The study's row is locked first (`FOR NO KEY UPDATE`: the members' and kept jobs'
    /// references to it still go in), so two nodes adding a round to the same study take
    /// turns, and the second reads the first's members (each statement of a READ
    /// COMMITTED transaction reads what was committed before it).
    pub async fn add_round(
        &self,
        id: &str,
        round: i64,
        finished: usize,
        members: &[String],
    ) -> StoreResult<bool> {
        let mut tx = self.pool.begin().await?;
        let study: Option<i32> =
            sqlx::query_scalar("SELECT 1 FROM studies WHERE id = $1 FOR NO KEY UPDATE")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
        if study.is_none() {
            return Ok(false);
        }
        let (last, done, open, next_idx): (i64, i64, i64, i64) = sqlx::query_as(
            "SELECT coalesce(max(round), 0), \
             count(*) FILTER (WHERE status IN ('succeeded', 'failed')), \
             count(*) FILTER (WHERE status IN ('queued', 'running')), \
             coalesce(max(idx) + 1, 0) FROM study_members WHERE study_id = $1",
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

    pub async fn complete(&self, id: &str, boundary: Option<&str>) -> StoreResult<bool> {
        Ok(sqlx::query(
            "UPDATE studies SET status = 'succeeded', boundary = $1, finished_at = csdlab_now() \
             WHERE id = $2 AND status = 'running'",
        )
        .bind(boundary)
        .bind(id)
        .execute(&self.pool)
        .await?
        .rows_affected()
            > 0)
    }

    /// The unfinished members are locked in index order before they change, as `settle`
    /// locks them, so that the two cannot deadlock.
    pub async fn cancel(&self, id: &str) -> StoreResult<bool> {
        let mut tx = self.pool.begin().await?;
        let cancelled = sqlx::query(
            "UPDATE studies SET status = 'cancelled', finished_at = csdlab_now() \
             WHERE id = $1 AND status = 'running'",
        )
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected()
            > 0;
        if cancelled {
            sqlx::query(
                "WITH open AS MATERIALIZED (SELECT idx AS pick FROM study_members \
                 WHERE study_id = $1 AND status IN ('queued', 'running') ORDER BY idx FOR UPDATE) \
                 UPDATE study_members m SET status = 'cancelled', lease_owner = NULL, \
                 lease_expires_ms = NULL FROM open WHERE m.study_id = $1 AND m.idx = open.pick \
                 AND m.status IN ('queued', 'running')",
            )
            .bind(id)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(cancelled)
    }

    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        Ok(sqlx::query("DELETE FROM studies WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
            .await?
            .rows_affected()
            > 0)
    }

    /// Only the members whose lease ran out: another node's live members are its own.
    pub async fn recover_running(&self, crashes: Crashes<'_>) -> StoreResult<(u64, u64)> {
        let rescued = rescue(&self.pool, crashes).await?;
        let failed = rescued.iter().filter(|(_, s)| s == "failed").count() as u64;
        Ok((rescued.len() as u64 - failed, failed))
    }

    pub async fn stalled(&self) -> StoreResult<Vec<String>> {
        Ok(sqlx::query_scalar(
            "SELECT id FROM studies s WHERE status = 'running' AND NOT EXISTS ( \
             SELECT 1 FROM study_members m WHERE m.study_id = s.id \
             AND m.status IN ('queued', 'running'))",
        )
        .fetch_all(&self.pool)
        .await?)
    }
}

/// Takes back the members whose lease ran out by the database's clock: each counts a
/// crashed run and is queued again, or fails at `crashes.max`. A member another node is
/// taking back (or settling) at the same moment is locked, and skipped: it is counted
/// once. (study, the member's new status) of each.
async fn rescue(pool: &PgPool, crashes: Crashes<'_>) -> StoreResult<Vec<(String, String)>> {
    Ok(sqlx::query_as(
        "WITH expired AS MATERIALIZED (SELECT study_id AS s, idx AS i FROM study_members \
         WHERE status = 'running' AND lease_expires_ms < csdlab_now_ms() \
         FOR UPDATE SKIP LOCKED) \
         UPDATE study_members m SET \
         status = CASE WHEN m.crashed_runs + 1 >= $1 THEN 'failed' ELSE 'queued' END, \
         result = CASE WHEN m.crashed_runs + 1 >= $1 THEN $2 ELSE m.result END, \
         crashed_runs = m.crashed_runs + 1, lease_owner = NULL, lease_expires_ms = NULL \
         FROM expired WHERE m.study_id = expired.s AND m.idx = expired.i \
         AND m.status = 'running' RETURNING m.study_id, m.status",
    )
    .bind(crashes.max)
    .bind(crashes.result())
    .fetch_all(pool)
    .await?)
}

/// `SELECT` of a member's columns `from` (which ends in a `WHERE`).
fn select_members(from: &str) -> QueryBuilder<Postgres> {
    let columns = member_columns!()
        .split(", ")
        .map(|c| format!("m.{c}"))
        .collect::<Vec<_>>()
        .join(", ");
    QueryBuilder::new(format!("SELECT {columns} {from}"))
}

/// The study and the page's filters, as `AND` conditions on `m`.
fn push_filters(sql: &mut QueryBuilder<Postgres>, id: &str, query: &MemberQuery) {
    sql.push(" AND m.study_id = ").push_bind(id.to_string());
    if let Some(status) = &query.status {
        sql.push(" AND m.status = ").push_bind(status.clone());
    }
    if let Some((bit, passed)) = query.verdict {
        sql.push(" AND m.status = 'succeeded' AND (m.passed_mask & ")
            .push_bind(1i64 << bit)
            .push(if passed { ") <> 0" } else { ") = 0" });
    }
}

fn push_page(sql: &mut QueryBuilder<Postgres>, limit: i64, offset: i64) {
    sql.push(" LIMIT ")
        .push_bind(limit)
        .push(" OFFSET ")
        .push_bind(offset);
}

/// Inserts `members` (JSON lists of values) as round `round`, numbered from `first_idx`,
/// in one statement.
async fn insert_members(
    tx: &mut PgConnection,
    id: &str,
    round: i64,
    first_idx: i64,
    members: &[String],
) -> sqlx::Result<()> {
    if members.is_empty() {
        return Ok(());
    }
    sqlx::query(
        "INSERT INTO study_members (study_id, idx, round, parameters, status) \
         SELECT $1, $2 + n - 1, $3, parameters, 'queued' \
         FROM unnest($4::TEXT[]) WITH ORDINALITY AS t (parameters, n)",
    )
    .bind(id)
    .bind(first_idx)
    .bind(round)
    .bind(members)
    .execute(&mut *tx)
    .await?;
    Ok(())
}
