//! The rules of the archive: unique names, immutable versions, a `PUT` that changes
//! nothing makes none, imports all or nothing, and which version a job runs.

use sim_core::{FieldError, ValidScenario};

use super::diff;
use super::model::{
    Access, Archived, Change, Draft, Kind, Level, NewVersion, ScenarioList, ScenarioRow,
    VersionRow, Visibility,
};
use super::store::{ArchiveStore, Write};
use super::transfer::ExportFile;
use crate::accounts::model::Forbidden;
use crate::accounts::{AccountService, Principal, Role};
use crate::audit::Audit;
use crate::db::StoreError;

#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    #[error("there is no archived scenario {0}")]
    NotFound(String),
    #[error("scenario {id} has no version {asked}; its versions are 1 to {latest}")]
    NoVersion {
        id: String,
        asked: String,
        latest: i64,
    },
    #[error(
        "the archive already has a scenario named {other_name:?} (id {other}), which {name:?} \
         clashes with: names are unique ignoring case, Unicode form and look-alike letters; \
         choose another name or update that scenario"
    )]
    NameTaken {
        name: String,
        other: String,
        other_name: String,
    },
    #[error(
        "the archive already has a scenario named {other_name:?} (id {other}), which {name:?} \
         clashes with; import it under another name with ?rename=NEW%20NAME"
    )]
    ImportNameTaken {
        name: String,
        other: String,
        other_name: String,
    },
    #[error("the request has invalid fields")]
    Invalid(Vec<FieldError>),
    #[error(transparent)]
    Forbidden(#[from] Forbidden),
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// What `principal` may do with a scenario they can see, if they can see it at all.
fn level(
    principal: &Principal,
    row: &ScenarioRow,
    grants: &[super::model::Grant],
) -> Option<Level> {
    let owns = row
        .owner
        .as_deref()
        .is_some_and(|owner| owner.eq_ignore_ascii_case(&principal.user));
    if owns || principal.is_admin() {
        return Some(Level::Manage);
    }
    let granted = grants
        .iter()
        .find(|g| g.user.eq_ignore_ascii_case(&principal.user))
        .map(|g| g.level);
    match (granted, row.visibility) {
        (Some(level), _) => Some(level),
        (None, Visibility::Team) => Some(Level::Read),
        (None, Visibility::Private) => None,
    }
}

/// Ok if `archived` allows `principal` to act at `needed`: the level, and the editor role
/// for anything beyond reading.
fn require(
    principal: &Principal,
    archived: &Archived,
    needed: Level,
    to: &str,
) -> Result<(), Forbidden> {
    if needed > Level::Read {
        principal.require(Role::Editor, to)?;
    }
    if archived.level < needed {
        return Err(Forbidden(format!(
            "{to} needs {} access to scenario {}; {} has {}",
            needed.as_str(),
            archived.row.id,
            principal.user,
            archived.level.as_str()
        )));
    }
    Ok(())
}

/// One field's problem.
fn invalid(field: &str, message: String) -> ArchiveError {
    ArchiveError::Invalid(vec![FieldError::new(field, message)])
}

/// A write's answer: the version written, and whether it is new.
pub struct Written {
    pub version: VersionRow,
    /// False when a `PUT` changed nothing and made no new version.
    pub changed: bool,
}

#[derive(Debug, Clone)]
pub struct ArchiveService {
    store: ArchiveStore,
    accounts: AccountService,
    audit: Audit,
}

/// The fields two resolved scenario documents (JSON text) differ in.
pub fn diff_documents(a: &str, b: &str) -> Result<Vec<Change>, ArchiveError> {
    diff::changes(a, b).map_err(|error| {
        StoreError::Corrupt(format!("a stored scenario is not JSON: {error}")).into()
    })
}

impl ArchiveService {
    pub fn new(store: ArchiveStore, accounts: AccountService, audit: Audit) -> ArchiveService {
        ArchiveService {
            store,
            accounts,
            audit,
        }
    }

    /// Scenario `id` as `principal` sees it; not found if they may not read it.
    pub async fn find(&self, principal: &Principal, id: &str) -> Result<Archived, ArchiveError> {
        let missing = || ArchiveError::NotFound(id.to_string());
        let row = self.store.get(id).await?.ok_or_else(missing)?;
        let grants = self.store.grants(id).await?;
        let level = level(principal, &row, &grants).ok_or_else(missing)?;
        Ok(Archived { row, grants, level })
    }

    /// Archives a new scenario as version 1, owned by `principal`.
    pub async fn create(
        &self,
        principal: &Principal,
        draft: Draft,
    ) -> Result<(VersionRow, Archived), ArchiveError> {
        principal.require(Role::Editor, "archiving a scenario")?;
        let id = uuid::Uuid::now_v7().to_string();
        let version = NewVersion {
            version: 1,
            metadata: draft.metadata,
            scenario: draft.scenario,
            original_author: None,
            original_created_at: None,
        };
        match self
            .store
            .create(
                &id,
                &principal.user,
                draft.kind,
                std::slice::from_ref(&version),
            )
            .await?
        {
            Write::Done { latest } => {
                tracing::info!(scenario = %id, name = %latest.name, "scenario archived");
                self.audit
                    .record(principal, "scenario.create", Some(&id), Some(&latest.name))
                    .await?;
                Ok((latest, self.find(principal, &id).await?))
            }
            Write::NameTaken { other, other_name } => Err(ArchiveError::NameTaken {
                name: version.metadata.name,
                other,
                other_name,
            }),
            Write::NotFound | Write::Unchanged { .. } => {
                Err(StoreError::Corrupt("a new scenario was not created".to_string()).into())
            }
        }
    }

    /// Writes a new version of scenario `id`, unless it would equal the latest one.
    pub async fn update(
        &self,
        principal: &Principal,
        id: &str,
        draft: Draft,
    ) -> Result<(Written, Archived), ArchiveError> {
        let archived = self.find(principal, id).await?;
        require(principal, &archived, Level::Edit, "writing a version")?;
        if draft.kind != archived.row.kind {
            let (field, message) = match archived.row.kind {
                Kind::Study => (
                    "study",
                    format!("{id} is a saved study: send its new definition as `study`"),
                ),
                Kind::Scenario => (
                    "scenario",
                    format!("{id} is a scenario: send its new document as `scenario`"),
                ),
            };
            return Err(ArchiveError::Invalid(vec![FieldError::new(field, message)]));
        }
        if draft.metadata.name != archived.row.name {
            require(principal, &archived, Level::Manage, "renaming a scenario")?;
        }
        let written = match self
            .store
            .update(id, &draft.metadata, &draft.scenario)
            .await?
        {
            Write::Done { latest } => {
                tracing::info!(scenario = %id, version = latest.version, "scenario version archived");
                let version = latest.version.to_string();
                self.audit
                    .record(principal, "scenario.update", Some(id), Some(&version))
                    .await?;
                Written {
                    version: latest,
                    changed: true,
                }
            }
            Write::Unchanged { latest } => Written {
                version: latest,
                changed: false,
            },
            Write::NameTaken { other, other_name } => {
                return Err(ArchiveError::NameTaken {
                    name: draft.metadata.name,
                    other,
                    other_name,
                });
            }
            Write::NotFound => return Err(ArchiveError::NotFound(id.to_string())),
        };
        Ok((written, self.find(principal, id).await?))
    }

    /// Replaces who may see and change scenario `id`: `manage` access.
    pub async fn set_access(
        &self,
        principal: &Principal,
        id: &str,
        access: Access,
    ) -> Result<Archived, ArchiveError> {
        let archived = self.find(principal, id).await?;
        require(principal, &archived, Level::Manage, "sharing a scenario")?;
        access.check().map_err(ArchiveError::Invalid)?;
        let mut c = sim_core::Checker::new();
        for (i, grant) in access.grants.iter().enumerate() {
            if !self.accounts.exists(&grant.user).await? {
                c.at("grants")
                    .index(i)
                    .push("user", format!("there is no user {:?}", grant.user));
            }
        }
        c.into_result(()).map_err(ArchiveError::Invalid)?;
        self.store.set_access(id, &access).await?;
        let detail = serde_json::to_string(&access).expect("access serialises");
        self.audit
            .record(principal, "scenario.access", Some(id), Some(&detail))
            .await?;
        self.find(principal, id).await
    }

    /// A page of the scenarios `principal` may read, most recently changed first, and the
    /// next page's cursor.
    pub async fn list(
        &self,
        principal: &Principal,
        query: &ScenarioList,
    ) -> Result<(Vec<ScenarioRow>, Option<String>), ArchiveError> {
        let page = query.page;
        let reader = (!principal.is_admin()).then_some(principal.user.as_str());
        let mut rows = self
            .store
            .list(
                reader,
                query.kind,
                query.text.as_deref(),
                query.tag.as_deref(),
                page.cursor,
                page.fetch(),
            )
            .await?;
        let next_cursor = page.next_cursor(&mut rows, |row| row.touched);
        Ok((rows, next_cursor))
    }

    /// Version `version` (as written in a path; `None`: the latest) of scenario `id`,
    /// with the scenario's latest version number.
    pub async fn version(
        &self,
        principal: &Principal,
        id: &str,
        version: Option<&str>,
    ) -> Result<(VersionRow, Archived), ArchiveError> {
        let archived = self.find(principal, id).await?;
        let latest = archived.row.latest_version;
        let missing = || ArchiveError::NoVersion {
            id: id.to_string(),
            asked: version.map_or_else(|| latest.to_string(), str::to_string),
            latest,
        };
        let number = match version {
            Some(version) => version.parse::<i64>().map_err(|_| missing())?,
            None => latest,
        };
        let row = self.store.version(id, number).await?.ok_or_else(missing)?;
        Ok((row, archived))
    }

    /// The history of scenario `id`, newest first.
    pub async fn versions(
        &self,
        principal: &Principal,
        id: &str,
    ) -> Result<Vec<VersionRow>, ArchiveError> {
        self.find(principal, id).await?;
        Ok(self.store.versions(id).await?)
    }

    /// Every field that differs between versions `a` and `b` of scenario `id`.
    pub async fn diff_versions(
        &self,
        principal: &Principal,
        id: &str,
        a: &str,
        b: &str,
    ) -> Result<Vec<Change>, ArchiveError> {
        let (a, _) = self.version(principal, id, Some(a)).await?;
        let (b, _) = self.version(principal, id, Some(b)).await?;
        diff_documents(&a.scenario, &b.scenario)
    }

    /// Deletes scenario `id` and its versions; jobs that ran it keep what they ran.
    pub async fn delete(&self, principal: &Principal, id: &str) -> Result<(), ArchiveError> {
        let archived = self.find(principal, id).await?;
        require(principal, &archived, Level::Manage, "deleting a scenario")?;
        if !self.store.delete(id).await? {
            return Err(ArchiveError::NotFound(id.to_string()));
        }
        tracing::info!(scenario = %id, "scenario deleted");
        self.audit
            .record(
                principal,
                "scenario.delete",
                Some(id),
                Some(&archived.row.name),
            )
            .await?;
        Ok(())
    }

    /// Scenario `id` with its whole history, and a file name made of its name.
    pub async fn export(
        &self,
        principal: &Principal,
        id: &str,
    ) -> Result<(ExportFile, String), ArchiveError> {
        let scenario = self.find(principal, id).await?.row;
        let mut versions = self.store.versions(id).await?;
        versions.reverse();
        let file_name = super::transfer::file_name(&scenario.name);
        Ok((ExportFile::new(scenario, versions), file_name))
    }

    /// Stores an imported history under a new id, owned by `principal`: all of it or
    /// nothing.
    pub async fn import(
        &self,
        principal: &Principal,
        kind: Kind,
        versions: Vec<NewVersion>,
    ) -> Result<(VersionRow, Archived), ArchiveError> {
        principal.require(Role::Editor, "importing a scenario")?;
        let id = uuid::Uuid::now_v7().to_string();
        match self
            .store
            .create(&id, &principal.user, kind, &versions)
            .await?
        {
            Write::Done { latest } => {
                tracing::info!(scenario = %id, versions = versions.len(), "scenario imported");
                let detail = format!("{} versions", versions.len());
                self.audit
                    .record(principal, "scenario.import", Some(&id), Some(&detail))
                    .await?;
                Ok((latest, self.find(principal, &id).await?))
            }
            Write::NameTaken { other, other_name } => Err(ArchiveError::ImportNameTaken {
                name: versions
                    .last()
                    .map(|v| v.metadata.name.clone())
                    .unwrap_or_default(),
                other,
                other_name,
            }),
            Write::NotFound | Write::Unchanged { .. } => {
                Err(StoreError::Corrupt("an import was not created".to_string()).into())
            }
        }
    }

    /// The scenario a job from the archive runs: version `version` (the latest if `None`)
    /// of scenario `id`, validated again, and its number. That there is no such scenario
    /// or version, or that it no longer validates, is a problem with the job's fields.
    pub async fn resolve_for_job(
        &self,
        principal: &Principal,
        id: &str,
        version: Option<i64>,
    ) -> Result<(ValidScenario, i64), ArchiveError> {
        let scenario = match self.find(principal, id).await {
            Ok(archived) if archived.row.kind == Kind::Study => {
                return Err(invalid(
                    "scenario_id",
                    format!(
                        "{id} is a saved study, not a scenario: run it with \
                         POST /api/v1/studies {{\"saved\": {{\"id\": \"{id}\"}}}}"
                    ),
                ));
            }
            Ok(archived) => archived.row,
            Err(ArchiveError::NotFound(_)) => {
                return Err(invalid(
                    "scenario_id",
                    format!("there is no archived scenario {id}"),
                ));
            }
            Err(error) => return Err(error),
        };
        let number = version.unwrap_or(scenario.latest_version);
        let Some(row) = self.store.version(id, number).await? else {
            return Err(invalid(
                "version",
                format!(
                    "scenario {id} has no version {number}; its versions are 1 to {}",
                    scenario.latest_version
                ),
            ));
        };
        let document: serde_json::Value = serde_json::from_str(&row.scenario).map_err(|error| {
            StoreError::Corrupt(format!("a stored scenario is not JSON: {error}"))
        })?;
        let valid = crate::input::scenario(document).map_err(|errors| {
            ArchiveError::Invalid(
                errors
                    .into_iter()
                    .map(|e| {
                        FieldError::new(
                            "version",
                            format!(
                                "the archived document no longer validates: {}: {}",
                                e.field, e.message
                            ),
                        )
                    })
                    .collect(),
            )
        })?;
        Ok((valid, number))
    }

    /// The study definition saved as `id`, version `version` (the latest if `None`): the
    /// definition as checked when it was saved, its version number and the archive's name
    /// for it. No such saved study or version is a problem with the `saved` fields.
    pub async fn saved_study(
        &self,
        principal: &Principal,
        id: &str,
        version: Option<i64>,
    ) -> Result<(serde_json::Value, i64, String), ArchiveError> {
        let saved = match self.find(principal, id).await {
            Ok(archived) if archived.row.kind == Kind::Study => archived.row,
            Ok(_) => {
                return Err(invalid(
                    "saved.id",
                    format!(
                        "{id} is an archived scenario, not a saved study: use it as \
                         `base: {{\"scenario_id\": \"{id}\"}}`"
                    ),
                ));
            }
            Err(ArchiveError::NotFound(_)) => {
                return Err(invalid("saved.id", format!("there is no saved study {id}")));
            }
            Err(error) => return Err(error),
        };
        let number = version.unwrap_or(saved.latest_version);
        let Some(row) = self.store.version(id, number).await? else {
            return Err(invalid(
                "saved.version",
                format!(
                    "saved study {id} has no version {number}; its versions are 1 to {}",
                    saved.latest_version
                ),
            ));
        };
        let definition = serde_json::from_str(&row.scenario)
            .map_err(|error| StoreError::Corrupt(format!("a saved study is not JSON: {error}")))?;
        Ok((definition, number, row.name))
    }
}
