//! A study and its members as served, and the member listing as asked for.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use sim_core::{Checker, FieldError, VERDICT_NAMES};
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{ObjectBuilder, Schema, Type};
use utoipa::{IntoParams, ToSchema};

use super::boundary::CurvePoint;
use super::results::{Counts, Extreme, MemberResult, PassFail};
use super::store::{MemberQuery, MemberRow, StudyRow};
use crate::input::stored_json;

const DEFAULT_PAGE: i64 = 100;
const MAX_PAGE: i64 = 1000;

/// A study: what it is, how far it has come and what its members add up to.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct StudyResource {
    pub id: String,
    pub name: String,
    pub owner: String,
    /// `running` (members queued or running), `succeeded` (every member finished, whatever
    /// its verdicts) or `cancelled`.
    pub status: String,
    /// Members finished over members so far (a boundary search adds rounds as it goes).
    pub progress: f64,
    pub members_total: u64,
    pub counts: Counts,
    /// Passed and failed per verdict, over the members that ran.
    pub verdicts: BTreeMap<String, PassFail>,
    /// Each metric's (and verdict margin's) smallest and largest, and the member there.
    pub extremes: BTreeMap<String, Extreme>,
    /// A boundary search's findings, one per `across` value, once it is done.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub boundary: Option<Vec<CurvePoint>>,
    /// The parameter paths: the members table's columns.
    pub columns: Vec<String>,
    pub keep_traces: String,
    /// The archived scenario and version of the base, if it came from the archive.
    pub scenario_id: Option<String>,
    pub scenario_version: Option<i64>,
    /// The saved study (archive id and version) it was created from, if it was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub saved: Option<SavedRef>,
    /// The definition as sent (as saved, for a study from the archive).
    #[schema(value_type = Object)]
    pub definition: Value,
    pub created_at: String,
    pub finished_at: Option<String>,
}

/// A saved study in the archive, by id and version.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SavedRef {
    pub id: String,
    /// The latest if absent (in a request); always given in an answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<i64>,
}

/// `POST /api/v1/studies` of a saved study: run version `saved.version` of it, named as
/// the archive names it unless `name` is given.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FromSaved {
    pub saved: SavedRef,
    pub name: Option<String>,
}

/// A study in a list.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct StudySummary {
    pub id: String,
    pub name: String,
    pub owner: String,
    pub status: String,
    pub members_total: u64,
    pub created_at: String,
    pub finished_at: Option<String>,
}

impl From<&StudyRow> for StudySummary {
    fn from(row: &StudyRow) -> Self {
        StudySummary {
            id: row.id.clone(),
            name: row.name.clone(),
            owner: row.owner.clone(),
            status: row.status.clone(),
            members_total: row.members_total as u64,
            created_at: row.created_at.clone(),
            finished_at: row.finished_at.clone(),
        }
    }
}

#[derive(Debug, Serialize, ToSchema)]
pub struct StudyPage {
    pub items: Vec<StudySummary>,
    pub next_cursor: Option<String>,
}

/// One member of a study.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct MemberItem {
    pub index: u32,
    /// The values it sets, by path.
    #[schema(value_type = Object)]
    pub parameters: Map<String, Value>,
    pub status: String,
    pub attempts: i64,
    /// The job that holds its trace, when it was kept or re-run.
    pub job_id: Option<String>,
    #[schema(value_type = Option<Object>)]
    pub metrics: Option<BTreeMap<String, f64>>,
    pub verdicts: Option<Vec<super::results::MemberVerdict>>,
    /// Why its run failed.
    pub error: Option<String>,
    #[schema(value_type = Option<Object>)]
    pub receipt: Option<Value>,
    pub duration_s: Option<f64>,
}

impl MemberItem {
    pub fn new(columns: &[String], row: &MemberRow) -> MemberItem {
        let parameters = columns
            .iter()
            .zip(row.values())
            .filter_map(|(c, v)| Some((c.clone(), v?)))
            .collect();
        let result: Option<MemberResult> = row
            .result
            .as_deref()
            .and_then(|r| serde_json::from_str(r).ok());
        let (metrics, verdicts, error) = match result {
            Some(MemberResult::Succeeded { metrics, verdicts }) => {
                (Some(metrics), Some(verdicts), None)
            }
            Some(MemberResult::Failed { error }) => (None, None, Some(error)),
            None => (None, None, None),
        };
        MemberItem {
            index: row.idx as u32,
            parameters,
            status: row.status.clone(),
            attempts: row.attempts,
            job_id: row.job_id.clone(),
            metrics,
            verdicts,
            error,
            receipt: row.receipt.as_deref().map(stored_json),
            duration_s: row.duration_s,
        }
    }
}

#[derive(Debug, Serialize, ToSchema)]
pub struct MemberPage {
    pub items: Vec<MemberItem>,
    pub next_cursor: Option<String>,
}

/// `GET /api/v1/studies/{id}/members`, as sent.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct MembersQuery {
    /// A metric (`peak_pressure_mpa`, `energy.input_kj`) or `<verdict>_margin`; prefix `-`
    /// for descending. By index if absent.
    #[param(value_type = Option<MemberSort>, inline)]
    sort: Option<String>,
    /// Only members in this status.
    #[param(value_type = Option<crate::jobs::model::JobStatus>)]
    status: Option<String>,
    /// `<verdict>` (passed) or `!<verdict>` (failed): only members that ran and so judged.
    #[param(value_type = Option<VerdictFilter>, inline)]
    verdict: Option<String>,
    /// Page size, 1 to 1000 (default 100).
    #[param(value_type = Option<i64>, minimum = 1, maximum = 1000)]
    limit: Option<String>,
    /// The `next_cursor` of the previous page.
    #[param(pattern = r"^-?[0-9]{1,18}$")]
    cursor: Option<String>,
}

/// A string schema of exactly `values`.
fn one_of_strings(values: impl IntoIterator<Item = String>) -> RefOr<Schema> {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(values))
        .into()
}

/// `sort`: `index`, a metric or `<verdict>_margin`, each also with `-` before it.
struct MemberSort;

impl utoipa::PartialSchema for MemberSort {
    fn schema() -> RefOr<Schema> {
        let ascending: Vec<String> = std::iter::once("index".to_string())
            .chain(super::results::metric_names().map(str::to_string))
            .chain(VERDICT_NAMES.iter().map(|name| format!("{name}_margin")))
            .collect();
        let descending: Vec<String> = ascending.iter().map(|name| format!("-{name}")).collect();
        one_of_strings(ascending.into_iter().chain(descending))
    }
}

/// `verdict`: a verdict, or `!` and a verdict.
struct VerdictFilter;

impl utoipa::PartialSchema for VerdictFilter {
    fn schema() -> RefOr<Schema> {
        let passed = VERDICT_NAMES.iter().map(|name| name.to_string());
        let failed = VERDICT_NAMES.iter().map(|name| format!("!{name}"));
        one_of_strings(passed.chain(failed))
    }
}

impl MembersQuery {
    pub fn parse(&self) -> Result<MemberQuery, Vec<FieldError>> {
        let mut c = Checker::new();
        let page = crate::pagination::PageRequest::parse(
            self.limit.as_deref(),
            self.cursor.as_deref(),
            DEFAULT_PAGE,
            MAX_PAGE,
            &mut c,
        );
        let sort = self.sort.as_deref().and_then(|sort| {
            let (descending, name) = match sort.strip_prefix('-') {
                Some(name) => (true, name),
                None => (false, sort),
            };
            let known = super::results::metric_names().any(|m| m == name)
                || VERDICT_NAMES
                    .iter()
                    .any(|v| name.strip_suffix("_margin") == Some(v));
            if !known && name != "index" {
                c.push(
                    "sort",
                    format!(
                        "unknown {name:?}: sort by index, a metric ({}) or <verdict>_margin",
                        super::results::metric_names()
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                );
            }
            (known && name != "index").then(|| (name.to_string(), descending))
        });
        let statuses = ["queued", "running", "succeeded", "failed", "cancelled"];
        if let Some(status) = &self.status
            && !statuses.contains(&status.as_str())
        {
            c.push("status", format!("one of {}", statuses.join(", ")));
        }
        let verdict = self.verdict.as_deref().and_then(|v| {
            let (passed, name) = match v.strip_prefix('!') {
                Some(name) => (false, name),
                None => (true, v),
            };
            let bit = VERDICT_NAMES.iter().position(|n| *n == name);
            if bit.is_none() {
                c.push(
                    "verdict",
                    format!(
                        "a verdict ({}), ! before it for failed",
                        VERDICT_NAMES.join(", ")
                    ),
                );
            }
            bit.map(|bit| (bit as u32, passed))
        });
        c.into_result(MemberQuery {
            status: self.status.clone(),
            verdict,
            sort,
            // The cursor is the offset of the next page: sorted pages have no row key.
            offset: page.cursor.unwrap_or(0).max(0),
            limit: page.fetch(),
        })
    }
}

/// `GET /api/v1/studies`, as sent.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct StudyListQuery {
    /// Page size, 1 to 500 (default 50).
    #[param(value_type = Option<i64>, minimum = 1, maximum = 500)]
    limit: Option<String>,
    /// The `next_cursor` of the previous page.
    #[param(pattern = r"^-?[0-9]{1,18}$")]
    cursor: Option<String>,
}

impl StudyListQuery {
    pub fn parse(&self) -> Result<crate::pagination::PageRequest, Vec<FieldError>> {
        let mut c = Checker::new();
        let page = crate::pagination::PageRequest::parse(
            self.limit.as_deref(),
            self.cursor.as_deref(),
            50,
            500,
            &mut c,
        );
        c.into_result(page)
    }
}
