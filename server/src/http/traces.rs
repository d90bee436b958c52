//! `/trace` (columnar JSON), `/trace.csv` (streamed), `/characteristic`, `/channels`.

use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use serde::Serialize;
use tokio_stream::wrappers::ReceiverStream;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{AppError, Problem};
use super::extract::ApiQuery;
use crate::app::state::AppState;
use crate::jobs::model::JobAnalysis;
use crate::traces::TraceQuery;
use crate::traces::json::TraceBody;
use crate::traces::service::Pieces;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(trace_json))
        .routes(routes!(trace_csv))
        .routes(routes!(characteristic))
        .routes(routes!(channels))
}

/// A succeeded transient job's trace as columnar JSON, streamed (unless reduced).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/trace", tag = "traces",
    params(("id" = String, Path, description = "Job id"), TraceQuery),
    responses((status = 200, body = TraceBody),
              (status = 404, body = Problem),
              (status = 409, description = "Not succeeded yet, or a characteristic job", body = Problem),
              (status = 422, description = "Bad query parameters", body = Problem)))]
async fn trace_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(query): ApiQuery<TraceQuery>,
) -> Result<Response, AppError> {
    let request = query.parse()?;
    state.jobs.succeeded(&id, JobAnalysis::Transient).await?;
    let pieces = state.traces.json(&id, &request).await?;
    Ok(streamed(pieces, "application/json"))
}

/// A succeeded transient job's trace as CSV, streamed one stored block at a time.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/trace.csv", tag = "traces",
    params(("id" = String, Path, description = "Job id"), TraceQuery),
    responses((status = 200, description = "Header = the MODEL.md §7 channel names; one row per sample",
               body = String, content_type = "text/csv"),
              (status = 404, body = Problem),
              (status = 409, body = Problem),
              (status = 422, body = Problem)))]
async fn trace_csv(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(query): ApiQuery<TraceQuery>,
) -> Result<Response, AppError> {
    let request = query.parse()?;
    state.jobs.succeeded(&id, JobAnalysis::Transient).await?;
    let pieces = state.traces.csv(&id, &request).await?;
    Ok(streamed(pieces, "text/csv; charset=utf-8"))
}

/// A body of `content_type` that goes out piece by piece as the client takes it.
fn streamed(pieces: Pieces, content_type: &'static str) -> Response {
    // A failure mid-stream can only cut the body short: the status line has gone out.
    let body = ReceiverStream::new(pieces).map(|piece| {
        piece
            .map(Bytes::from)
            .map_err(|_| std::io::Error::other("trace unavailable"))
    });
    (
        [(header::CONTENT_TYPE, content_type)],
        Body::from_stream(body),
    )
        .into_response()
}

/// A succeeded characteristic job's curves (MODEL.md §9).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/characteristic", tag = "traces",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "`{\"curves\": [...]}`", body = Object),
              (status = 404, body = Problem),
              (status = 409, description = "Not succeeded yet, or a transient job", body = Problem)))]
async fn characteristic(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let text = state.jobs.characteristic(&id).await?;
    Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response())
}

/// One trace channel of MODEL.md §7.
#[derive(Debug, Serialize, ToSchema)]
struct ChannelBody {
    /// The CSV/JSON name, e.g. `frequency_hz`.
    name: &'static str,
    unit: &'static str,
}

/// The trace channels in MODEL.md §7 order (the CSV header), `time_s` first.
#[utoipa::path(get, path = "/api/v1/channels", tag = "traces",
    responses((status = 200, body = Vec<ChannelBody>)))]
async fn channels() -> Json<Vec<ChannelBody>> {
    Json(
        sim_core::CHANNELS
            .iter()
            .map(|c| ChannelBody {
                name: c.name,
                unit: c.unit,
            })
            .collect(),
    )
}
