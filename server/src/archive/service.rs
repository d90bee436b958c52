//! The rules of the archive: unique names, immutable versions, a `PUT` that changes
//! nothing makes none, imports all or nothing, and which version a job runs.

use sim_core::{FieldError, ValidScenario};

use super::diff;
use super::model::{Change, Draft, NewVersion, ScenarioList, ScenarioRow, VersionRow};
use super::store::{ArchiveStore, Write};
use super::transfer::ExportFile;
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
        "the archive already has a scenario named {name:?} (id {other}); names are unique \
         ignoring case: choose another name or update that scenario"
    )]
    NameTaken { name: String, other: String },
    #[error(
        "the archive already has a scenario named {name:?} (id {other}); import it under \
         another name with ?rename=NEW%20NAME"
    )]
    ImportNameTaken { name: String, other: String },
    #[error("the request has invalid fields")]
    Invalid(Vec<FieldError>),
    #[error(transparent)]
    Store(#[from] StoreError),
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
}

/// The fields two resolved scenario documents (JSON text) differ in.
pub fn diff_documents(a: &str, b: &str) -> Result<Vec<Change>, ArchiveError> {
    diff::changes(a, b).map_err(|error| {
        StoreError::Corrupt(format!("a stored scenario is not JSON: {error}")).into()
    })
}

impl ArchiveService {
    pub fn new(store: ArchiveStore) -> ArchiveService {
        ArchiveService { store }
    }

    /// Archives a new scenario as version 1.
    pub async fn create(&self, draft: Draft) -> Result<VersionRow, ArchiveError> {
        let id = uuid::Uuid::now_v7().to_string();
        let version = NewVersion {
            version: 1,
            metadata: draft.metadata,
            scenario: draft.scenario,
            created_at: None,
        };
        match self
            .store
            .create(&id, std::slice::from_ref(&version))
            .await?
        {
            Write::Done { latest } => {
                tracing::info!(scenario = %id, name = %latest.name, "scenario archived");
                Ok(latest)
            }
            Write::NameTaken { other } => Err(ArchiveError::NameTaken {
                name: version.metadata.name,
                other,
            }),
            Write::NotFound | Write::Unchanged { .. } => {
                Err(StoreError::Corrupt("a new scenario was not created".to_string()).into())
            }
        }
    }

    /// Writes a new version of scenario `id`, unless it would equal the latest one.
    pub async fn update(&self, id: &str, draft: Draft) -> Result<Written, ArchiveError> {
        match self
            .store
            .update(id, &draft.metadata, &draft.scenario)
            .await?
        {
            Write::Done { latest } => {
                tracing::info!(scenario = %id, version = latest.version, "scenario version archived");
                Ok(Written {
                    version: latest,
                    changed: true,
                })
            }
            Write::Unchanged { latest } => Ok(Written {
                version: latest,
                changed: false,
            }),
            Write::NameTaken { other } => Err(ArchiveError::NameTaken {
                name: draft.metadata.name,
                other,
            }),
            Write::NotFound => Err(ArchiveError::NotFound(id.to_string())),
        }
    }

    /// A page of scenarios, most recently changed first, and the next page's cursor.
    pub async fn list(
        &self,
        query: &ScenarioList,
    ) -> Result<(Vec<ScenarioRow>, Option<String>), ArchiveError> {
        let page = query.page;
        let mut rows = self
            .store
            .list(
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
        id: &str,
        version: Option<&str>,
    ) -> Result<(VersionRow, i64), ArchiveError> {
        let latest = self
            .store
            .get(id)
            .await?
            .ok_or_else(|| ArchiveError::NotFound(id.to_string()))?
            .latest_version;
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
        Ok((row, latest))
    }

    /// The history of scenario `id`, newest first.
    pub async fn versions(&self, id: &str) -> Result<Vec<VersionRow>, ArchiveError> {
        let rows = self.store.versions(id).await?;
        if rows.is_empty() {
            return Err(ArchiveError::NotFound(id.to_string()));
        }
        Ok(rows)
    }

    /// Every field that differs between versions `a` and `b` of scenario `id`.
    pub async fn diff_versions(
        &self,
        id: &str,
        a: &str,
        b: &str,
    ) -> Result<Vec<Change>, ArchiveError> {
        let (a, _) = self.version(id, Some(a)).await?;
        let (b, _) = self.version(id, Some(b)).await?;
        diff_documents(&a.scenario, &b.scenario)
    }

    /// Deletes scenario `id` and its versions; jobs that ran it keep what they ran.
    pub async fn delete(&self, id: &str) -> Result<(), ArchiveError> {
        if !self.store.delete(id).await? {
            return Err(ArchiveError::NotFound(id.to_string()));
        }
        tracing::info!(scenario = %id, "scenario deleted");
        Ok(())
    }

    /// Scenario `id` with its whole history, and a file name made of its name.
    pub async fn export(&self, id: &str) -> Result<(ExportFile, String), ArchiveError> {
        let scenario = self
            .store
            .get(id)
            .await?
            .ok_or_else(|| ArchiveError::NotFound(id.to_string()))?;
        let mut versions = self.store.versions(id).await?;
        versions.reverse();
        let file_name = super::transfer::file_name(&scenario.name);
        Ok((ExportFile::new(scenario, versions), file_name))
    }

    /// Stores an imported history under a new id: all of it or nothing.
    pub async fn import(&self, versions: Vec<NewVersion>) -> Result<VersionRow, ArchiveError> {
        let id = uuid::Uuid::now_v7().to_string();
        match self.store.create(&id, &versions).await? {
            Write::Done { latest } => {
                tracing::info!(scenario = %id, versions = versions.len(), "scenario imported");
                Ok(latest)
            }
            Write::NameTaken { other } => Err(ArchiveError::ImportNameTaken {
                name: versions
                    .last()
                    .map(|v| v.metadata.name.clone())
                    .unwrap_or_default(),
                other,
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
        id: &str,
        version: Option<i64>,
    ) -> Result<(ValidScenario, i64), ArchiveError> {
        let invalid = |field: &str, message: String| {
            ArchiveError::Invalid(vec![FieldError::new(field, message)])
        };
        let Some(scenario) = self.store.get(id).await? else {
            return Err(invalid(
                "scenario_id",
                format!("there is no archived scenario {id}"),
            ));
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
}
