//! `/api/v1/recordings/preview`: a recording read as a scenario would read it, for the page
//! to show the recording and its breakpoints before anything runs.

use axum::Json;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{AppError, Problem};
use super::extract::ApiJson;
use crate::app::state::AppState;
use crate::input::{PreviewRecording, RecordingPreview};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(preview))
}

/// Read a recording (CSV of time and value) into the breakpoints a scenario would run on,
/// with where they came from and the samples thinned for a plot. Nothing is stored.
#[utoipa::path(post, path = "/api/v1/recordings/preview", tag = "recordings",
    request_body = PreviewRecording,
    responses(
        (status = 200, body = RecordingPreview),
        (status = 400, description = "Malformed JSON", body = Problem),
        (status = 413, description = "Body over the limit", body = Problem),
        (status = 422, description = "Every problem of the recording, each with its row \
                                      and column, or of its options", body = Problem),
    ))]
async fn preview(
    ApiJson(request): ApiJson<PreviewRecording>,
) -> Result<Json<RecordingPreview>, AppError> {
    // Reading a long recording is milliseconds of CPU: off the async threads.
    let read = tokio::task::spawn_blocking(move || crate::input::preview_recording(request))
        .await
        .map_err(|e| AppError::internal(format!("the recording reader panicked: {e}")))?;
    read.map(Json).map_err(AppError::Invalid)
}
