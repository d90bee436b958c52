//! `/api/v1/scenarios`: the team-shared archive of named, versioned scenarios.

use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use sim_core::{FieldError, ValidScenario};
use utoipa::IntoParams;

use super::diff;
use super::model::{
    ANONYMOUS, Diff, EXPORT_FORMAT, EXPORT_FORMAT_VERSION, ExportFile, ExportedScenario,
    ExportedVersion, MAX_AUTHOR_CHARS, Metadata, ScenarioBody, ScenarioPage, ScenarioSummary,
    ScenarioVersion, VersionList, VersionRow, VersionSummary, name_problem,
};
use super::store::{self, NewVersion, Write};
use crate::app::AppState;
use crate::error::{ApiJson, ApiQuery, AppError, Problem};
use crate::input;
use crate::page::PageRequest;

const DEFAULT_PAGE: i64 = 20;
const MAX_PAGE: i64 = 100;
/// Longest accepted search text, characters.
const MAX_QUERY_CHARS: usize = 200;
/// The header that names the author of a write that names none.
const USER_HEADER: &str = "x-csdlab-user";

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/scenarios", post(create).get(list))
        .route("/scenarios/import", post(import))
        .route("/scenarios/diff", get(jobs_diff))
        .route("/scenarios/{id}", get(read).put(update).delete(delete))
        .route("/scenarios/{id}/versions", get(versions))
        .route("/scenarios/{id}/versions/{version}", get(version))
        .route("/scenarios/{id}/versions/{a}/diff/{b}", get(versions_diff))
        .route("/scenarios/{id}/export", get(export))
}

/// The author for a write that names none: the `X-Csdlab-User` header, else "anonymous".
fn default_author(headers: &HeaderMap) -> Result<String, AppError> {
    let Some(value) = headers.get(USER_HEADER) else {
        return Ok(ANONYMOUS.to_string());
    };
    match value.to_str().map(str::trim) {
        Ok(user) if !user.is_empty() && user.chars().count() <= MAX_AUTHOR_CHARS => {
            Ok(user.to_string())
        }
        _ => Err(AppError::invalid(
            "X-Csdlab-User",
            format!("must be 1 to {MAX_AUTHOR_CHARS} visible ASCII characters"),
        )),
    }
}

/// A scenario document resolved and validated; its errors get `prefix` before their path
/// (empty: paths relative to the scenario, as `POST /api/v1/jobs` names them).
fn resolve(
    prefix: &str,
    document: Option<serde_json::Value>,
    errors: &mut Vec<FieldError>,
) -> Option<ValidScenario> {
    let Some(document) = document else {
        let field = match prefix {
            "" => "scenario",
            nested => nested.trim_end_matches('.'),
        };
        errors.push(FieldError::new(field, "required: the scenario document"));
        return None;
    };
    match input::scenario(document) {
        Ok(valid) => Some(valid),
        Err(found) => {
            errors.extend(found.into_iter().map(|e| {
                let field = format!("{prefix}{}", e.field);
                FieldError::new(field.trim_end_matches('.'), e.message)
            }));
            None
        }
    }
}

/// A POST or PUT body checked whole: every bad field at once. Scenario fields are named
/// relative to the scenario, as `POST /api/v1/jobs` names them.
fn checked(body: ScenarioBody, headers: &HeaderMap) -> Result<(Metadata, String), AppError> {
    let author = default_author(headers)?;
    let mut errors = Vec::new();
    let metadata = Metadata::check(
        "",
        body.name,
        body.description,
        body.tags,
        body.author,
        &author,
        &mut errors,
    );
    let scenario = resolve("", body.scenario, &mut errors);
    match (metadata, scenario) {
        (Some(metadata), Some(scenario)) if errors.is_empty() => {
            Ok((metadata, input::stored(&scenario)))
        }
        _ => Err(AppError::Invalid(errors)),
    }
}

fn name_taken(name: &str, other: &str) -> AppError {
    AppError::Conflict(format!(
        "the archive already has a scenario named {name:?} (id {other}); names are unique \
         ignoring case: choose another name or update that scenario"
    ))
}

fn no_scenario(id: &str) -> AppError {
    AppError::NotFound(format!("there is no archived scenario {id}"))
}

/// The answer to a write: the version written, with `Location` if it is new.
fn written(row: &VersionRow, status: StatusCode, changed: bool) -> Response {
    let mut resource = ScenarioVersion::new(row, row.version);
    resource.changed = Some(changed);
    let location = format!(
        "/api/v1/scenarios/{}/versions/{}",
        row.scenario_id, row.version
    );
    (status, [(header::LOCATION, location)], Json(resource)).into_response()
}

/// Archive a new scenario (version 1).
#[utoipa::path(post, path = "/api/v1/scenarios", tag = "scenarios", request_body = ScenarioBody,
    params(("X-Csdlab-User" = Option<String>, Header,
            description = "The author when the body names none (default \"anonymous\"). \
                           csdlab has no accounts yet: this is a label, not an identity.")),
    responses(
        (status = 201, description = "Stored as version 1", body = ScenarioVersion,
         headers(("Location" = String, description = "The version's URL"))),
        (status = 400, description = "Malformed JSON", body = Problem),
        (status = 409, description = "The name is taken (ignoring case)", body = Problem),
        (status = 422, description = "Invalid fields, scenario fields by their path", body = Problem),
    ))]
pub async fn create(
    State(state): State<AppState>,
    headers: HeaderMap,
    ApiJson(body): ApiJson<ScenarioBody>,
) -> Result<Response, AppError> {
    let (metadata, scenario) = checked(body, &headers)?;
    let id = uuid::Uuid::now_v7().to_string();
    let version = NewVersion {
        version: 1,
        metadata,
        scenario,
        created_at: None,
    };
    match store::create(&state.db, &id, std::slice::from_ref(&version)).await? {
        Write::Done { latest } => {
            tracing::info!(scenario = %id, name = %latest.name, "scenario archived");
            Ok(written(&latest, StatusCode::CREATED, true))
        }
        Write::NameTaken { other } => Err(name_taken(&version.metadata.name, &other)),
        Write::NotFound | Write::Unchanged { .. } => Err(AppError::Internal(
            "a new scenario was not created".to_string(),
        )),
    }
}

/// Write a new version of a scenario: same body as POST; name, description and tags are
/// replaced. A body equal to the latest version (author aside) makes no new version.
#[utoipa::path(put, path = "/api/v1/scenarios/{id}", tag = "scenarios", request_body = ScenarioBody,
    params(("id" = String, Path, description = "Scenario id"),
           ("X-Csdlab-User" = Option<String>, Header,
            description = "The author when the body names none (default \"anonymous\")")),
    responses(
        (status = 201, description = "A new version", body = ScenarioVersion,
         headers(("Location" = String, description = "The version's URL"))),
        (status = 200, description = "Nothing changed: the latest version, `changed: false`",
         body = ScenarioVersion),
        (status = 404, body = Problem),
        (status = 409, description = "The new name is taken", body = Problem),
        (status = 422, body = Problem),
    ))]
pub async fn update(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
    ApiJson(body): ApiJson<ScenarioBody>,
) -> Result<Response, AppError> {
    let (metadata, scenario) = checked(body, &headers)?;
    match store::update(&state.db, &id, &metadata, &scenario).await? {
        Write::Done { latest } => {
            tracing::info!(scenario = %id, version = latest.version, "scenario version archived");
            Ok(written(&latest, StatusCode::CREATED, true))
        }
        Write::Unchanged { latest } => Ok(written(&latest, StatusCode::OK, false)),
        Write::NameTaken { other } => Err(name_taken(&metadata.name, &other)),
        Write::NotFound => Err(no_scenario(&id)),
    }
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Text to find in the name or description (case-insensitive substring).
    q: Option<String>,
    /// Only scenarios with this tag (ignoring case).
    tag: Option<String>,
    /// Page size, 1 to 100 (default 20).
    limit: Option<String>,
    /// The `next_cursor` of the previous page.
    cursor: Option<String>,
}

/// Archived scenarios, most recently changed first, a page at a time.
#[utoipa::path(get, path = "/api/v1/scenarios", tag = "scenarios", params(ListQuery),
    responses((status = 200, body = ScenarioPage), (status = 422, body = Problem)))]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<ListQuery>,
) -> Result<Json<ScenarioPage>, AppError> {
    let mut errors = Vec::new();
    let text = query.q.as_deref().map(str::trim).filter(|q| !q.is_empty());
    if text.is_some_and(|q| q.chars().count() > MAX_QUERY_CHARS) {
        errors.push(FieldError::new(
            "q",
            format!("must be at most {MAX_QUERY_CHARS} characters"),
        ));
    }
    let tag = query
        .tag
        .as_deref()
        .map(str::trim)
        .filter(|t| !t.is_empty());
    let page = PageRequest::parse(
        query.limit.as_deref(),
        query.cursor.as_deref(),
        DEFAULT_PAGE,
        MAX_PAGE,
        &mut errors,
    );
    if !errors.is_empty() {
        return Err(AppError::Invalid(errors));
    }
    let mut rows = store::list(&state.db, text, tag, page.cursor, page.fetch()).await?;
    let next_cursor = page.next_cursor(&mut rows, |row| row.touched);
    Ok(Json(ScenarioPage {
        items: rows.iter().map(ScenarioSummary::from).collect(),
        next_cursor,
    }))
}

/// Version `version` (a path segment; `None`: the latest) of scenario `id`, with the
/// scenario's latest version number, or 404.
async fn find_version(
    state: &AppState,
    id: &str,
    version: Option<&str>,
) -> Result<(VersionRow, i64), AppError> {
    let latest = store::get(&state.db, id)
        .await?
        .ok_or_else(|| no_scenario(id))?
        .latest_version;
    let missing = || {
        AppError::NotFound(format!(
            "scenario {id} has no version {}; its versions are 1 to {latest}",
            version.map_or_else(|| latest.to_string(), str::to_string)
        ))
    };
    let number = match version {
        Some(version) => version.parse::<i64>().map_err(|_| missing())?,
        None => latest,
    };
    let row = store::version(&state.db, id, number)
        .await?
        .ok_or_else(missing)?;
    Ok((row, latest))
}

/// The latest version of a scenario, with its document.
#[utoipa::path(get, path = "/api/v1/scenarios/{id}", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 200, body = ScenarioVersion), (status = 404, body = Problem)))]
pub async fn read(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<ScenarioVersion>, AppError> {
    let (row, latest) = find_version(&state, &id, None).await?;
    Ok(Json(ScenarioVersion::new(&row, latest)))
}

/// One version of a scenario, with its document.
#[utoipa::path(get, path = "/api/v1/scenarios/{id}/versions/{version}", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id"),
           ("version" = i64, Path, description = "Version number, from 1")),
    responses((status = 200, body = ScenarioVersion), (status = 404, body = Problem)))]
pub async fn version(
    State(state): State<AppState>,
    Path((id, version)): Path<(String, String)>,
) -> Result<Json<ScenarioVersion>, AppError> {
    let (row, latest) = find_version(&state, &id, Some(&version)).await?;
    Ok(Json(ScenarioVersion::new(&row, latest)))
}

/// A scenario's history, newest first (documents left out).
#[utoipa::path(get, path = "/api/v1/scenarios/{id}/versions", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 200, body = VersionList), (status = 404, body = Problem)))]
pub async fn versions(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<VersionList>, AppError> {
    let rows = store::versions(&state.db, &id).await?;
    if rows.is_empty() {
        return Err(no_scenario(&id));
    }
    Ok(Json(VersionList {
        items: rows.iter().map(VersionSummary::from).collect(),
    }))
}

fn diff_of(a: &str, b: &str) -> Result<Json<Diff>, AppError> {
    let changes = diff::changes(a, b)
        .map_err(|error| AppError::Internal(format!("a stored scenario is not JSON: {error}")))?;
    Ok(Json(Diff { changes }))
}

/// Every field that differs between two versions of a scenario, by dotted path, with
/// both values, in document order. Lists (breakpoints, speed tables) and the feedforward
/// choice are compared whole at their own path.
#[utoipa::path(get, path = "/api/v1/scenarios/{id}/versions/{a}/diff/{b}", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id"),
           ("a" = i64, Path, description = "The first version: the `a` values"),
           ("b" = i64, Path, description = "The second version: the `b` values")),
    responses((status = 200, body = Diff), (status = 404, body = Problem)))]
pub async fn versions_diff(
    State(state): State<AppState>,
    Path((id, a, b)): Path<(String, String, String)>,
) -> Result<Json<Diff>, AppError> {
    let (a, _) = find_version(&state, &id, Some(&a)).await?;
    let (b, _) = find_version(&state, &id, Some(&b)).await?;
    diff_of(&a.scenario, &b.scenario)
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct JobsDiffQuery {
    /// The first job's id: the `a` values.
    a_job: Option<String>,
    /// The second job's id: the `b` values.
    b_job: Option<String>,
}

/// Every scenario field that differs between the documents two jobs ran (the compare
/// view), in the same form as a version diff.
#[utoipa::path(get, path = "/api/v1/scenarios/diff", tag = "scenarios", params(JobsDiffQuery),
    responses((status = 200, body = Diff), (status = 404, body = Problem),
              (status = 422, description = "a_job or b_job missing", body = Problem)))]
pub async fn jobs_diff(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<JobsDiffQuery>,
) -> Result<Json<Diff>, AppError> {
    let (Some(a), Some(b)) = (query.a_job, query.b_job) else {
        return Err(AppError::Invalid(vec![
            FieldError::new("a_job", "required: two job ids, a_job and b_job"),
            FieldError::new("b_job", "required: two job ids, a_job and b_job"),
        ]));
    };
    let a = crate::jobs::routes::find(&state, &a).await?;
    let b = crate::jobs::routes::find(&state, &b).await?;
    diff_of(&a.scenario, &b.scenario)
}

/// Delete a scenario and all its versions. Jobs that ran it stay, with the document they
/// ran and their `scenario_id`/`scenario_version`.
#[utoipa::path(delete, path = "/api/v1/scenarios/{id}", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 204, description = "Deleted"), (status = 404, body = Problem)))]
pub async fn delete(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    if !store::delete(&state.db, &id).await? {
        return Err(no_scenario(&id));
    }
    tracing::info!(scenario = %id, "scenario deleted");
    Ok(StatusCode::NO_CONTENT)
}

/// A file name made of the scenario's name.
fn file_name(name: &str) -> String {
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

/// The scenario and its whole history as a JSON file (`Content-Disposition: attachment`)
/// that `POST /api/v1/scenarios/import` takes on any csdlab server.
#[utoipa::path(get, path = "/api/v1/scenarios/{id}/export", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 200, body = ExportFile), (status = 404, body = Problem)))]
pub async fn export(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let scenario = store::get(&state.db, &id)
        .await?
        .ok_or_else(|| no_scenario(&id))?;
    let mut rows = store::versions(&state.db, &id).await?;
    rows.reverse();
    let tags = |text: &str| serde_json::from_str(text).ok();
    let file = ExportFile {
        format: Some(EXPORT_FORMAT.to_string()),
        format_version: Some(EXPORT_FORMAT_VERSION),
        scenario: Some(ExportedScenario {
            name: Some(scenario.name.clone()),
            description: Some(scenario.description),
            tags: tags(&scenario.tags),
            author: Some(scenario.author),
            created_at: Some(scenario.created_at),
        }),
        versions: Some(
            rows.into_iter()
                .map(|row| ExportedVersion {
                    version: Some(row.version),
                    created_at: Some(row.created_at),
                    author: Some(row.author),
                    tags: tags(&row.tags),
                    name: Some(row.name),
                    description: Some(row.description),
                    scenario: serde_json::from_str(&row.scenario).ok(),
                })
                .collect(),
        ),
    };
    let disposition = format!("attachment; filename=\"{}\"", file_name(&scenario.name));
    let mut response = Json(file).into_response();
    if let Ok(disposition) = HeaderValue::from_str(&disposition) {
        response
            .headers_mut()
            .insert(header::CONTENT_DISPOSITION, disposition);
    }
    Ok(response)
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

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ImportQuery {
    /// Store the scenario under this name instead (its latest version takes it), e.g.
    /// when the archive already has one by the file's name.
    rename: Option<String>,
}

/// Every version of an export file checked (documents validated like any input), paths
/// relative to the file; nothing is stored unless all of it is good.
fn checked_import(file: ExportFile, rename: Option<String>) -> Result<Vec<NewVersion>, AppError> {
    let mut errors = Vec::new();
    if file.format.as_deref() != Some(EXPORT_FORMAT) {
        errors.push(FieldError::new(
            "format",
            format!("must be {EXPORT_FORMAT:?}"),
        ));
    }
    if file.format_version != Some(EXPORT_FORMAT_VERSION) {
        errors.push(FieldError::new(
            "format_version",
            format!("must be {EXPORT_FORMAT_VERSION}; this server reads no other"),
        ));
    }
    if file.scenario.is_none() {
        errors.push(FieldError::new(
            "scenario",
            "required: the scenario's current name, tags and author",
        ));
    }
    let rename = rename.map(|name| name.trim().to_string());
    if let Some(problem) = rename.as_deref().and_then(name_problem) {
        errors.push(FieldError::new("rename", problem));
    }
    let versions = file.versions.unwrap_or_default();
    if versions.is_empty() {
        errors.push(FieldError::new(
            "versions",
            "required: at least one version",
        ));
    }
    let count = versions.len();
    let mut checked = Vec::with_capacity(count);
    for (index, version) in versions.into_iter().enumerate() {
        let prefix = format!("versions[{index}].");
        let expected = index as i64 + 1;
        if version.version != Some(expected) {
            errors.push(FieldError::new(
                format!("{prefix}version"),
                format!("must be {expected}: versions are numbered 1, 2, 3… oldest first"),
            ));
        }
        let created_at = version.created_at.filter(|at| is_timestamp(at));
        if created_at.is_none() {
            errors.push(FieldError::new(
                format!("{prefix}created_at"),
                "required: an RFC 3339 UTC timestamp like 2025-01-31T12:00:00.000Z",
            ));
        }
        let name = match &rename {
            Some(rename) if index + 1 == count => Some(rename.clone()),
            _ => version.name,
        };
        if version.author.is_none() {
            errors.push(FieldError::new(
                format!("{prefix}author"),
                "required: who wrote this version",
            ));
        }
        let metadata = Metadata::check(
            &prefix,
            name,
            version.description,
            version.tags,
            version.author,
            ANONYMOUS,
            &mut errors,
        );
        let scenario = resolve(&format!("{prefix}scenario."), version.scenario, &mut errors);
        if let (Some(metadata), Some(scenario)) = (metadata, scenario) {
            checked.push(NewVersion {
                version: expected,
                metadata,
                scenario: input::stored(&scenario),
                created_at,
            });
        }
    }
    if errors.is_empty() {
        Ok(checked)
    } else {
        Err(AppError::Invalid(errors))
    }
}

/// Import an export file: the scenario with its history, the same version numbers,
/// authors and timestamps, under a new id. All of it or (any error) nothing.
#[utoipa::path(post, path = "/api/v1/scenarios/import", tag = "scenarios",
    request_body = ExportFile, params(ImportQuery),
    responses(
        (status = 201, description = "Imported; the latest version", body = ScenarioVersion,
         headers(("Location" = String, description = "The latest version's URL"))),
        (status = 400, description = "Malformed JSON", body = Problem),
        (status = 409, description = "The name is taken: pass `rename`", body = Problem),
        (status = 422, description = "Invalid file: every bad field, by its path in the file",
         body = Problem),
    ))]
pub async fn import(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<ImportQuery>,
    ApiJson(file): ApiJson<ExportFile>,
) -> Result<Response, AppError> {
    let versions = checked_import(file, query.rename)?;
    let id = uuid::Uuid::now_v7().to_string();
    match store::create(&state.db, &id, &versions).await? {
        Write::Done { latest } => {
            tracing::info!(scenario = %id, versions = versions.len(), "scenario imported");
            Ok(written(&latest, StatusCode::CREATED, true))
        }
        Write::NameTaken { other } => {
            let name = &versions.last().expect("checked").metadata.name;
            Err(AppError::Conflict(format!(
                "the archive already has a scenario named {name:?} (id {other}); \
                 import it under another name with ?rename=NEW%20NAME"
            )))
        }
        Write::NotFound | Write::Unchanged { .. } => {
            Err(AppError::Internal("an import was not created".to_string()))
        }
    }
}

/// The scenario a job from the archive runs: version `version` (the latest if `None`)
/// of scenario `id`, validated again, or the field errors that say why not.
pub async fn to_run(
    state: &AppState,
    id: &str,
    version: Option<i64>,
) -> Result<Result<(ValidScenario, i64), Vec<FieldError>>, AppError> {
    let Some(scenario) = store::get(&state.db, id).await? else {
        return Ok(Err(vec![FieldError::new(
            "scenario_id",
            format!("there is no archived scenario {id}"),
        )]));
    };
    let number = version.unwrap_or(scenario.latest_version);
    let Some(row) = store::version(&state.db, id, number).await? else {
        return Ok(Err(vec![FieldError::new(
            "version",
            format!(
                "scenario {id} has no version {number}; its versions are 1 to {}",
                scenario.latest_version
            ),
        )]));
    };
    let document: serde_json::Value = serde_json::from_str(&row.scenario)
        .map_err(|error| AppError::Internal(format!("a stored scenario is not JSON: {error}")))?;
    Ok(input::scenario(document)
        .map(|valid| (valid, number))
        .map_err(|errors| {
            errors
                .into_iter()
                .map(|e| FieldError {
                    field: "version".to_string(),
                    message: format!(
                        "the archived document no longer validates: {}: {}",
                        e.field, e.message
                    ),
                })
                .collect()
        }))
}
