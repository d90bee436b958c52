//! The export file: a scenario with its whole history, written by one csdlab server and
//! read, validated like any input, by another.

use serde::{Deserialize, Serialize};
use sim_core::{Checker, FieldError};
use utoipa::{IntoParams, ToSchema};

use super::model::{
    Kind, MAX_AUTHOR_CHARS, MetadataFields, NewVersion, ScenarioRow, VersionRow, check_document,
    check_name,
};
use crate::text::check_line;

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
    #[schema(value_type = Option<sim_core::Scenario>)]
    pub scenario: Option<serde_json::Value>,
    /// A saved study's definition, in place of `scenario`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub study: Option<serde_json::Value>,
}

/// `GET /api/v1/scenarios/{id}/export`, `POST /api/v1/scenarios/import`: a scenario with
/// its whole history, oldest version first.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ExportFile {
    /// Always "csdlab-scenario-export".
    #[schema(value_type = String, required = true, pattern = "^csdlab-scenario-export$")]
    pub format: Option<String>,
    /// Always 1.
    #[schema(value_type = i64, required = true, minimum = 1, maximum = 1)]
    pub format_version: Option<i64>,
    /// `study` for a saved study; absent for a scenario.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<Kind>,
    #[schema(value_type = ExportedScenario, required = true)]
    pub scenario: Option<ExportedScenario>,
    #[schema(value_type = Vec<ExportedVersion>, required = true, min_items = 1)]
    pub versions: Option<Vec<ExportedVersion>>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ImportQuery {
    /// Store the scenario under this name instead (its latest version takes it), e.g.
    /// when the archive already has one by the file's name.
    pub rename: Option<String>,
}

impl ExportFile {
    /// The file of scenario `scenario` with its history `versions`, oldest first.
    pub fn new(scenario: ScenarioRow, versions: Vec<VersionRow>) -> ExportFile {
        let tags = |text: &str| serde_json::from_str(text).ok();
        let study = scenario.kind == Kind::Study;
        ExportFile {
            format: Some(EXPORT_FORMAT.to_string()),
            format_version: Some(EXPORT_FORMAT_VERSION),
            kind: study.then_some(Kind::Study),
            scenario: Some(ExportedScenario {
                name: Some(scenario.name),
                description: Some(scenario.description),
                tags: tags(&scenario.tags),
                author: Some(scenario.author),
                created_at: Some(scenario.created_at),
            }),
            versions: Some(
                versions
                    .into_iter()
                    // An imported version keeps the author and date it was first written with.
                    .map(|row| {
                        let document = serde_json::from_str(&row.scenario).ok();
                        let (scenario, study) = if study {
                            (None, document)
                        } else {
                            (document, None)
                        };
                        ExportedVersion {
                            version: Some(row.version),
                            created_at: Some(row.original_created_at.unwrap_or(row.created_at)),
                            author: Some(row.original_author.unwrap_or(row.author)),
                            tags: tags(&row.tags),
                            name: Some(row.name),
                            description: Some(row.description),
                            scenario,
                            study,
                        }
                    })
                    .collect(),
            ),
        }
    }

    /// Every version checked (documents validated like any input), paths relative to
    /// the file; the versions to store only if all of it is good. `importer` is the author
    /// of every version stored; the file's authors and dates are kept as the originals.
    pub fn parse(
        self,
        rename: Option<String>,
        importer: &str,
        studies: Vec<Option<Result<String, Vec<FieldError>>>>,
    ) -> Result<(Kind, Vec<NewVersion>), Vec<FieldError>> {
        let kind = self.kind.unwrap_or_default();
        let mut studies = studies.into_iter();
        let mut c = Checker::new();
        if self.format.as_deref() != Some(EXPORT_FORMAT) {
            c.push("format", format!("must be {EXPORT_FORMAT:?}"));
        }
        if self.format_version != Some(EXPORT_FORMAT_VERSION) {
            c.push(
                "format_version",
                format!("must be {EXPORT_FORMAT_VERSION}; this server reads no other"),
            );
        }
        if self.scenario.is_none() {
            c.push(
                "scenario",
                "required: the scenario's current name, tags and author",
            );
        }
        let rename = rename.map(|name| name.trim().to_string());
        if let Some(rename) = &rename {
            check_name(&mut c, "rename", rename);
        }
        let versions = self.versions.unwrap_or_default();
        if versions.is_empty() {
            c.push("versions", "required: at least one version");
        }
        let count = versions.len();
        let mut checked = Vec::with_capacity(count);
        let mut list = c.at("versions");
        for (index, version) in versions.into_iter().enumerate() {
            let mut item = list.index(index);
            let expected = index as i64 + 1;
            if version.version != Some(expected) {
                item.push(
                    "version",
                    format!("must be {expected}: versions are numbered 1, 2, 3… oldest first"),
                );
            }
            let created_at = version.created_at.filter(|at| is_timestamp(at));
            if created_at.is_none() {
                item.push(
                    "created_at",
                    "required: an RFC 3339 UTC timestamp like 2025-01-31T12:00:00.000Z",
                );
            }
            let original_author = version.author.map(|a| a.trim().to_string());
            match &original_author {
                None => item.push("author", "required: who wrote this version"),
                Some(author) if author.is_empty() => item.push("author", "must not be empty"),
                Some(author) => {
                    check_line(&mut item, "author", author, MAX_AUTHOR_CHARS);
                }
            }
            let name = match &rename {
                Some(rename) if index + 1 == count => Some(rename.clone()),
                _ => version.name,
            };
            let fields = MetadataFields {
                name,
                description: version.description,
                tags: version.tags,
            };
            let metadata = fields.check(&mut item, importer);
            let document = match kind {
                Kind::Scenario => check_document(&mut item, "scenario", version.scenario)
                    .map(|scenario| crate::input::stored(&scenario)),
                Kind::Study => match studies.next().flatten() {
                    Some(Ok(definition)) => Some(definition),
                    Some(Err(errors)) => {
                        item.at("study").extend(errors);
                        None
                    }
                    None => {
                        item.push("study", "required: the saved study's definition");
                        None
                    }
                },
            };
            if let (Some(metadata), Some(document)) = (metadata, document) {
                checked.push(NewVersion {
                    version: expected,
                    metadata,
                    scenario: document,
                    original_author,
                    original_created_at: created_at,
                });
            }
        }
        drop(list);
        c.into_result((kind, checked))
    }

    /// A saved study's definitions, one per version (`None` where a version has none),
    /// taken out of the file to be checked by the studies service before
    /// [`ExportFile::parse`]; empty for a scenario.
    pub fn take_studies(&mut self) -> Vec<Option<serde_json::Value>> {
        if self.kind != Some(Kind::Study) {
            return Vec::new();
        }
        self.versions
            .iter_mut()
            .flatten()
            .map(|version| version.study.take())
            .collect()
    }
}

/// A file name made of the scenario's name.
pub fn file_name(name: &str) -> String {
    let stem: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect();
    format!("{}.csdlab-scenario.json", stem.trim_matches('-'))
}

/// Whether `text` is an RFC 3339 UTC timestamp as csdlab writes them,
/// `2025-01-31T12:00:00.000Z` (fraction optional).
fn is_timestamp(text: &str) -> bool {
    let bytes = text.as_bytes();
    let digits = |range: std::ops::Range<usize>| {
        bytes
            .get(range)
            .is_some_and(|b| b.iter().all(u8::is_ascii_digit))
    };
    let fixed = digits(0..4)
        && bytes.get(4) == Some(&b'-')
        && digits(5..7)
        && bytes.get(7) == Some(&b'-')
        && digits(8..10)
        && bytes.get(10) == Some(&b'T')
        && digits(11..13)
        && bytes.get(13) == Some(&b':')
        && digits(14..16)
        && bytes.get(16) == Some(&b':')
        && digits(17..19);
    let rest = bytes.get(19..).unwrap_or_default();
    let fraction_ok = match rest {
        [b'Z'] => true,
        [b'.', middle @ .., b'Z'] => {
            (1..=9).contains(&middle.len()) && middle.iter().all(u8::is_ascii_digit)
        }
        _ => false,
    };
    fixed && fraction_ok
}
