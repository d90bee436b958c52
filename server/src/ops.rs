//! Operations: health, readiness, Prometheus metrics, the OpenAPI document, presets.

use std::fmt::Write as _;
use std::sync::LazyLock;

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;
use utoipa::{OpenApi, ToSchema};

use crate::app::AppState;
use crate::error::{AppError, Problem};
use crate::jobs::{self, model::JobStatus};
use crate::scenarios;

/// Routes at the root: `/healthz`, `/readyz`, `/metrics`.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
}

/// Routes under `/api/v1`.
pub fn api_router() -> Router<AppState> {
    Router::new()
        .route("/presets", get(presets))
        .route("/channels", get(channels))
        .route("/openapi.json", get(openapi))
}

/// The process is up.
#[utoipa::path(get, path = "/healthz", tag = "operations",
    responses((status = 200, description = "ok", body = String)))]
pub async fn healthz() -> &'static str {
    "ok"
}

/// The database answers and the workers are running.
#[utoipa::path(get, path = "/readyz", tag = "operations",
    responses((status = 200, description = "ready", body = String),
              (status = 503, description = "not ready", body = Problem)))]
pub async fn readyz(State(state): State<AppState>) -> Result<&'static str, AppError> {
    sqlx::query("SELECT 1").execute(&state.db).await?;
    if state.shutdown.is_cancelled() || state.workers_running() == 0 {
        return Err(AppError::Busy);
    }
    Ok("ready")
}

/// Prometheus text: queue depth, jobs by status, run seconds, HTTP requests.
#[utoipa::path(get, path = "/metrics", tag = "operations",
    responses((status = 200, description = "Prometheus text exposition", body = String,
               content_type = "text/plain")))]
pub async fn metrics(State(state): State<AppState>) -> Result<Response, AppError> {
    let counts = jobs::store::count_by_status(&state.db).await?;
    let count = |status: JobStatus| {
        counts
            .iter()
            .find(|(s, _)| *s == status)
            .map_or(0, |(_, n)| *n)
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# HELP csdlab_queue_depth Jobs waiting for a worker.\n\
         # TYPE csdlab_queue_depth gauge\ncsdlab_queue_depth {}",
        count(JobStatus::Queued)
    );
    let _ = writeln!(
        out,
        "# HELP csdlab_jobs Jobs in the database by status.\n# TYPE csdlab_jobs gauge"
    );
    for status in JobStatus::ALL {
        let _ = writeln!(
            out,
            "csdlab_jobs{{status=\"{}\"}} {}",
            status.as_str(),
            count(status)
        );
    }
    let _ = writeln!(
        out,
        "# HELP csdlab_workers Workers running.\n# TYPE csdlab_workers gauge\ncsdlab_workers {}",
        state.workers_running()
    );
    state.telemetry.render(&mut out);
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        out,
    )
        .into_response())
}

/// Every preset scenario (MODEL.md §10), all defaults filled in.
#[utoipa::path(get, path = "/api/v1/presets", tag = "presets",
    responses((status = 200, description = "`[{name, description, analysis, scenario}]`",
               body = Vec<Object>)))]
pub async fn presets() -> Json<serde_json::Value> {
    Json(serde_json::to_value(sim_core::presets()).expect("presets serialise"))
}

/// One trace channel of MODEL.md §7.
#[derive(Debug, Serialize, ToSchema)]
pub struct ChannelBody {
    /// The CSV/JSON name, e.g. `frequency_hz`.
    pub name: &'static str,
    pub unit: &'static str,
}

/// The trace channels in MODEL.md §7 order (the CSV header), `time_s` first.
#[utoipa::path(get, path = "/api/v1/channels", tag = "traces",
    responses((status = 200, body = Vec<ChannelBody>)))]
pub async fn channels() -> Json<Vec<ChannelBody>> {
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

#[derive(OpenApi)]
#[openapi(
    info(
        title = "csdlab",
        description = "Aircraft constant-speed-drive simulation jobs and the team-shared \
                       scenario archive. csdlab has no accounts yet: an archived version's \
                       `author` is a label (the body's `author`, else the `X-Csdlab-User` \
                       header, else \"anonymous\"), not an authenticated identity."
    ),
    paths(
        healthz,
        readyz,
        metrics,
        presets,
        channels,
        openapi,
        jobs::routes::submit,
        jobs::routes::list,
        jobs::routes::read,
        jobs::routes::cancel,
        jobs::routes::delete,
        jobs::routes::events,
        jobs::traces::trace_json,
        jobs::traces::trace_csv,
        jobs::traces::characteristic,
        scenarios::routes::create,
        scenarios::routes::list,
        scenarios::routes::read,
        scenarios::routes::update,
        scenarios::routes::delete,
        scenarios::routes::versions,
        scenarios::routes::version,
        scenarios::routes::versions_diff,
        scenarios::routes::jobs_diff,
        scenarios::routes::export,
        scenarios::routes::import,
    ),
    components(schemas(Problem, crate::error::FieldErrorBody, jobs::events::JobEvent))
)]
pub struct ApiDoc;

/// This document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "operations",
    responses((status = 200, description = "OpenAPI 3 document", body = Object)))]
pub async fn openapi() -> Response {
    // The document is the same for the process's life: built once, served as its text.
    static DOCUMENT: LazyLock<String> = LazyLock::new(|| {
        ApiDoc::openapi()
            .to_json()
            .expect("the OpenAPI document serialises")
    });
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/json")],
        DOCUMENT.as_str(),
    )
        .into_response()
}
