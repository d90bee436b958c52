//! The HTTP adapter: routes, extractors, problem+json errors and the OpenAPI document.
//! Each resource module turns requests into calls of the domain services and their
//! answers into responses; no resource module imports another.

pub mod accounts;
pub mod auth;
mod document;
pub mod error;
pub mod extract;
pub mod jobs;
pub mod ops;
pub mod recordings;
pub mod scenarios;
mod static_files;
pub mod studies;
pub mod traces;

use std::sync::LazyLock;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{HeaderName, HeaderValue, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::any;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::set_header::SetResponseHeaderLayer;
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;

use self::document::ApiDoc;
use self::error::AppError;
use self::static_files::StaticFiles;
use crate::app::state::AppState;
use crate::telemetry::panic_message;

/// Largest accepted request body: 8 MiB, room for a scenario carrying a two-hour 16 Hz
/// recording with ISO-8601 timestamps (115,200 rows of about 35 bytes: 4 MB).
pub const BODY_LIMIT_BYTES: usize = 8 << 20;

/// Every documented route, each resource's own, with the document they make up.
fn documented() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .merge(accounts::router())
        .merge(jobs::router())
        .merge(traces::router())
        .merge(scenarios::router())
        .merge(studies::router())
        .merge(recordings::router())
        .merge(ops::router())
}

/// The OpenAPI document, built once per process and kept as its text.
pub fn openapi_json() -> &'static str {
    static DOCUMENT: LazyLock<String> = LazyLock::new(|| {
        let mut openapi = documented().into_openapi();
        document::complete(&mut openapi);
        document::to_json(&openapi)
    });
    DOCUMENT.as_str()
}

/// The whole service: the API, the operations endpoints, the page at `/`.
pub fn router(state: AppState) -> Router {
    let routes = if state.config.role.serves_api() {
        documented()
    } else {
        ops::probes()
    };
    let (routes, _) = routes.split_for_parts();
    let static_files = StaticFiles::new(&state.config.static_dir);
    routes
        .route("/api/v1", any(not_found))
        .route("/api/v1/", any(not_found))
        .route("/api/v1/{*rest}", any(not_found))
        .fallback(move |request: Request| static_files.clone().serve(request))
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(BODY_LIMIT_BYTES))
        .layer(CatchPanicLayer::custom(panic_response))
        .layer(middleware::from_fn_with_state(state.clone(), auth::admit))
        .layer(security_header(
            header::CONTENT_SECURITY_POLICY,
            "default-src 'self'; frame-ancestors 'none'",
        ))
        .layer(security_header(header::X_CONTENT_TYPE_OPTIONS, "nosniff"))
        .layer(security_header(header::REFERRER_POLICY, "no-referrer"))
        .layer(security_header(header::X_FRAME_OPTIONS, "DENY"))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            count_requests,
        ))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

/// Sets `name: value` on every answer, errors and static files included.
fn security_header(name: HeaderName, value: &'static str) -> SetResponseHeaderLayer<HeaderValue> {
    SetResponseHeaderLayer::overriding(name, HeaderValue::from_static(value))
}

async fn not_found() -> AppError {
    AppError::NotFound("no such resource".to_string())
}

async fn method_not_allowed() -> AppError {
    AppError::MethodNotAllowed
}

/// A panicking handler answers a logged 500 problem, never a dropped connection.
fn panic_response(panic: Box<dyn std::any::Any + Send>) -> Response {
    let message = panic_message(panic.as_ref());
    AppError::internal(format!("a handler panicked: {message}")).into_response()
}

async fn count_requests(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let method = request.method().to_string();
    let response = next.run(request).await;
    state
        .telemetry
        .count_request(&method, response.status().as_u16());
    response
}
