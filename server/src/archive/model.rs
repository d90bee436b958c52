//! The archived scenario as stored, as written by clients and as served.

use serde::{Deserialize, Serialize};
use sim_core::{Checker, FieldError, ValidScenario};
use utoipa::{IntoParams, ToSchema};

use crate::input::stored_json;
use crate::pagination::PageRequest;
use crate::text::{check_line, check_paragraphs, check_single_script_words};

/// Longest accepted name, characters.
pub const MAX_NAME_CHARS: usize = 200;
/// Longest accepted description, characters.
pub const MAX_DESCRIPTION_CHARS: usize = 10_000;
pub const MAX_TAGS: usize = 20;
pub const MAX_TAG_CHARS: usize = 50;
pub const MAX_AUTHOR_CHARS: usize = 200;
/// Grants one scenario may carry.
pub const MAX_GRANTS: usize = 100;
/// Longest accepted search text, characters.
const MAX_QUERY_CHARS: usize = 200;
const DEFAULT_PAGE: i64 = 20;
const MAX_PAGE: i64 = 100;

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
    /// Who may manage it; `None` for a scenario archived before accounts (admins only).
    pub owner: Option<String>,
    pub visibility: Visibility,
    pub kind: Kind,
}

/// What an archive entry holds: a scenario, or a study definition (saved studies share the
/// archive's names, versions, tags and access with scenarios).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, sqlx::Type, ToSchema,
)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
#[sqlx(type_name = "text")]
pub enum Kind {
    #[default]
    Scenario,
    Study,
}

impl Kind {
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Scenario => "scenario",
            Kind::Study => "study",
        }
    }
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
    /// An imported version's author and date in the file it came from.
    pub original_author: Option<String>,
    pub original_created_at: Option<String>,
}

fn parse_tags(text: &str) -> Vec<String> {
    serde_json::from_str(text).unwrap_or_default()
}

/// `POST /api/v1/scenarios` and `PUT /api/v1/scenarios/{id}`. Everything is optional to
/// serde so that every missing or bad field is reported at once, by name.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({
    "name": "Worn pump, half load",
    "description": "Leakage doubled; the generator at half its rated load.",
    "tags": ["wear"],
    "scenario": {"duration_s": 0.5, "hydraulics": {"leakage_coefficient": 8e-12}}
}))]
pub struct ScenarioBody {
    /// 1 to 200 characters, unique in the archive ignoring case, Unicode form (NFKC) and
    /// look-alike letters; no word may mix scripts (Latin with Cyrillic, say).
    #[schema(value_type = String, required = true, min_length = 1, max_length = 200)]
    pub name: Option<String>,
    /// Up to 10 000 characters; default empty.
    #[schema(max_length = 10000)]
    pub description: Option<String>,
    /// Up to 20 distinct tags of 1 to 50 characters; default none.
    #[schema(max_items = 20)]
    pub tags: Option<Vec<String>>,
    /// A (partial) scenario document; it is validated and stored resolved.
    #[schema(value_type = Option<sim_core::Scenario>)]
    pub scenario: Option<serde_json::Value>,
    /// Instead of `scenario`: a study definition as `POST /api/v1/studies` takes it, less
    /// its `name` (the archive's names it). It is checked as a study is, members included,
    /// and saved as a study: run it with `POST /api/v1/studies {"saved": {"id"}}`.
    #[schema(value_type = Option<Object>)]
    pub study: Option<serde_json::Value>,
}

/// The name, description, tags and author of one version, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Metadata {
    pub name: String,
    pub description: String,
    pub tags: Vec<String>,
    pub author: String,
}

/// A version's fields as sent, before they are checked.
pub struct MetadataFields {
    pub name: Option<String>,
    pub description: Option<String>,
    pub tags: Option<Vec<String>>,
}

impl MetadataFields {
    /// Checks the fields, reporting every problem in `c`'s scope; `None` if there were
    /// any. The author is who writes: the authenticated user, never a field.
    pub fn check(self, c: &mut Checker, author: &str) -> Option<Metadata> {
        let before = c.error_count();
        let name = self.name.map(|n| n.trim().to_string()).unwrap_or_default();
        check_name(c, "name", &name);
        let description = self.description.unwrap_or_default();
        check_paragraphs(c, "description", &description, MAX_DESCRIPTION_CHARS);
        let tags: Vec<String> = self
            .tags
            .unwrap_or_default()
            .into_iter()
            .map(|t| t.trim().to_string())
            .collect();
        if tags.len() > MAX_TAGS {
            c.push("tags", format!("at most {MAX_TAGS} tags"));
        }
        {
            let mut list = c.at("tags");
            for (i, tag) in tags.iter().enumerate() {
                let mut item = list.index(i);
                if tag.is_empty() {
                    item.push("", "must not be empty");
                } else if tags[..i].iter().any(|t| t.eq_ignore_ascii_case(tag)) {
                    item.push("", format!("{tag:?} is listed twice"));
                } else {
                    check_line(&mut item, "", tag, MAX_TAG_CHARS);
                }
            }
        }
        (c.error_count() == before).then(|| Metadata {
            name,
            description,
            tags,
            author: author.to_string(),
        })
    }
}

impl Metadata {
    pub fn tags_json(&self) -> String {
        serde_json::to_string(&self.tags).expect("tags serialise")
    }
}

/// `name` (trimmed) must name a scenario.
pub fn check_name(c: &mut Checker, field: &str, name: &str) {
    if name.is_empty() {
        c.push(field, "required: a name for the scenario");
    } else if check_line(c, field, name, MAX_NAME_CHARS) {
        check_single_script_words(c, field, name);
    }
}

/// A scenario document at `field` resolved and validated; its problems are reported at
/// their paths below `field`.
pub fn check_document(
    c: &mut Checker,
    field: &str,
    document: Option<serde_json::Value>,
) -> Option<ValidScenario> {
    let mut scope = c.at(field);
    let Some(document) = document else {
        scope.push("", "required: the scenario document");
        return None;
    };
    crate::input::scenario(document)
        .map_err(|errors| scope.extend(errors))
        .ok()
}

/// A version to write: its fields, its resolved document, and (import only) its number
/// and timestamp.
pub struct NewVersion {
    pub version: i64,
    pub metadata: Metadata,
    /// The resolved scenario, JSON.
    pub scenario: String,
    /// An import's: the author and date its file gives for this version.
    pub original_author: Option<String>,
    pub original_created_at: Option<String>,
}

/// A version to write: checked fields and a validated scenario or study definition.
pub struct Draft {
    pub metadata: Metadata,
    pub kind: Kind,
    /// The resolved scenario, or the checked study definition, JSON.
    pub scenario: String,
}

impl ScenarioBody {
    /// The study definition the body carries, taken out to be checked by the studies
    /// service before [`ScenarioBody::parse`].
    pub fn take_study(&mut self) -> Option<serde_json::Value> {
        self.study.take()
    }

    /// The version to write, or every problem with the body. Scenario fields are named
    /// relative to the scenario, as `POST /api/v1/jobs` names them, and a study's relative
    /// to the study, as `POST /api/v1/studies` does. `study` is the body's study definition
    /// as the studies service checked it (the caller takes it out of the body first, with
    /// [`ScenarioBody::take_study`]): its canonical JSON, or its problems.
    pub fn parse(
        self,
        author: &str,
        study: Option<Result<String, Vec<FieldError>>>,
    ) -> Result<Draft, Vec<FieldError>> {
        let mut c = Checker::new();
        let fields = MetadataFields {
            name: self.name,
            description: self.description,
            tags: self.tags,
        };
        let metadata = fields.check(&mut c, author);
        let document = match (self.scenario, study) {
            (Some(_), Some(_)) => {
                c.push("study", "give a scenario or a study definition, not both");
                None
            }
            (Some(document), None) => crate::input::scenario(document)
                .map_err(|errors| c.extend(errors))
                .ok()
                .map(|scenario| (Kind::Scenario, crate::input::stored(&scenario))),
            (None, Some(study)) => study
                .map_err(|errors| c.extend(errors))
                .ok()
                .map(|definition| (Kind::Study, definition)),
            (None, None) => {
                c.push(
                    "scenario",
                    "required: the scenario document (or, to save a study, its definition as `study`)",
                );
                None
            }
        };
        let draft = metadata
            .zip(document)
            .map(|(metadata, (kind, scenario))| Draft {
                metadata,
                kind,
                scenario,
            });
        c.into_result(draft)
            .map(|draft| draft.expect("a draft when nothing was reported"))
    }
}

/// `GET /api/v1/scenarios`, as sent.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Text to find in the name or description (case-insensitive substring).
    q: Option<String>,
    /// Only scenarios with this tag (ignoring case).
    tag: Option<String>,
    /// `scenario` (the default) or `study`: saved study definitions.
    #[param(pattern = r"^\s*(scenario|study)?\s*$")]
    kind: Option<String>,
    /// Page size, 1 to 100 (default 20).
    #[param(value_type = Option<i64>, minimum = 1, maximum = 100)]
    limit: Option<String>,
    /// The `next_cursor` of the previous page.
    #[param(pattern = r"^-?[0-9]{1,18}$")]
    cursor: Option<String>,
}

/// An archive listing, checked.
#[derive(Debug, Clone)]
pub struct ScenarioList {
    pub text: Option<String>,
    pub tag: Option<String>,
    pub kind: Kind,
    pub page: PageRequest,
}

impl ListQuery {
    pub fn parse(&self) -> Result<ScenarioList, Vec<FieldError>> {
        let mut c = Checker::new();
        let text = self.q.as_deref().map(str::trim).filter(|q| !q.is_empty());
        if let Some(text) = text {
            c.max_chars("q", text, MAX_QUERY_CHARS);
        }
        let tag = self.tag.as_deref().map(str::trim).filter(|t| !t.is_empty());
        let kind = match self.kind.as_deref().map(str::trim) {
            None | Some("" | "scenario") => Kind::Scenario,
            Some("study") => Kind::Study,
            Some(other) => {
                c.push("kind", format!("{other:?} is not `scenario` or `study`"));
                Kind::Scenario
            }
        };
        let page = PageRequest::parse(
            self.limit.as_deref(),
            self.cursor.as_deref(),
            DEFAULT_PAGE,
            MAX_PAGE,
            &mut c,
        );
        c.into_result(ScenarioList {
            text: text.map(str::to_string),
            tag: tag.map(str::to_string),
            kind,
            page,
        })
    }
}

/// Who may read a scenario besides its owner, grantees and admins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type, ToSchema)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
#[sqlx(type_name = "text")]
pub enum Visibility {
    /// Every user (the default).
    Team,
    /// The owner, the grantees and admins.
    Private,
}

/// What a principal may do with a scenario, each level including the ones before.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, sqlx::Type, ToSchema,
)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
#[sqlx(type_name = "text")]
pub enum Level {
    Read,
    /// Write new versions.
    Edit,
    /// Grant, rename, delete.
    Manage,
}

impl Level {
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Read => "read",
            Level::Edit => "edit",
            Level::Manage => "manage",
        }
    }
}

/// One user's access to a scenario.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, sqlx::FromRow, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Grant {
    pub user: String,
    pub level: Level,
}

/// `PUT /api/v1/scenarios/{id}/access`, and its answer.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Access {
    pub visibility: Visibility,
    #[serde(default)]
    #[schema(max_items = 100)]
    pub grants: Vec<Grant>,
}

impl Access {
    /// Checks the grants' shape; whether their users exist is the service's to find out.
    pub fn check(&self) -> Result<(), Vec<FieldError>> {
        let mut c = Checker::new();
        if self.grants.len() > MAX_GRANTS {
            c.push("grants", format!("at most {MAX_GRANTS} grants"));
        }
        let mut list = c.at("grants");
        for (i, grant) in self.grants.iter().enumerate() {
            let mut item = list.index(i);
            crate::accounts::model::check_user_name(&mut item, "user", &grant.user);
            if self.grants[..i]
                .iter()
                .any(|g| g.user.eq_ignore_ascii_case(&grant.user))
            {
                item.push("user", format!("{:?} is granted twice", grant.user));
            }
        }
        drop(list);
        c.into_result(())
    }
}

/// `GET /api/v1/scenarios/diff`, as sent.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct JobsDiffQuery {
    /// The first job's id: the `a` values.
    #[param(required = true)]
    a_job: Option<String>,
    /// The second job's id: the `b` values.
    #[param(required = true)]
    b_job: Option<String>,
}

impl JobsDiffQuery {
    /// The two job ids.
    pub fn parse(self) -> Result<(String, String), Vec<FieldError>> {
        let mut c = Checker::new();
        if self.a_job.is_none() || self.b_job.is_none() {
            for field in ["a_job", "b_job"] {
                c.push(field, "required: two job ids, a_job and b_job");
            }
        }
        c.into_result(self.a_job.zip(self.b_job))
            .map(|ids| ids.expect("both ids when nothing was reported"))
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
    pub owner: Option<String>,
    pub visibility: Visibility,
    pub kind: Kind,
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
            owner: row.owner.clone(),
            visibility: row.visibility,
            kind: row.kind,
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
    /// An imported version's author and date in the file it came from.
    pub original_author: Option<String>,
    pub original_created_at: Option<String>,
    pub kind: Kind,
    /// The resolved scenario document (validated, every default filled in); absent for a
    /// saved study.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<sim_core::Scenario>)]
    pub scenario: Option<serde_json::Value>,
    /// A saved study's definition, as checked (its `name` is the archive's).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub study: Option<serde_json::Value>,
    /// Who manages the scenario (null: archived before accounts; admins do).
    pub owner: Option<String>,
    pub visibility: Visibility,
    pub grants: Vec<Grant>,
    /// What the caller may do with the scenario.
    pub my_access: Level,
    /// Writes only: false when a `PUT` changed nothing and made no new version.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub changed: Option<bool>,
}

/// A scenario as one principal sees it: its row, its grants, and their access level.
#[derive(Debug, Clone)]
pub struct Archived {
    pub row: ScenarioRow,
    pub grants: Vec<Grant>,
    pub level: Level,
}

impl ScenarioVersion {
    pub fn new(row: &VersionRow, archived: &Archived) -> Self {
        ScenarioVersion {
            id: row.scenario_id.clone(),
            version: row.version,
            latest_version: archived.row.latest_version,
            name: row.name.clone(),
            description: row.description.clone(),
            tags: parse_tags(&row.tags),
            author: row.author.clone(),
            created_at: row.created_at.clone(),
            original_author: row.original_author.clone(),
            original_created_at: row.original_created_at.clone(),
            kind: archived.row.kind,
            scenario: (archived.row.kind == Kind::Scenario).then(|| stored_json(&row.scenario)),
            study: (archived.row.kind == Kind::Study).then(|| stored_json(&row.scenario)),
            owner: archived.row.owner.clone(),
            visibility: archived.row.visibility,
            grants: archived.grants.clone(),
            my_access: archived.level,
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
    pub original_author: Option<String>,
    pub original_created_at: Option<String>,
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
            original_author: row.original_author.clone(),
            original_created_at: row.original_created_at.clone(),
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
