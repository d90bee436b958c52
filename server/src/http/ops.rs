//! Operations: health, readiness, Prometheus metrics, the OpenAPI document, presets.

use std::fmt::Write as _;
use std::time::Duration;

use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{AppError, Problem};
use crate::accounts::{Principal, Role};
use crate::app::state::AppState;
use crate::cluster::NodeView;
use crate::jobs::model::JobStatus;

pub fn router() -> OpenApiRouter<AppState> {
    probes()
        .routes(routes!(nodes))
        .routes(routes!(presets))
        .routes(routes!(verdicts))
        .routes(routes!(openapi))
}

/// What a `--role worker` node serves: health, readiness and metrics.
pub fn probes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(healthz))
        .routes(routes!(readyz))
        .routes(routes!(metrics))
}

/// The process is up.
#[utoipa::path(get, path = "/healthz", tag = "operations",
    responses((status = 200, description = "ok", body = String)))]
async fn healthz() -> &'static str {
    "ok"
}

/// How long readiness waits for the database to answer. A query waits longer for a
/// connection (the pool's acquire timeout, 5 s on PostgreSQL); a probe is answered
/// sooner, so that a load balancer sees a database that is away before its own timeout.
const READY_PING: Duration = Duration::from_secs(2);

/// The database answers within [`READY_PING`] and, unless this is an `api` node, the
/// workers are running.
#[utoipa::path(get, path = "/readyz", tag = "operations",
    responses((status = 200, description = "ready", body = String),
              (status = 503, description = "not ready", body = Problem)))]
async fn readyz(State(state): State<AppState>) -> Result<&'static str, AppError> {
    tokio::time::timeout(READY_PING, state.database.ping())
        .await
        .map_err(|_| AppError::NotReady("the database does not answer"))??;
    if state.shutdown.is_cancelled() {
        return Err(AppError::NotReady("shutting down"));
    }
    if state.config.role.runs_workers() && state.workers.running() == 0 {
        return Err(AppError::NotReady("no worker is running"));
    }
    Ok("ready")
}

/// The nodes that share this database, newest first: who they are, whether they live
/// (a heartbeat within the node lease), and the jobs each runs (admins).
#[utoipa::path(get, path = "/api/v1/nodes", tag = "operations",
    responses((status = 200, body = Vec<NodeView>), (status = 403, body = Problem)))]
async fn nodes(
    State(state): State<AppState>,
    principal: Principal,
) -> Result<Json<Vec<NodeView>>, AppError> {
    principal.require(Role::Admin, "listing the nodes")?;
    Ok(Json(state.cluster.nodes().await?))
}

/// Prometheus text: queue depth, jobs by status, run seconds, HTTP requests.
#[utoipa::path(get, path = "/metrics", tag = "operations",
    responses((status = 200, description = "Prometheus text exposition", body = String,
               content_type = "text/plain")))]
async fn metrics(State(state): State<AppState>) -> Result<Response, AppError> {
    let counts = state.jobs.count_by_status().await?;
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
        state.workers.running()
    );
    let node = state.cluster.node();
    let _ = writeln!(
        out,
        "# HELP csdlab_node_info This node: its id, role, host and database backend.\n\
         # TYPE csdlab_node_info gauge\n\
         csdlab_node_info{{node=\"{}\",role=\"{}\",host=\"{}\",backend=\"{}\"}} 1",
        node.id,
        node.role.as_str(),
        label_value(&node.host),
        state.database.backend_name()
    );
    let nodes = state.cluster.nodes().await?;
    let alive = nodes.iter().filter(|node| node.alive).count();
    let _ = writeln!(
        out,
        "# HELP csdlab_nodes Nodes of this database by liveness (a heartbeat within the node \
         lease).\n# TYPE csdlab_nodes gauge\n\
         csdlab_nodes{{state=\"alive\"}} {alive}\ncsdlab_nodes{{state=\"gone\"}} {}",
        nodes.len() - alive
    );
    let _ = writeln!(
        out,
        "# HELP csdlab_node_last_seen_seconds Seconds since each node's last heartbeat.\n\
         # TYPE csdlab_node_last_seen_seconds gauge"
    );
    for node in &nodes {
        let _ = writeln!(
            out,
            "csdlab_node_last_seen_seconds{{node=\"{}\",role=\"{}\",host=\"{}\"}} {}",
            node.id,
            node.role,
            label_value(&node.host),
            node.last_seen_s
        );
    }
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

/// `text` as a Prometheus label value: backslash, quote and newline escaped.
fn label_value(text: &str) -> String {
    text.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// Every preset scenario (MODEL.md §10), all defaults filled in.
#[utoipa::path(get, path = "/api/v1/presets", tag = "presets",
    responses((status = 200, description = "`[{name, description, analysis, scenario}]`",
               body = Vec<Object>)))]
async fn presets() -> Json<serde_json::Value> {
    Json(serde_json::to_value(sim_core::presets()).expect("presets serialise"))
}

/// The verdicts every transient run (and study member) is judged by: name, the unit of
/// its worst margin, and the limit it cites.
#[utoipa::path(get, path = "/api/v1/verdicts", tag = "presets",
    responses((status = 200, description = "`[{name, margin_unit, description}]`",
               body = Vec<Object>)))]
async fn verdicts() -> Json<serde_json::Value> {
    Json(serde_json::to_value(sim_core::verdicts()).expect("verdicts serialise"))
}

/// This document.
#[utoipa::path(get, path = "/api/v1/openapi.json", tag = "operations",
    responses((status = 200, description = "OpenAPI 3 document", body = Object)))]
async fn openapi() -> Response {
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/json")],
        super::openapi_json(),
    )
        .into_response()
}
