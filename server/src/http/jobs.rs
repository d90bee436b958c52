//! `/api/v1/jobs`: submit, read, list, watch, cancel, delete.

use std::convert::Infallible;
use std::time::Duration;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::Stream;
use futures_util::stream::{self, StreamExt};
use tokio::sync::broadcast::error::RecvError;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{AppError, Problem};
use super::extract::{ApiJson, ApiQuery};
use crate::accounts::Principal;
use crate::app::state::AppState;
use crate::jobs::JobService;
use crate::jobs::events::{EventKind, JobEvent};
use crate::jobs::model::{JobPage, JobResource, JobRow, JobSummary, ListQuery, SubmitJob};
use crate::jobs::service::MAX_IDEMPOTENCY_KEY_BYTES;
use crate::jobs::store::Idempotency;
use crate::jobs::verify::Verification;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(submit, list))
        .routes(routes!(read, delete))
        .routes(routes!(cancel))
        .routes(routes!(pin, unpin))
        .routes(routes!(verify))
        .routes(routes!(events))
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

/// The `Idempotency-Key` header, if one was sent.
fn idempotency_key(headers: &HeaderMap) -> Result<Option<&str>, AppError> {
    headers
        .get("idempotency-key")
        .map(|value| {
            value.to_str().map_err(|_| {
                AppError::invalid(
                    "Idempotency-Key",
                    format!("must be 1 to {MAX_IDEMPOTENCY_KEY_BYTES} visible ASCII characters"),
                )
            })
        })
        .transpose()
}

/// Submit a scenario to run.
#[utoipa::path(post, path = "/api/v1/jobs", tag = "jobs", request_body = SubmitJob,
    params(("Idempotency-Key" = Option<String>, Header,
            description = "A retried POST with the same key returns the same job")),
    responses(
        (status = 202, description = "Queued; stored before this answer", body = JobResource,
         headers(("Location" = String, description = "The job's URL"))),
        (status = 400, description = "Malformed JSON", body = Problem),
        (status = 413, description = "Body over 8 MiB", body = Problem),
        (status = 422, description = "Invalid scenario: every bad field", body = Problem),
        (status = 429, description = "Queue full; see Retry-After", body = Problem),
    ))]
async fn submit(
    State(state): State<AppState>,
    principal: Principal,
    headers: HeaderMap,
    ApiJson(body): ApiJson<serde_json::Value>,
) -> Result<Response, AppError> {
    let key = idempotency_key(&headers)?;
    // A key stands for one request: the body it came with, as a hash.
    let body_sha256 = crate::accounts::secrets::sha256_hex(&body.to_string());
    let idempotency = key.map(|key| Idempotency {
        key,
        body_sha256: &body_sha256,
    });
    // Reading the scenario is CPU work that grows with it (a two-hour recording is tens of
    // milliseconds): off the async threads, as the recording preview is.
    let request = tokio::task::spawn_blocking(move || {
        crate::input::from_value::<SubmitJob>(body)
            .map_err(|error| AppError::Invalid(vec![error]))?
            .parse()
            .map_err(AppError::from)
    })
    .await
    .map_err(|e| AppError::internal(format!("reading the submission panicked: {e}")))??;
    let submitted = state.jobs.submit(&principal, request, idempotency).await?;
    Ok(accepted(&submitted.job))
}

/// One job.
#[utoipa::path(get, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, body = JobResource), (status = 404, body = Problem)))]
async fn read(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<JobResource>, AppError> {
    Ok(Json(JobResource::from(&state.jobs.get(&id).await?)))
}

/// Jobs, newest first, a page at a time: their summaries (the scenario and the
/// disturbances are in `GET /api/v1/jobs/{id}`).
#[utoipa::path(get, path = "/api/v1/jobs", tag = "jobs", params(ListQuery),
    responses((status = 200, body = JobPage), (status = 422, body = Problem)))]
async fn list(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<ListQuery>,
) -> Result<Json<JobPage>, AppError> {
    let (rows, next_cursor) = state.jobs.list(query.parse()?).await?;
    Ok(Json(JobPage {
        items: rows.into_iter().map(JobSummary::from).collect(),
        next_cursor,
    }))
}

/// Cancel a queued or running job; a running one stops within a second.
#[utoipa::path(post, path = "/api/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, body = JobResource),
              (status = 404, body = Problem),
              (status = 409, description = "The job has already succeeded or failed", body = Problem)))]
async fn cancel(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<Json<JobResource>, AppError> {
    Ok(Json(JobResource::from(
        &state.jobs.cancel(&principal, &id).await?,
    )))
}

/// Delete a job and its trace (a running job is stopped first).
#[utoipa::path(delete, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 204, description = "Deleted"), (status = 404, body = Problem)))]
async fn delete(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    state.jobs.delete(&principal, &id).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// Pin a job: trace retention (`--trace-retention-days`) keeps its trace. Its owner or
/// an admin, as for deleting it.
#[utoipa::path(put, path = "/api/v1/jobs/{id}/pin", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "The job, pinned", body = JobResource),
        (status = 403, body = Problem), (status = 404, body = Problem)))]
async fn pin(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<Json<JobResource>, AppError> {
    let row = state.jobs.set_pinned(&principal, &id, true).await?;
    Ok(Json(JobResource::from(&row)))
}

/// Unpin a job: trace retention may drop its trace once it is old enough.
#[utoipa::path(delete, path = "/api/v1/jobs/{id}/pin", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "The job, not pinned", body = JobResource),
        (status = 403, body = Problem), (status = 404, body = Problem)))]
async fn unpin(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<Json<JobResource>, AppError> {
    let row = state.jobs.set_pinned(&principal, &id, false).await?;
    Ok(Json(JobResource::from(&row)))
}

/// Run a succeeded transient job's stored scenario again and say whether the results
/// are identical to the bit and, if not, by how much. Editors and admins; at most one
/// verification per worker runs at once, under the job time cap. Changes nothing stored.
#[utoipa::path(post, path = "/api/v1/jobs/{id}/verify", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "The comparison", body = Verification),
        (status = 403, body = Problem), (status = 404, body = Problem),
        (status = 409, description = "Not a succeeded transient job, or its stored scenario \
            no longer runs", body = Problem),
        (status = 410, description = "Its trace was dropped by retention", body = Problem)))]
async fn verify(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<Json<Verification>, AppError> {
    Ok(Json(
        state.jobs.verify(&principal, &id, &state.traces).await?,
    ))
}

/// Server-Sent Events: `progress` and `status` events until the job ends.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "text/event-stream of `progress` and `status` \
        events, each with a JSON JobEvent; the stream ends after the final status",
        body = JobEvent, content_type = "text/event-stream"),
        (status = 404, body = Problem)))]
async fn events(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, AppError> {
    // Subscribe before reading the job so that no change falls between the two.
    let receiver = state.jobs.subscribe();
    let row = state.jobs.get(&id).await?;
    let first = JobEvent::status(&row);
    let finished = first.is_final();
    let watch = Watch {
        receiver,
        jobs: state.jobs.clone(),
        shutdown: state.shutdown.clone(),
        id: row.id,
        finished,
    };
    let live = stream::unfold(watch, |mut watch| async move {
        let event = watch.next().await?;
        watch.finished = event.is_final();
        Some((event, watch))
    });
    let stream = stream::once(async move { first })
        .chain(live)
        .map(|event| Ok(to_sse(&event)));
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}

/// One job's events after the first, until it ends, is deleted, or the server stops.
struct Watch {
    receiver: tokio::sync::broadcast::Receiver<JobEvent>,
    jobs: JobService,
    shutdown: tokio_util::sync::CancellationToken,
    id: String,
    finished: bool,
}

impl Watch {
    async fn next(&mut self) -> Option<JobEvent> {
        if self.finished {
            return None;
        }
        loop {
            let received = tokio::select! {
                _ = self.shutdown.cancelled() => return None,
                received = self.receiver.recv() => received,
            };
            return match received {
                Ok(event) if event.id == self.id && event.kind == EventKind::Deleted => None,
                Ok(event) if event.id == self.id => Some(event),
                Ok(_) => continue,
                // Missed events: the job's current state stands in for them.
                Err(RecvError::Lagged(_)) => self
                    .jobs
                    .get(&self.id)
                    .await
                    .ok()
                    .map(|row| JobEvent::status(&row)),
                Err(RecvError::Closed) => None,
            };
        }
    }
}

fn to_sse(event: &JobEvent) -> Event {
    Event::default()
        .event(event.kind.name())
        .data(serde_json::to_string(event).expect("an event serialises"))
}
