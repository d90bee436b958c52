//! Studies as the API and the workers see them: created whole or not at all, read with
//! their counts and extremes, listed, cancelled, deleted; their members paged and tabled.

use serde_json::Value;
use sim_core::FieldError;

use super::boundary;
use super::definition::{Base, Design, StudyDefinition, StudyPlan};
use super::design::{Expansion, Member, expand};
use super::events::{StudyEvent, StudyEvents};
use super::local::probe_scenarios;
use super::members::{base_document, check_members, check_paths, resolved};
use super::model::{
    FromSaved, MemberItem, MemberPage, SavedRef, StudyPage, StudyResource, StudySummary,
};
use super::runner::StudyRunner;
use super::store::{MemberQuery, MemberRow, NewStudy, StudyRow, StudyStore, values_text};
use crate::accounts::model::Forbidden;
use crate::accounts::{Principal, Role};
use crate::archive::{ArchiveError, ArchiveService};
use crate::audit::Audit;
use crate::db::StoreError;
use crate::input::stored_json;
use crate::jobs::admission::Limits;
use crate::pagination::PageRequest;
use crate::work::Wake;

#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("there is no study {0}")]
    NotFound(String),
    #[error("the study definition has invalid fields")]
    Invalid(Vec<FieldError>),
    #[error("study {0} has already finished; it cannot be cancelled")]
    AlreadyFinished(String),
    #[error("study {study} has no member {member}")]
    MemberNotFound { study: String, member: i64 },
    #[error("member {member} of study {study} is {status}; it can be re-run once it has finished")]
    MemberNotFinished {
        study: String,
        member: i64,
        status: String,
    },
    #[error("member {member} of study {study} cannot be re-run: {reason}")]
    MemberNotRunnable {
        study: String,
        member: i64,
        reason: String,
    },
    #[error(transparent)]
    Job(#[from] crate::jobs::JobError),
    #[error(transparent)]
    Forbidden(#[from] Forbidden),
    #[error(transparent)]
    Archive(#[from] ArchiveError),
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl From<Vec<FieldError>> for StudyError {
    fn from(errors: Vec<FieldError>) -> Self {
        StudyError::Invalid(errors)
    }
}

/// What bounds a study, besides the per-run limits every member passes.
#[derive(Debug, Clone, Copy)]
pub struct StudyLimits {
    pub max_members: u32,
    /// A boundary search's probes per round when the definition gives none: the workers.
    pub default_probes: u32,
}

#[derive(Clone)]
pub struct StudyService {
    store: StudyStore,
    runner: StudyRunner,
    events: StudyEvents,
    archive: ArchiveService,
    audit: Audit,
    limits: Limits,
    study_limits: StudyLimits,
    wake: Wake,
}

/// A study's columns, its first members, and a boundary search's probes per round.
type FirstMembers = (Vec<String>, Vec<Member>, Option<u32>);

/// A definition checked whole, ready to store.
struct Checked {
    definition: StudyDefinition,
    plan: StudyPlan,
    /// The resolved base, and the archived scenario and version it came from.
    base: Value,
    archived: Option<(String, i64)>,
    columns: Vec<String>,
    members: Vec<Member>,
    probes: Option<u32>,
}

/// A study's first members as stored: JSON lists of values in column order.
fn stored_members(members: &[Member]) -> Vec<String> {
    members.iter().map(|m| values_text(&m.values)).collect()
}

impl StudyService {
    /// The service over the runner's store, events and wake handle.
    pub fn new(
        runner: StudyRunner,
        archive: ArchiveService,
        audit: Audit,
        limits: Limits,
        study_limits: StudyLimits,
    ) -> StudyService {
        StudyService {
            store: runner.store().clone(),
            events: runner.events().clone(),
            wake: runner.wake().clone(),
            runner,
            archive,
            audit,
            limits,
            study_limits,
        }
    }

    /// Checks the definition, expands and validates every member, and stores the study
    /// and its members in one transaction; nothing is stored if anything fails. `body` is
    /// a definition, or `{"saved": {"id", "version"}, "name"}`: a saved study.
    pub async fn create(&self, principal: &Principal, body: Value) -> Result<StudyRow, StudyError> {
        principal.require(Role::Editor, "creating a study")?;
        let (definition, saved) = match body.get("saved") {
            Some(_) => self.saved_definition(principal, body).await?,
            None => (body, None),
        };
        let mut definition = definition;
        super::definition::read_base_recordings(&mut definition)?;
        let text = definition.to_string();
        let checked = self.check(principal, definition).await?;
        let id = uuid::Uuid::now_v7().to_string();
        let base_text = checked.base.to_string();
        let columns_text = serde_json::to_string(&checked.columns).expect("paths serialise");
        let keep = match checked.plan.keep_traces {
            super::definition::KeepTraces::None => "none",
            super::definition::KeepTraces::Failed => "failed",
            super::definition::KeepTraces::All => "all",
        };
        let row = self
            .store
            .insert(
                NewStudy {
                    id: &id,
                    name: &checked.plan.name,
                    owner: &principal.user,
                    definition: &text,
                    base: &base_text,
                    columns: &columns_text,
                    scenario_id: checked.archived.as_ref().map(|(id, _)| id.as_str()),
                    scenario_version: checked.archived.as_ref().map(|(_, v)| *v),
                    keep_traces: keep,
                    probes: checked.probes,
                    saved: saved.as_ref().map(|(id, v)| (id.as_str(), *v)),
                },
                &stored_members(&checked.members),
            )
            .await?;
        tracing::info!(study = %id, members = checked.members.len(), "study created");
        self.wake.wake();
        self.audit
            .record(
                principal,
                "study.create",
                Some(&id),
                Some(&checked.plan.name),
            )
            .await?;
        Ok(row)
    }

    /// The definition a saved study holds, named, and the saved study's id and version.
    async fn saved_definition(
        &self,
        principal: &Principal,
        body: Value,
    ) -> Result<(Value, Option<(String, i64)>), StudyError> {
        let request: FromSaved = crate::input::from_value(body).map_err(|error| vec![error])?;
        let (mut definition, version, name) = self
            .archive
            .saved_study(principal, &request.saved.id, request.saved.version)
            .await?;
        if let Some(object) = definition.as_object_mut() {
            object.insert("name".into(), Value::String(request.name.unwrap_or(name)));
        }
        Ok((definition, Some((request.saved.id, version))))
    }

    /// Everything `create` checks, nothing stored.
    async fn check(&self, principal: &Principal, definition: Value) -> Result<Checked, StudyError> {
        let definition: StudyDefinition =
            crate::input::from_value(definition).map_err(|error| vec![error])?;
        let plan = definition.clone().check()?;
        let (base, archived) = self.base(principal, &plan).await?;
        check_paths(&plan, &base)?;
        let (columns, members, probes) = self.first_members(&plan, &base)?;
        Ok(Checked {
            definition,
            plan,
            base,
            archived,
            columns,
            members,
            probes,
        })
    }

    /// A study definition to save in the archive, checked as [`StudyService::create`]
    /// checks one (an archived base resolved, every member expanded and validated) but not
    /// stored: its canonical JSON, without `name` (the archive's names it), or its
    /// problems, named relative to the definition.
    pub async fn check_saved(
        &self,
        principal: &Principal,
        mut definition: Value,
    ) -> Result<Result<String, Vec<FieldError>>, StudyError> {
        let Some(object) = definition.as_object_mut() else {
            let error = FieldError::new("study", "must be a study definition: a JSON object");
            return Ok(Err(vec![error]));
        };
        if object.contains_key("name") {
            let error = FieldError::new(
                "name",
                "a saved study is named by its archive entry: leave `name` out of `study`",
            );
            return Ok(Err(vec![error]));
        }
        object.insert("name".into(), Value::String("saved study".into()));
        match self.check(principal, definition).await {
            Ok(checked) => {
                let mut canonical =
                    serde_json::to_value(&checked.definition).expect("a definition serialises");
                if let Some(object) = canonical.as_object_mut() {
                    object.remove("name");
                }
                Ok(Ok(canonical.to_string()))
            }
            Err(StudyError::Invalid(errors))
            | Err(StudyError::Archive(ArchiveError::Invalid(errors))) => Ok(Err(errors)),
            Err(error) => Err(error),
        }
    }

    /// The resolved base, and the archived scenario and version it came from.
    async fn base(
        &self,
        principal: &Principal,
        plan: &StudyPlan,
    ) -> Result<(Value, Option<(String, i64)>), StudyError> {
        match &plan.base {
            Base::Archived {
                scenario_id,
                version,
            } => {
                let (valid, version) = self
                    .archive
                    .resolve_for_job(principal, scenario_id, *version)
                    .await
                    .map_err(|error| match error {
                        ArchiveError::Invalid(errors) => {
                            let mut c = sim_core::Checker::new();
                            c.at("base").extend(errors);
                            StudyError::Invalid(c.into_result(()).unwrap_err())
                        }
                        error => error.into(),
                    })?;
                Ok((resolved(&valid), Some((scenario_id.clone(), version))))
            }
            base => Ok((base_document(base)?, None)),
        }
    }

    /// The study's columns, its first members (all of them but for a boundary search,
    /// whose later rounds follow from the first), and a boundary's probes per round.
    fn first_members(&self, plan: &StudyPlan, base: &Value) -> Result<FirstMembers, StudyError> {
        let max = self.study_limits.max_members;
        if let Design::Boundary(spec) = &plan.design {
            let probes = spec
                .probes
                .unwrap_or(self.study_limits.default_probes)
                .max(1);
            let columns = boundary::columns(spec);
            let round = boundary::next_round(spec, probes, max, &[]);
            let expansion = Expansion {
                members: round
                    .members
                    .into_iter()
                    .enumerate()
                    .map(|(index, values)| Member {
                        index: index as u32,
                        values,
                    })
                    .collect(),
                columns,
            };
            // As `csdlab study`: probes that do not validate fail the verdict when they
            // run; a first round of which none validates is refused.
            if probe_scenarios(base, &expansion).iter().all(Result::is_err) {
                check_members(base, &expansion, Some(&self.limits))?;
            }
            return Ok((expansion.columns, expansion.members, Some(probes)));
        }
        let expansion = expand(plan, max)?;
        let scenarios = check_members(base, &expansion, Some(&self.limits))?;
        // A study may cost what the whole job queue may hold, and no more.
        let steps: f64 = scenarios
            .iter()
            .map(|s| s.steps(sim_core::Analysis::Transient) as f64)
            .sum();
        let cap = self.limits.queue.steps;
        if steps > cap as f64 {
            return Err(StudyError::Invalid(vec![FieldError::new(
                "design",
                format!(
                    "its {} members run {steps:.3e} simulation steps in all; this server runs \
                     at most {cap:.3e} in one study (--max-queued-steps): fewer members, \
                     shorter runs or a larger step",
                    scenarios.len()
                ),
            )]));
        }
        Ok((expansion.columns, expansion.members, None))
    }

    /// On start, before the workers: interrupted members back in the queue, stalled
    /// boundary searches moved on.
    pub async fn recover_interrupted(&self) -> Result<(), StudyError> {
        Ok(self.runner.recover().await?)
    }

    pub async fn row(&self, id: &str) -> Result<StudyRow, StudyError> {
        self.store
            .get(id)
            .await?
            .ok_or_else(|| StudyError::NotFound(id.to_string()))
    }

    /// The study with its counts, verdict tallies, extremes and boundary.
    pub async fn get(&self, id: &str) -> Result<StudyResource, StudyError> {
        let row = self.row(id).await?;
        let counts = self.store.counts(id).await?;
        let finished = counts.succeeded + counts.failed + counts.cancelled;
        let total = row.members_total as u64;
        Ok(StudyResource {
            progress: if total == 0 {
                0.0
            } else {
                finished as f64 / total as f64
            },
            members_total: total,
            counts,
            verdicts: self.store.verdict_tally(id).await?,
            extremes: self.store.extremes(id).await?,
            boundary: row
                .boundary
                .as_deref()
                .and_then(|b| serde_json::from_str(b).ok()),
            columns: row.columns(),
            keep_traces: row.keep_traces,
            scenario_id: row.scenario_id,
            scenario_version: row.scenario_version,
            saved: row.saved_id.map(|id| SavedRef {
                id,
                version: row.saved_version,
            }),
            definition: stored_json(&row.definition),
            created_at: row.created_at,
            finished_at: row.finished_at,
            id: row.id,
            name: row.name,
            owner: row.owner,
            status: row.status,
        })
    }

    pub fn subscribe(&self) -> tokio::sync::broadcast::Receiver<String> {
        self.events.subscribe()
    }

    /// What a study's SSE event says of it now; `None` once it is deleted.
    pub async fn event(&self, id: &str) -> Result<Option<StudyEvent>, StudyError> {
        let Some(row) = self.store.get(id).await? else {
            return Ok(None);
        };
        let counts = self.store.counts(id).await?;
        let finished = counts.succeeded + counts.failed + counts.cancelled;
        let total = row.members_total as u64;
        Ok(Some(StudyEvent {
            id: row.id,
            status: row.status,
            progress: if total == 0 {
                0.0
            } else {
                finished as f64 / total as f64
            },
            members_total: total,
            counts,
        }))
    }

    pub async fn list(&self, page: PageRequest) -> Result<StudyPage, StudyError> {
        let mut rows = self.store.list(page.cursor, page.fetch()).await?;
        let next_cursor = page.next_cursor(&mut rows, |row| row.seq);
        Ok(StudyPage {
            items: rows.iter().map(StudySummary::from).collect(),
            next_cursor,
        })
    }

    pub async fn members(&self, id: &str, query: MemberQuery) -> Result<MemberPage, StudyError> {
        let row = self.row(id).await?;
        let columns = row.columns();
        let mut rows = self.store.members(id, &query).await?;
        let limit = (query.limit - 1) as usize;
        let next_cursor = (rows.len() > limit).then(|| {
            rows.truncate(limit);
            (query.offset + limit as i64).to_string()
        });
        Ok(MemberPage {
            items: rows.iter().map(|r| MemberItem::new(&columns, r)).collect(),
            next_cursor,
        })
    }

    /// Members in index order from `from_idx`, for the CSV table.
    pub async fn members_from(
        &self,
        id: &str,
        from_idx: i64,
        limit: i64,
    ) -> Result<Vec<MemberRow>, StudyError> {
        Ok(self.store.members_from(id, from_idx, limit).await?)
    }

    /// Cancels the study: its unfinished members will not run (running ones are stopped
    /// by their workers, whose lease it takes).
    pub async fn cancel(&self, principal: &Principal, id: &str) -> Result<StudyRow, StudyError> {
        let row = self.row(id).await?;
        require_owner(principal, &row, "cancelling")?;
        if !self.store.cancel(id).await? {
            return Err(StudyError::AlreadyFinished(id.to_string()));
        }
        self.events.changed(id);
        self.audit
            .record(principal, "study.cancel", Some(id), None)
            .await?;
        self.row(id).await
    }

    /// Re-runs a finished member with its trace, as a new normal job of `principal`'s
    /// (editors): the member's `job_id` becomes the new job's, and the job says which
    /// member it re-runs. The job is queued first and linked after, so a failure between
    /// the two leaves a listed job that is not linked, never a link to no job.
    pub async fn rerun(
        &self,
        principal: &Principal,
        jobs: &crate::jobs::JobService,
        id: &str,
        member: i64,
    ) -> Result<crate::jobs::model::JobRow, StudyError> {
        principal.require(Role::Editor, "re-running a study member")?;
        let study = self.row(id).await?;
        let row =
            self.store
                .member(id, member)
                .await?
                .ok_or_else(|| StudyError::MemberNotFound {
                    study: id.to_string(),
                    member,
                })?;
        if !matches!(row.status.as_str(), "succeeded" | "failed") {
            return Err(StudyError::MemberNotFinished {
                study: id.to_string(),
                member,
                status: row.status,
            });
        }
        let base: Value = serde_json::from_str(&study.base).unwrap_or(Value::Null);
        let valid =
            super::members::scenario(&base, &study.columns(), &row.values()).map_err(|errors| {
                let problems: Vec<String> = errors.iter().map(ToString::to_string).collect();
                StudyError::MemberNotRunnable {
                    study: id.to_string(),
                    member,
                    reason: format!("its scenario is invalid: {}", problems.join("; ")),
                }
            })?;
        let label = format!("{} · member {member} (re-run)", study.name);
        let job = jobs
            .submit_rerun(principal, &valid, &label, id, member)
            .await?;
        if !self.store.link_job(id, member, &job.id).await? {
            tracing::warn!(study = %id, member, job = %job.id, "the member went before its re-run was linked");
        }
        self.events.changed(id);
        self.audit
            .record(
                principal,
                "study.member.rerun",
                Some(id),
                Some(&format!("member {member} → job {}", job.id)),
            )
            .await?;
        Ok(job)
    }

    pub async fn delete(&self, principal: &Principal, id: &str) -> Result<(), StudyError> {
        let row = self.row(id).await?;
        require_owner(principal, &row, "deleting")?;
        if !self.store.delete(id).await? {
            return Err(StudyError::NotFound(id.to_string()));
        }
        self.events.changed(id);
        self.audit
            .record(principal, "study.delete", Some(id), None)
            .await?;
        Ok(())
    }
}

fn require_owner(principal: &Principal, study: &StudyRow, to: &str) -> Result<(), Forbidden> {
    if study.owner.eq_ignore_ascii_case(&principal.user) || principal.is_admin() {
        Ok(())
    } else {
        Err(Forbidden(format!(
            "{to} study {} is for its owner ({}) or an admin",
            study.id, study.owner
        )))
    }
}
