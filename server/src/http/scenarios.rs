//! `/api/v1/scenarios`: the team-shared archive of named, versioned scenarios.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{AppError, Problem};
use super::extract::{ApiJson, ApiQuery, ImportJson};
use crate::accounts::Principal;
use crate::app::state::AppState;
use crate::archive::model::{
    Access, Archived, Diff, Draft, JobsDiffQuery, ListQuery, ScenarioBody, ScenarioPage,
    ScenarioSummary, ScenarioVersion, VersionList, VersionRow, VersionSummary,
};
use crate::archive::service::diff_documents;
use crate::archive::transfer::{ExportFile, ImportQuery};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create, list))
        .routes(routes!(import))
        .routes(routes!(jobs_diff))
        .routes(routes!(read, update, delete))
        .routes(routes!(set_access))
        .routes(routes!(versions))
        .routes(routes!(version))
        .routes(routes!(versions_diff))
        .routes(routes!(export))
}

/// The answer to a write: the version written, with `Location`.
fn written(row: &VersionRow, archived: &Archived, status: StatusCode, changed: bool) -> Response {
    let mut resource = ScenarioVersion::new(row, archived);
    resource.changed = Some(changed);
    let location = format!(
        "/api/v1/scenarios/{}/versions/{}",
        row.scenario_id, row.version
    );
    (status, [(header::LOCATION, location)], Json(resource)).into_response()
}

/// The version a body asks to write; a study definition is checked by the studies
/// service, as a study to run would be.
async fn draft(
    state: &AppState,
    principal: &Principal,
    mut body: ScenarioBody,
) -> Result<Draft, AppError> {
    let study = match body.take_study() {
        Some(definition) => Some(state.studies.check_saved(principal, definition).await?),
        None => None,
    };
    Ok(body.parse(&principal.user, study)?)
}

/// Archive a new scenario, or a study definition (version 1).
#[utoipa::path(post, path = "/api/v1/scenarios", tag = "scenarios", request_body = ScenarioBody,
    responses(
        (status = 201, description = "Stored as version 1", body = ScenarioVersion,
         headers(("Location" = String, description = "The version's URL"))),
        (status = 400, description = "Malformed JSON", body = Problem),
        (status = 409, description = "The name is taken (ignoring case, Unicode form and look-alike letters)", body = Problem),
        (status = 422, description = "Invalid fields, scenario fields by their path", body = Problem),
    ))]
async fn create(
    State(state): State<AppState>,
    principal: Principal,
    ApiJson(body): ApiJson<ScenarioBody>,
) -> Result<Response, AppError> {
    let draft = draft(&state, &principal, body).await?;
    let (row, archived) = state.archive.create(&principal, draft).await?;
    Ok(written(&row, &archived, StatusCode::CREATED, true))
}

/// Write a new version of a scenario: same body as POST; name, description and tags are
/// replaced. A body equal to the latest version (author aside) makes no new version.
#[utoipa::path(put, path = "/api/v1/scenarios/{id}", tag = "scenarios", request_body = ScenarioBody,
    params(("id" = String, Path, description = "Scenario id")),
    responses(
        (status = 201, description = "A new version", body = ScenarioVersion,
         headers(("Location" = String, description = "The version's URL"))),
        (status = 200, description = "Nothing changed: the latest version, `changed: false`",
         body = ScenarioVersion),
        (status = 404, body = Problem),
        (status = 409, description = "The new name is taken", body = Problem),
        (status = 422, body = Problem),
    ))]
async fn update(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
    ApiJson(body): ApiJson<ScenarioBody>,
) -> Result<Response, AppError> {
    let draft = draft(&state, &principal, body).await?;
    let (version, archived) = state.archive.update(&principal, &id, draft).await?;
    let status = if version.changed {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok(written(
        &version.version,
        &archived,
        status,
        version.changed,
    ))
}

/// Who may see and change a scenario: `manage` access.
#[utoipa::path(put, path = "/api/v1/scenarios/{id}/access", tag = "scenarios", request_body = Access,
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 200, body = Access), (status = 403, body = Problem),
              (status = 404, body = Problem),
              (status = 422, description = "An unknown user or a bad level, by its path", body = Problem)))]
async fn set_access(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
    ApiJson(access): ApiJson<Access>,
) -> Result<Json<Access>, AppError> {
    let archived = state.archive.set_access(&principal, &id, access).await?;
    Ok(Json(Access {
        visibility: archived.row.visibility,
        grants: archived.grants,
    }))
}

/// Archived scenarios, most recently changed first, a page at a time.
#[utoipa::path(get, path = "/api/v1/scenarios", tag = "scenarios", params(ListQuery),
    responses((status = 200, body = ScenarioPage), (status = 422, body = Problem)))]
async fn list(
    State(state): State<AppState>,
    principal: Principal,
    ApiQuery(query): ApiQuery<ListQuery>,
) -> Result<Json<ScenarioPage>, AppError> {
    let (rows, next_cursor) = state.archive.list(&principal, &query.parse()?).await?;
    Ok(Json(ScenarioPage {
        items: rows.iter().map(ScenarioSummary::from).collect(),
        next_cursor,
    }))
}

/// The latest version of a scenario, with its document.
#[utoipa::path(get, path = "/api/v1/scenarios/{id}", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 200, body = ScenarioVersion), (status = 404, body = Problem)))]
async fn read(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<Json<ScenarioVersion>, AppError> {
    let (row, archived) = state.archive.version(&principal, &id, None).await?;
    Ok(Json(ScenarioVersion::new(&row, &archived)))
}

/// One version of a scenario, with its document.
#[utoipa::path(get, path = "/api/v1/scenarios/{id}/versions/{version}", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id"),
           ("version" = i64, Path, description = "Version number, from 1")),
    responses((status = 200, body = ScenarioVersion), (status = 404, body = Problem)))]
async fn version(
    State(state): State<AppState>,
    principal: Principal,
    Path((id, version)): Path<(String, String)>,
) -> Result<Json<ScenarioVersion>, AppError> {
    let (row, archived) = state
        .archive
        .version(&principal, &id, Some(&version))
        .await?;
    Ok(Json(ScenarioVersion::new(&row, &archived)))
}

/// A scenario's history, newest first (documents left out).
#[utoipa::path(get, path = "/api/v1/scenarios/{id}/versions", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 200, body = VersionList), (status = 404, body = Problem)))]
async fn versions(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<Json<VersionList>, AppError> {
    let rows = state.archive.versions(&principal, &id).await?;
    Ok(Json(VersionList {
        items: rows.iter().map(VersionSummary::from).collect(),
    }))
}

/// Every field that differs between two versions of a scenario, by dotted path, with
/// both values, in document order. Lists (breakpoints, speed tables) and the feedforward
/// choice are compared whole at their own path.
#[utoipa::path(get, path = "/api/v1/scenarios/{id}/versions/{a}/diff/{b}", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id"),
           ("a" = i64, Path, description = "The first version: the `a` values"),
           ("b" = i64, Path, description = "The second version: the `b` values")),
    responses((status = 200, body = Diff), (status = 404, body = Problem)))]
async fn versions_diff(
    State(state): State<AppState>,
    principal: Principal,
    Path((id, a, b)): Path<(String, String, String)>,
) -> Result<Json<Diff>, AppError> {
    let changes = state.archive.diff_versions(&principal, &id, &a, &b).await?;
    Ok(Json(Diff { changes }))
}

/// Every scenario field that differs between the documents two jobs ran (the compare
/// view), in the same form as a version diff.
#[utoipa::path(get, path = "/api/v1/scenarios/diff", tag = "scenarios", params(JobsDiffQuery),
    responses((status = 200, body = Diff), (status = 404, body = Problem),
              (status = 422, description = "a_job or b_job missing", body = Problem)))]
async fn jobs_diff(
    State(state): State<AppState>,
    _principal: Principal,
    ApiQuery(query): ApiQuery<JobsDiffQuery>,
) -> Result<Json<Diff>, AppError> {
    let (a, b) = query.parse()?;
    let a = state.jobs.get(&a).await?;
    let b = state.jobs.get(&b).await?;
    let changes = diff_documents(&a.scenario, &b.scenario)?;
    Ok(Json(Diff { changes }))
}

/// Delete a scenario and all its versions. Jobs that ran it stay, with the document they
/// ran and their `scenario_id`/`scenario_version`.
#[utoipa::path(delete, path = "/api/v1/scenarios/{id}", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 204, description = "Deleted"), (status = 404, body = Problem)))]
async fn delete(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    state.archive.delete(&principal, &id).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The scenario and its whole history as a JSON file (`Content-Disposition: attachment`)
/// that `POST /api/v1/scenarios/import` takes on any csdlab server.
#[utoipa::path(get, path = "/api/v1/scenarios/{id}/export", tag = "scenarios",
    params(("id" = String, Path, description = "Scenario id")),
    responses((status = 200, body = ExportFile), (status = 404, body = Problem)))]
async fn export(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let (file, file_name) = state.archive.export(&principal, &id).await?;
    let mut response = Json(file).into_response();
    let disposition = format!("attachment; filename=\"{file_name}\"");
    if let Ok(disposition) = HeaderValue::from_str(&disposition) {
        response
            .headers_mut()
            .insert(header::CONTENT_DISPOSITION, disposition);
    }
    Ok(response)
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
        (status = 413, description = "File over the import limit (`--import-limit-bytes`, \
         default 256 MiB)", body = Problem),
        (status = 422, description = "Invalid file: every bad field, by its path in the file",
         body = Problem),
    ))]
async fn import(
    State(state): State<AppState>,
    principal: Principal,
    ApiQuery(query): ApiQuery<ImportQuery>,
    ImportJson(mut file): ImportJson<ExportFile>,
) -> Result<Response, AppError> {
    let mut studies = Vec::new();
    for definition in file.take_studies() {
        studies.push(match definition {
            Some(definition) => Some(state.studies.check_saved(&principal, definition).await?),
            None => None,
        });
    }
    let (kind, versions) = file.parse(query.rename, &principal.user, studies)?;
    let (row, archived) = state.archive.import(&principal, kind, versions).await?;
    Ok(written(&row, &archived, StatusCode::CREATED, true))
}
