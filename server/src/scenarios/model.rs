//! The archived scenario as stored, as written by clients and as served.

use serde::{Deserialize, Serialize};
use sim_core::FieldError;
use utoipa::ToSchema;

use crate::input::stored_json;

/// Longest accepted name, characters.
pub const MAX_NAME_CHARS: usize = 200;
/// Longest accepted description, characters.
pub const MAX_DESCRIPTION_CHARS: usize = 10_000;
pub const MAX_TAGS: usize = 20;
pub const MAX_TAG_CHARS: usize = 50;
pub const MAX_AUTHOR_CHARS: usize = 200;
/// The author of a write that names none and carries no `X-Csdlab-User` header.
pub const ANONYMOUS: &str = "anonymous";

/// A row of the `scenarios` table.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct ScenarioRow {
    pub id: String,
    pub name: String,
    pub description: String,
    pub tags: String,
    pub author: String,
    pub created_at: String,
    pub updated_at: String,
    pub latest_version: i64,
    pub touched: i64,
}

/// A row of the `scenario_versions` table.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct VersionRow {
    pub scenario_id: String,
    pub version: i64,
    pub name: String,
    pub description: String,
    pub tags: String,
    pub author: String,
    pub created_at: String,
    pub scenario: String,
}

fn parse_tags(text: &str) -> Vec<String> {
    serde_json::from_str(text).unwrap_or_default()
}

/// `POST /api/v1/scenarios` and `PUT /api/v1/scenarios/{id}`. Everything is optional to
/// serde so that every missing or bad field is reported at once, by name.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ScenarioBody {
    /// 1 to 200 characters, unique in the archive ignoring case.
    #[schema(min_length = 1, max_length = 200)]
    pub name: Option<String>,
    /// Up to 10 000 characters; default empty.
    #[schema(max_length = 10000)]
    pub description: Option<String>,
    /// Up to 20 distinct tags of 1 to 50 characters; default none.
    #[schema(max_items = 20)]
    pub tags: Option<Vec<String>>,
    /// Who writes this version; default the `X-Csdlab-User` header, else "anonymous".
    #[schema(min_length = 1, max_length = 200)]
    pub author: Option<String>,
    /// A (partial) scenario document; it is validated and stored resolved.
    #[schema(value_type = Option<Object>)]
    pub scenario: Option<serde_json::Value>,
}

/// The name, description, tags and author of one version, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Metadata {
    pub name: String,
    pub description: String,
    pub tags: Vec<String>,
    pub author: String,
}

impl Metadata {
    /// Checks the fields, pushing every problem onto `errors` with its path after
    /// `prefix` (e.g. `versions[2].`); `None` if there were any. A missing author is
    /// `default_author`.
    pub fn check(
        prefix: &str,
        name: Option<String>,
        description: Option<String>,
        tags: Option<Vec<String>>,
        author: Option<String>,
        default_author: &str,
        errors: &mut Vec<FieldError>,
    ) -> Option<Metadata> {
        let before = errors.len();
        let mut error = |field: &str, message: String| {
            errors.push(FieldError::new(format!("{prefix}{field}"), message))
        };
        let name = name.map(|n| n.trim().to_string()).unwrap_or_default();
        if let Some(problem) = name_problem(&name) {
            error("name", problem);
        }
        let description = description.unwrap_or_default();
        if description.chars().count() > MAX_DESCRIPTION_CHARS {
            error(
                "description",
                format!("must be at most {MAX_DESCRIPTION_CHARS} characters"),
            );
        }
        let tags: Vec<String> = tags
            .unwrap_or_default()
            .into_iter()
            .map(|t| t.trim().to_string())
            .collect();
        if tags.len() > MAX_TAGS {
            error("tags", format!("at most {MAX_TAGS} tags"));
        }
        for (i, tag) in tags.iter().enumerate() {
            let problem = if tag.is_empty() {
                Some("must not be empty".to_string())
            } else if tags[..i].iter().any(|t| t.eq_ignore_ascii_case(tag)) {
                Some(format!("{tag:?} is listed twice"))
            } else {
                text_problem(tag, MAX_TAG_CHARS)
            };
            if let Some(problem) = problem {
                error(&format!("tags[{i}]"), problem);
            }
        }
        let author = author.map(|a| a.trim().to_string());
        if let Some(author) = &author {
            if author.is_empty() {
                error(
                    "author",
                    "must not be empty; leave it out for the default".to_string(),
                );
            } else if let Some(problem) = text_problem(author, MAX_AUTHOR_CHARS) {
                error("author", problem);
            }
        }
        (errors.len() == before).then(|| Metadata {
            name,
            description,
            tags,
            author: author.unwrap_or_else(|| default_author.to_string()),
        })
    }

    pub fn tags_json(&self) -> String {
        serde_json::to_string(&self.tags).expect("tags serialise")
    }
}

/// Why `name` (trimmed) cannot name a scenario, if it cannot.
pub fn name_problem(name: &str) -> Option<String> {
    if name.is_empty() {
        Some("required: a name for the scenario".to_string())
    } else {
        text_problem(name, MAX_NAME_CHARS)
    }
}

/// Why a one-line text field is unacceptable, if it is.
fn text_problem(text: &str, max_chars: usize) -> Option<String> {
    if text.chars().count() > max_chars {
        Some(format!("must be at most {max_chars} characters"))
    } else if text.chars().any(char::is_control) {
        Some("must not contain control characters".to_string())
    } else {
        None
    }
}

/// A scenario in the archive listing (its latest version, without the document).
#[derive(Debug, Serialize, ToSchema)]
pub struct ScenarioSummary {
    pub id: String,
    pub name: String,
    pub description: String,
    pub tags: Vec<String>,
    /// Who created version 1.
    pub author: String,
    /// RFC 3339 UTC timestamps: version 1, and the latest version.
    pub created_at: String,
    pub updated_at: String,
    pub latest_version: i64,
}

impl From<&ScenarioRow> for ScenarioSummary {
    fn from(row: &ScenarioRow) -> Self {
        ScenarioSummary {
            id: row.id.clone(),
            name: row.name.clone(),
            description: row.description.clone(),
            tags: parse_tags(&row.tags),
            author: row.author.clone(),
            created_at: row.created_at.clone(),
            updated_at: row.updated_at.clone(),
            latest_version: row.latest_version,
        }
    }
}

/// One version of an archived scenario, with its document.
#[derive(Debug, Serialize, ToSchema)]
pub struct ScenarioVersion {
    /// The scenario's id (the same for all its versions).
    pub id: String,
    pub version: i64,
    /// The scenario's newest version when this was read.
    pub latest_version: i64,
    pub name: String,
    pub description: String,
    pub tags: Vec<String>,
    /// Who wrote this version.
    pub author: String,
    /// When this version was written (RFC 3339 UTC).
    pub created_at: String,
    /// The resolved scenario document (validated, every default filled in).
    #[schema(value_type = Object)]
    pub scenario: serde_json::Value,
    /// Writes only: false when a `PUT` changed nothing and made no new version.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub changed: Option<bool>,
}

impl ScenarioVersion {
    pub fn new(row: &VersionRow, latest_version: i64) -> Self {
        ScenarioVersion {
            id: row.scenario_id.clone(),
            version: row.version,
            latest_version,
            name: row.name.clone(),
            description: row.description.clone(),
            tags: parse_tags(&row.tags),
            author: row.author.clone(),
            created_at: row.created_at.clone(),
            scenario: stored_json(&row.scenario),
            changed: None,
        }
    }
}

/// One entry of a scenario's history (the document left out).
#[derive(Debug, Serialize, ToSchema)]
pub struct VersionSummary {
    pub version: i64,
    pub name: String,
    pub description: String,
    pub tags: Vec<String>,
    pub author: String,
    pub created_at: String,
}

impl From<&VersionRow> for VersionSummary {
    fn from(row: &VersionRow) -> Self {
        VersionSummary {
            version: row.version,
            name: row.name.clone(),
            description: row.description.clone(),
            tags: parse_tags(&row.tags),
            author: row.author.clone(),
            created_at: row.created_at.clone(),
        }
    }
}

/// A page of scenarios, most recently changed first.
#[derive(Debug, Serialize, ToSchema)]
pub struct ScenarioPage {
    pub items: Vec<ScenarioSummary>,
    /// Pass as `cursor` for the next page; null on the last page.
    pub next_cursor: Option<String>,
}

/// A scenario's history, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct VersionList {
    pub items: Vec<VersionSummary>,
}

/// One field that differs between two resolved scenarios.
#[derive(Debug, Serialize, ToSchema)]
pub struct Change {
    /// Dotted path, e.g. `hydraulics.leakage_coefficient`; lists and the feedforward
    /// choice are compared whole, at their own path.
    pub path: String,
    /// The value in the first document (null if absent there).
    #[schema(value_type = Object)]
    pub a: serde_json::Value,
    /// The value in the second document (null if absent there).
    #[schema(value_type = Object)]
    pub b: serde_json::Value,
}

/// Every field of two resolved scenarios that differs, in document order.
#[derive(Debug, Serialize, ToSchema)]
pub struct Diff {
    pub changes: Vec<Change>,
}

pub const EXPORT_FORMAT: &str = "csdlab-scenario-export";
pub const EXPORT_FORMAT_VERSION: i64 = 1;

/// The scenario as a whole, in an export file.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ExportedScenario {
    pub name: Option<String>,
    pub description: Option<String>,
    pub tags: Option<Vec<String>>,
    pub author: Option<String>,
    pub created_at: Option<String>,
}

/// One version in an export file.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ExportedVersion {
    pub version: Option<i64>,
    pub created_at: Option<String>,
    pub author: Option<String>,
    pub name: Option<String>,
    pub description: Option<String>,
    pub tags: Option<Vec<String>>,
    #[schema(value_type = Option<Object>)]
    pub scenario: Option<serde_json::Value>,
}

/// `GET /api/v1/scenarios/{id}/export`, `POST /api/v1/scenarios/import`: a scenario with
/// its whole history, oldest version first.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ExportFile {
    /// Always "csdlab-scenario-export".
    pub format: Option<String>,
    /// Always 1.
    pub format_version: Option<i64>,
    pub scenario: Option<ExportedScenario>,
    pub versions: Option<Vec<ExportedVersion>>,
}
