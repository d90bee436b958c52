//! `/api/v1/studies`: create, read, list, cancel, delete; the members as pages and as CSV.

use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::convert::Infallible;
use std::time::Duration;

use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::Stream;
use futures_util::stream::{self, StreamExt};
use tokio::sync::broadcast::error::RecvError;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{AppError, Problem};
use super::extract::{ApiJson, ApiQuery};
use crate::accounts::Principal;
use crate::app::state::AppState;
use crate::studies::definition::StudyDefinition;
use crate::studies::events::StudyEvent;
use crate::studies::model::{
    MemberPage, MembersQuery, StudyListQuery, StudyPage, StudyResource, StudySummary,
};
use crate::studies::results::{self, MemberResult};
use crate::studies::service::StudyService;

/// Members read from the store for one piece of the CSV table.
const CSV_PAGE: i64 = 500;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create, list))
        .routes(routes!(read, delete))
        .routes(routes!(cancel))
        .routes(routes!(rerun_member))
        .routes(routes!(members))
        .routes(routes!(members_csv))
        .routes(routes!(events))
}

/// Create a study: its members are expanded and validated now, stored with it, and run
/// by the workers beside single jobs (which go first).
#[utoipa::path(post, path = "/api/v1/studies", tag = "studies", request_body = StudyDefinition,
    responses(
        (status = 202, description = "Created, its members queued", body = StudySummary,
         headers(("Location" = String, description = "The study's URL"))),
        (status = 400, description = "Malformed JSON", body = Problem),
        (status = 422, description = "Invalid definition: every bad field, members by index \
         (`members[12].hydraulics.leakage_coefficient`); nothing stored", body = Problem),
    ))]
async fn create(
    State(state): State<AppState>,
    principal: Principal,
    ApiJson(body): ApiJson<serde_json::Value>,
) -> Result<Response, AppError> {
    let row = state.studies.create(&principal, body).await?;
    let location = format!("/api/v1/studies/{}", row.id);
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(StudySummary::from(&row)),
    )
        .into_response())
}

/// One study: counts by status, pass/fail per verdict, each metric's extremes and the
/// member that reached them, the boundary.
#[utoipa::path(get, path = "/api/v1/studies/{id}", tag = "studies",
    params(("id" = String, Path, description = "Study id")),
    responses((status = 200, body = StudyResource), (status = 404, body = Problem)))]
async fn read(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<StudyResource>, AppError> {
    Ok(Json(state.studies.get(&id).await?))
}

/// Studies, newest first.
#[utoipa::path(get, path = "/api/v1/studies", tag = "studies", params(StudyListQuery),
    responses((status = 200, body = StudyPage), (status = 422, body = Problem)))]
async fn list(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<StudyListQuery>,
) -> Result<Json<StudyPage>, AppError> {
    Ok(Json(state.studies.list(query.parse()?).await?))
}

/// Cancel a running study: no member of it starts any more.
#[utoipa::path(post, path = "/api/v1/studies/{id}/cancel", tag = "studies",
    params(("id" = String, Path, description = "Study id")),
    responses((status = 200, body = StudySummary), (status = 404, body = Problem),
              (status = 409, description = "The study has finished", body = Problem)))]
async fn cancel(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<Json<StudySummary>, AppError> {
    Ok(Json(StudySummary::from(
        &state.studies.cancel(&principal, &id).await?,
    )))
}

/// Re-run a finished member with its trace: a new normal job (queued, listed, its trace
/// kept as any job's) of the member's resolved scenario; the member's `job_id` becomes
/// the new job's, whose `rerun_of` names the member. Editors. Deleting the study later
/// keeps the re-run job.
#[utoipa::path(post, path = "/api/v1/studies/{id}/members/{index}/rerun", tag = "studies",
    params(("id" = String, Path, description = "Study id"),
           ("index" = i64, Path, description = "The member's index")),
    responses(
        (status = 202, description = "The re-run job, queued", body = crate::jobs::model::JobResource,
         headers(("Location" = String, description = "The job's URL"))),
        (status = 403, body = Problem),
        (status = 404, description = "No such study or member", body = Problem),
        (status = 409, description = "The member has not finished", body = Problem),
        (status = 429, description = "Job queue full", body = Problem)))]
async fn rerun_member(
    State(state): State<AppState>,
    principal: Principal,
    Path((id, index)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let member: i64 = index
        .parse()
        .ok()
        .filter(|i: &i64| *i >= 0)
        .ok_or_else(|| AppError::NotFound(format!("study {id} has no member {index:?}")))?;
    let job = state
        .studies
        .rerun(&principal, &state.jobs, &id, member)
        .await?;
    let location = format!("/api/v1/jobs/{}", job.id);
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(crate::jobs::model::JobResource::from(&job)),
    )
        .into_response())
}

/// Delete a study and its members.
#[utoipa::path(delete, path = "/api/v1/studies/{id}", tag = "studies",
    params(("id" = String, Path, description = "Study id")),
    responses((status = 204, description = "Deleted"), (status = 404, body = Problem)))]
async fn delete(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    state.studies.delete(&principal, &id).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// A page of members: sorted by any metric or verdict margin, filtered by status or verdict.
#[utoipa::path(get, path = "/api/v1/studies/{id}/members", tag = "studies",
    params(("id" = String, Path, description = "Study id"), MembersQuery),
    responses((status = 200, body = MemberPage), (status = 404, body = Problem),
              (status = 422, body = Problem)))]
async fn members(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(query): ApiQuery<MembersQuery>,
) -> Result<Json<MemberPage>, AppError> {
    let query = query.parse()?;
    Ok(Json(state.studies.members(&id, query).await?))
}

/// The members table: one row per member, a column per parameter, metric and verdict
/// (`<verdict>_passed`, `<verdict>_margin`), streamed.
#[utoipa::path(get, path = "/api/v1/studies/{id}/members.csv", tag = "studies",
    params(("id" = String, Path, description = "Study id")),
    responses((status = 200, description = "CSV, a header row then one row per member",
               body = String, content_type = "text/csv"),
              (status = 404, body = Problem)))]
async fn members_csv(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let study = state.studies.row(&id).await?;
    let columns = study.columns();
    let header = csv_bytes([results::table_header(&columns)]);
    struct Cursor {
        studies: StudyService,
        id: String,
        next_idx: Option<i64>,
    }
    let cursor = Cursor {
        studies: state.studies.clone(),
        id,
        next_idx: Some(0),
    };
    let rows = stream::unfold(cursor, |mut cursor| async move {
        let from = cursor.next_idx?;
        let page = match cursor
            .studies
            .members_from(&cursor.id, from, CSV_PAGE)
            .await
        {
            Ok(page) => page,
            Err(error) => {
                tracing::warn!(study = %cursor.id, %error, "members table cut short");
                cursor.next_idx = None;
                return Some((Err(std::io::Error::other("members unavailable")), cursor));
            }
        };
        cursor.next_idx =
            (page.len() as i64 == CSV_PAGE).then(|| page.last().map_or(from, |m| m.idx + 1));
        if page.is_empty() {
            return None;
        }
        let records = page.iter().map(|m| {
            let values = m.values();
            let result: Option<MemberResult> = m
                .result
                .as_deref()
                .and_then(|r| serde_json::from_str(r).ok());
            results::table_row(m.idx as u32, &values, &m.status, result.as_ref())
        });
        Some((Ok(csv_bytes(records)), cursor))
    });
    let body = futures_util::StreamExt::chain(
        stream::once(async move { Ok::<_, std::io::Error>(header) }),
        rows,
    );
    Ok((
        [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
        Body::from_stream(body),
    )
        .into_response())
}

/// CSV records as bytes (the csv crate quotes what needs quoting).
fn csv_bytes(records: impl IntoIterator<Item = Vec<String>>) -> Bytes {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for record in records {
        writer.write_record(&record).expect("writing to memory");
    }
    Bytes::from(writer.into_inner().expect("writing to memory"))
}

/// Server-Sent Events: a `progress` event (counts by status) whenever a member finishes,
/// then one `status` event when the study ends; the stream ends after it.
#[utoipa::path(get, path = "/api/v1/studies/{id}/events", tag = "studies",
    params(("id" = String, Path, description = "Study id")),
    responses((status = 200, description = "text/event-stream of `progress` and `status` \
        events, each with a JSON StudyEvent", body = StudyEvent, content_type = "text/event-stream"),
        (status = 404, body = Problem)))]
async fn events(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, AppError> {
    // Subscribe before reading the study so that no change falls between the two.
    let receiver = state.studies.subscribe();
    let first = state
        .studies
        .event(&id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("there is no study {id}")))?;
    struct Watch {
        receiver: tokio::sync::broadcast::Receiver<String>,
        studies: StudyService,
        shutdown: tokio_util::sync::CancellationToken,
        last: Option<StudyEvent>,
    }
    let watch = Watch {
        receiver,
        studies: state.studies.clone(),
        shutdown: state.shutdown.clone(),
        last: Some(first.clone()),
    };
    let live = stream::unfold(watch, |mut watch| async move {
        let last = watch.last.take()?;
        if last.status != "running" {
            return None;
        }
        loop {
            let received = tokio::select! {
                _ = watch.shutdown.cancelled() => return None,
                received = watch.receiver.recv() => received,
            };
            match received {
                Ok(changed) if changed != last.id => continue,
                Err(RecvError::Closed) => return None,
                // A change of this study, or changes missed: read it again.
                Ok(_) | Err(RecvError::Lagged(_)) => {}
            }
            let now = watch.studies.event(&last.id).await.ok().flatten()?;
            if now == last {
                continue;
            }
            watch.last = Some(now.clone());
            return Some((now, watch));
        }
    });
    let stream = stream::once(async move { first }).chain(live).map(|event| {
        let name = if event.status == "running" {
            "progress"
        } else {
            "status"
        };
        Ok(Event::default()
            .event(name)
            .data(serde_json::to_string(&event).expect("an event serialises")))
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}
