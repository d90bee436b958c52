//! Extractors whose every rejection is problem+json.

use axum::extract::{FromRequest, FromRequestParts, Query, Request};
use axum::http::header;
use axum::http::request::Parts;
use futures_util::StreamExt;
use serde::de::DeserializeOwned;

use super::BODY_LIMIT_BYTES;
use super::error::AppError;
use crate::app::state::AppState;

/// A JSON object body: another content type 415, bad syntax or a duplicate key 400, a field serde
/// rejects (unknown, wrong type) 422 with its path, a body over [`BODY_LIMIT_BYTES`] 413.
pub struct ApiJson<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ApiJson<T> {
    type Rejection = AppError;

    async fn from_request(request: Request, _state: &S) -> Result<Self, AppError> {
        json_body(request, BODY_LIMIT_BYTES).await.map(ApiJson)
    }
}

/// [`ApiJson`] with the import limit (`--import-limit-bytes`) instead: an export file
/// holds a scenario's whole history.
pub struct ImportJson<T>(pub T);

impl<T: DeserializeOwned> FromRequest<AppState> for ImportJson<T> {
    type Rejection = AppError;

    async fn from_request(request: Request, state: &AppState) -> Result<Self, AppError> {
        json_body(request, state.config.import_limit_bytes)
            .await
            .map(ImportJson)
    }
}

/// The body as JSON of type `T`, read up to `limit_bytes` (413 beyond it).
async fn json_body<T: DeserializeOwned>(
    request: Request,
    limit_bytes: usize,
) -> Result<T, AppError> {
    let json = request
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|value| value.to_str().ok())
        .and_then(|value| value.split(';').next())
        .is_some_and(|mime| mime.trim().eq_ignore_ascii_case("application/json"));
    if !json {
        return Err(AppError::UnsupportedMediaType);
    }
    let bytes = read_up_to(request, limit_bytes).await?;
    let value = crate::input::parse_json(&bytes)
        .map_err(|error| AppError::MalformedJson(error.to_string()))?;
    drop(bytes);
    // serde would take a struct from an array of its fields, too; "" is the document root.
    if !value.is_object() {
        return Err(AppError::invalid("", "must be a JSON object"));
    }
    crate::input::from_value(value).map_err(|error| AppError::Invalid(vec![error]))
}

/// The whole body, refused at once when its `Content-Length` is over `limit_bytes` (the
/// connection then closes with the rest unread), else as soon as more than `limit_bytes`
/// of it have arrived; 408 when it stops arriving for `--body-timeout-s`.
async fn read_up_to(request: Request, limit_bytes: usize) -> Result<Vec<u8>, AppError> {
    let too_large = AppError::PayloadTooLarge { limit_bytes };
    let declared = request
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|value| value.to_str().ok()?.parse::<u64>().ok());
    if declared.is_some_and(|length| length > limit_bytes as u64) {
        return Err(too_large);
    }
    let capacity = declared.map_or(0, |length| length as usize);
    let mut bytes = Vec::with_capacity(capacity);
    let mut stream = request.into_body().into_data_stream();
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(unreadable)?;
        if bytes.len() + chunk.len() > limit_bytes {
            return Err(too_large);
        }
        bytes.extend_from_slice(&chunk);
    }
    Ok(bytes)
}

/// A body that failed to arrive: timed out by the server's body timeout, or cut off.
fn unreadable(error: axum::Error) -> AppError {
    let timed_out = std::iter::successors(
        Some(&error as &(dyn std::error::Error + 'static)),
        |error| error.source(),
    )
    .any(|error| error.is::<tower_http::timeout::TimeoutError>());
    if timed_out {
        AppError::BodyTimeout
    } else {
        AppError::MalformedJson(format!("the body could not be read: {error}"))
    }
}

/// Query parameters whose rejection (a repeated or malformed parameter) is a 422 problem.
pub struct ApiQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, AppError> {
        Query::from_request_parts(parts, state)
            .await
            .map(|Query(query)| ApiQuery(query))
            .map_err(|rejection| AppError::invalid("query", rejection.body_text()))
    }
}
