//! `/api/v1/jobs`: submit, read, list, watch, cancel, delete.

use std::convert::Infallible;
use std::time::Duration;

use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures_util::Stream;
use futures_util::stream::{self, StreamExt};
use serde::Deserialize;
use sim_core::FieldError;
use tokio::sync::broadcast::error::RecvError;
use utoipa::IntoParams;

use super::events::{EventKind, JobEvent};
use super::model::{JobPage, JobResource, JobRow, JobStatus, SubmitJob, analysis_name};
use super::store::{self, Insert, NewJob};
use super::traces;
use super::worker::StopReason;
use crate::app::AppState;
use crate::error::{ApiJson, ApiQuery, AppError, Problem};
use crate::page::PageRequest;

/// Longest accepted label, characters.
const MAX_LABEL_CHARS: usize = 200;
/// Longest accepted `Idempotency-Key`, bytes.
const MAX_IDEMPOTENCY_KEY_BYTES: usize = 200;
const DEFAULT_PAGE: i64 = 50;
const MAX_PAGE: i64 = 500;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/jobs", post(submit).get(list))
        .route("/jobs/{id}", get(read).delete(delete))
        .route("/jobs/{id}/cancel", post(cancel))
        .route("/jobs/{id}/events", get(events))
        .route("/jobs/{id}/trace", get(traces::trace_json))
        .route("/jobs/{id}/trace.csv", get(traces::trace_csv))
        .route("/jobs/{id}/characteristic", get(traces::characteristic))
}

fn no_job(id: &str) -> AppError {
    AppError::NotFound(format!("there is no job {id}"))
}

pub async fn find(state: &AppState, id: &str) -> Result<JobRow, AppError> {
    store::get(&state.db, id).await?.ok_or_else(|| no_job(id))
}

fn accepted(row: &JobRow) -> Response {
    let location = format!("/api/v1/jobs/{}", row.id);
    (
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(JobResource::from(row)),
    )
        .into_response()
}

/// Submit a scenario to run.
#[utoipa::path(post, path = "/api/v1/jobs", tag = "jobs", request_body = SubmitJob,
    params(("Idempotency-Key" = Option<String>, Header,
            description = "A retried POST with the same key returns the same job")),
    responses(
        (status = 202, description = "Queued; stored before this answer", body = JobResource,
         headers(("Location" = String, description = "The job's URL"))),
        (status = 400, description = "Malformed JSON", body = Problem),
        (status = 413, description = "Body over 1 MiB", body = Problem),
        (status = 422, description = "Invalid scenario: every bad field", body = Problem),
        (status = 429, description = "Queue full; see Retry-After", body = Problem),
    ))]
pub async fn submit(
    State(state): State<AppState>,
    headers: HeaderMap,
    ApiJson(request): ApiJson<SubmitJob>,
) -> Result<Response, AppError> {
    let key = match headers.get("idempotency-key") {
        Some(value) => match value.to_str() {
            Ok(key) if !key.is_empty() && key.len() <= MAX_IDEMPOTENCY_KEY_BYTES => Some(key),
            _ => {
                return Err(AppError::invalid(
                    "Idempotency-Key",
                    format!("must be 1 to {MAX_IDEMPOTENCY_KEY_BYTES} visible ASCII characters"),
                ));
            }
        },
        None => None,
    };
    let mut errors = Vec::new();
    if request
        .label
        .as_ref()
        .is_some_and(|l| l.chars().count() > MAX_LABEL_CHARS)
    {
        errors.push(FieldError::new(
            "label",
            format!("must be at most {MAX_LABEL_CHARS} characters"),
        ));
    }
    if request.version.is_some() && request.scenario_id.is_none() {
        errors.push(FieldError::new("version", "only with scenario_id"));
    }
    // The archived scenario and version this job runs, if it runs one.
    let mut archived = None;
    let scenario = match (request.scenario, request.scenario_id) {
        (Some(document), None) => match crate::input::scenario(document) {
            Ok(valid) => Some(valid),
            Err(scenario_errors) => {
                errors.extend(scenario_errors);
                None
            }
        },
        (None, Some(scenario_id)) => {
            match crate::scenarios::routes::to_run(&state, &scenario_id, request.version).await? {
                Ok((valid, version)) => {
                    archived = Some((scenario_id, version));
                    Some(valid)
                }
                Err(archive_errors) => {
                    errors.extend(archive_errors);
                    None
                }
            }
        }
        (Some(_), Some(_)) => {
            errors.push(FieldError::new(
                "scenario_id",
                "give either scenario or scenario_id, not both",
            ));
            None
        }
        (None, None) => {
            errors.push(FieldError::new(
                "scenario",
                "required: the scenario document to run",
            ));
            None
        }
    };
    let Some(scenario) = scenario.filter(|_| errors.is_empty()) else {
        return Err(AppError::Invalid(errors));
    };
    let document = crate::input::stored(&scenario);
    let id = uuid::Uuid::now_v7().to_string();
    let job = NewJob {
        id: &id,
        analysis: analysis_name(request.analysis),
        label: request.label.as_deref(),
        scenario: &document,
        scenario_id: archived.as_ref().map(|(id, _)| id.as_str()),
        scenario_version: archived.as_ref().map(|(_, version)| *version),
        idempotency_key: key,
    };
    match store::insert(&state.db, job, state.config.queue_cap).await? {
        Insert::Created(row) => {
            tracing::info!(job = %row.id, analysis = %row.analysis, "job queued");
            state.queue.notify_one();
            state.publish(JobEvent::status(&row));
            Ok(accepted(&row))
        }
        Insert::Existing(row) => Ok(accepted(&row)),
        Insert::QueueFull { queued } => Err(AppError::QueueFull { queued }),
    }
}

/// One job.
#[utoipa::path(get, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, body = JobResource), (status = 404, body = Problem)))]
pub async fn read(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<JobResource>, AppError> {
    Ok(Json(JobResource::from(&find(&state, &id).await?)))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Only jobs in this status: queued, running, succeeded, failed or cancelled.
    status: Option<String>,
    /// Page size, 1 to 500 (default 50).
    limit: Option<String>,
    /// The `next_cursor` of the previous page.
    cursor: Option<String>,
}

/// Jobs, newest first, a page at a time.
#[utoipa::path(get, path = "/api/v1/jobs", tag = "jobs", params(ListQuery),
    responses((status = 200, body = JobPage), (status = 422, body = Problem)))]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<ListQuery>,
) -> Result<Json<JobPage>, AppError> {
    let mut errors = Vec::new();
    let status = query.status.as_deref().and_then(|s| {
        let found = JobStatus::ALL
            .into_iter()
            .find(|status| status.as_str() == s);
        if found.is_none() {
            errors.push(FieldError::new("status", format!("unknown status {s:?}")));
        }
        found
    });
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
    let mut rows = store::list(&state.db, status, page.cursor, page.fetch()).await?;
    let next_cursor = page.next_cursor(&mut rows, |row| row.seq);
    Ok(Json(JobPage {
        items: rows.iter().map(JobResource::from).collect(),
        next_cursor,
    }))
}

/// Cancel a queued or running job; a running one stops within a second.
#[utoipa::path(post, path = "/api/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, body = JobResource),
              (status = 404, body = Problem),
              (status = 409, description = "The job has already succeeded or failed", body = Problem)))]
pub async fn cancel(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<JobResource>, AppError> {
    let row = store::cancel(&state.db, &id)
        .await?
        .ok_or_else(|| no_job(&id))?;
    state.stop_run(&id, StopReason::Cancelled);
    match row.status {
        JobStatus::Cancelled => {
            state.publish(JobEvent::status(&row));
            Ok(Json(JobResource::from(&row)))
        }
        status => Err(AppError::Conflict(format!(
            "job {id} has already finished ({}); it cannot be cancelled",
            status.as_str()
        ))),
    }
}

/// Delete a job and its trace (a running job is stopped first).
#[utoipa::path(delete, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 204, description = "Deleted"), (status = 404, body = Problem)))]
pub async fn delete(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    if !store::delete(&state.db, &id).await? {
        return Err(no_job(&id));
    }
    state.stop_run(&id, StopReason::Cancelled);
    state.publish(JobEvent::deleted(&id));
    Ok(StatusCode::NO_CONTENT)
}

/// Server-Sent Events: `progress` and `status` events until the job ends.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "text/event-stream of `progress` and `status` \
        events, each with a JSON JobEvent; the stream ends after the final status",
        body = JobEvent, content_type = "text/event-stream"),
        (status = 404, body = Problem)))]
pub async fn events(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, AppError> {
    // Subscribe before reading the job so that no change falls between the two.
    let receiver = state.events.subscribe();
    let row = find(&state, &id).await?;
    let first = JobEvent::status(&row);
    let finished = first.is_final();
    let live = stream::unfold(
        (receiver, state, finished),
        move |(mut receiver, state, finished)| {
            let id = row.id.clone();
            async move {
                if finished {
                    return None;
                }
                loop {
                    let received = tokio::select! {
                        _ = state.shutdown.cancelled() => return None,
                        received = receiver.recv() => received,
                    };
                    let event = match received {
                        Ok(event) if event.id == id && event.kind == EventKind::Deleted => {
                            return None;
                        }
                        Ok(event) if event.id == id => event,
                        Ok(_) => continue,
                        // Missed events: the job's current state stands in for them.
                        Err(RecvError::Lagged(_)) => match store::get(&state.db, &id).await {
                            Ok(Some(row)) => JobEvent::status(&row),
                            _ => return None,
                        },
                        Err(RecvError::Closed) => return None,
                    };
                    let finished = event.is_final();
                    return Some((event, (receiver, state, finished)));
                }
            }
        },
    );
    let stream = stream::once(async move { first })
        .chain(live)
        .map(|event| Ok(to_sse(&event)));
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}

fn to_sse(event: &JobEvent) -> Event {
    Event::default()
        .event(event.kind.name())
        .data(serde_json::to_string(event).expect("an event serialises"))
}
