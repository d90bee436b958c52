//! Every error answer is RFC 9457 problem+json; [`AppError`] decides which, and each
//! domain error maps onto it here.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use sim_core::FieldError;
use utoipa::ToSchema;

use crate::accounts::AccountError;
use crate::archive::ArchiveError;
use crate::db::StoreError;
use crate::jobs::JobError;
use crate::studies::service::StudyError;
use crate::traces::TraceError;

type Source = Box<dyn std::error::Error + Send + Sync>;

#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error("the body is not valid JSON: {0}")]
    MalformedJson(String),
    #[error("the request has invalid fields")]
    Invalid(Vec<FieldError>),
    #[error("the request body is larger than {limit_bytes} bytes")]
    PayloadTooLarge { limit_bytes: usize },
    #[error("the request body stopped arriving; see --body-timeout-s")]
    BodyTimeout,
    #[error("{0}")]
    Unauthenticated(&'static str),
    #[error("{0}")]
    Forbidden(String),
    #[error("the body must be JSON, sent as Content-Type: application/json")]
    UnsupportedMediaType,
    #[error("this server does not answer for that Host; see --public-url")]
    MisdirectedRequest,
    #[error("too many {what}; retry in {retry_after_s} s")]
    TooManyRequests {
        what: &'static str,
        retry_after_s: u64,
    },
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    Conflict(String),
    #[error("this resource does not answer that method")]
    MethodNotAllowed,
    #[error("{0}")]
    QueueFull(String),
    #[error("the database is busy")]
    Busy(#[source] Source),
    /// Over `--max-db-bytes`, or the disk is full: nothing more is stored until space is
    /// freed (deleting jobs frees it).
    #[error("{0}")]
    StorageFull(String),
    /// The resource was there and was removed on purpose (a trace dropped by retention).
    #[error("{0}")]
    Gone(String),
    #[error("the service is not ready: {0}")]
    NotReady(&'static str),
    /// Logged with its source; the client sees only that it happened.
    #[error("internal error: {0}")]
    Internal(#[source] Source),
}

impl AppError {
    /// One invalid field.
    pub fn invalid(field: &str, message: impl Into<String>) -> AppError {
        AppError::Invalid(vec![FieldError::new(field, message)])
    }

    pub fn internal(error: impl Into<Source>) -> AppError {
        AppError::Internal(error.into())
    }

    fn status(&self) -> StatusCode {
        match self {
            AppError::MalformedJson(_) => StatusCode::BAD_REQUEST,
            AppError::Invalid(_) => StatusCode::UNPROCESSABLE_ENTITY,
            AppError::PayloadTooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            AppError::BodyTimeout => StatusCode::REQUEST_TIMEOUT,
            AppError::Unauthenticated(_) => StatusCode::UNAUTHORIZED,
            AppError::Forbidden(_) => StatusCode::FORBIDDEN,
            AppError::UnsupportedMediaType => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            AppError::MisdirectedRequest => StatusCode::MISDIRECTED_REQUEST,
            AppError::TooManyRequests { .. } => StatusCode::TOO_MANY_REQUESTS,
            AppError::NotFound(_) => StatusCode::NOT_FOUND,
            AppError::Conflict(_) => StatusCode::CONFLICT,
            AppError::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            AppError::QueueFull(_) => StatusCode::TOO_MANY_REQUESTS,
            AppError::Busy(_) | AppError::NotReady(_) => StatusCode::SERVICE_UNAVAILABLE,
            AppError::StorageFull(_) => StatusCode::INSUFFICIENT_STORAGE,
            AppError::Gone(_) => StatusCode::GONE,
            AppError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            AppError::MalformedJson(_) => "malformed-json",
            AppError::Invalid(_) => "validation-error",
            AppError::PayloadTooLarge { .. } => "payload-too-large",
            AppError::BodyTimeout => "body-timeout",
            AppError::Unauthenticated(_) => "unauthenticated",
            AppError::Forbidden(_) => "forbidden",
            AppError::UnsupportedMediaType => "unsupported-media-type",
            AppError::MisdirectedRequest => "misdirected-request",
            AppError::TooManyRequests { .. } => "too-many-requests",
            AppError::NotFound(_) => "not-found",
            AppError::Conflict(_) => "conflict",
            AppError::MethodNotAllowed => "method-not-allowed",
            AppError::QueueFull(_) => "queue-full",
            AppError::Busy(_) | AppError::NotReady(_) => "busy",
            AppError::StorageFull(_) => "storage-full",
            AppError::Gone(_) => "gone",
            AppError::Internal(_) => "internal-error",
        }
    }

    /// The detail a client is shown: never the cause of a server error.
    fn detail(&self) -> String {
        match self {
            AppError::Busy(_) => "the database is busy; retry shortly".to_string(),
            AppError::Internal(_) => "an internal error occurred; it has been logged".to_string(),
            client => client.to_string(),
        }
    }
}

impl From<StoreError> for AppError {
    fn from(error: StoreError) -> Self {
        match error {
            StoreError::Busy(_) => AppError::Busy(error.into()),
            StoreError::Full(_) => AppError::StorageFull(error.to_string()),
            error => AppError::internal(error),
        }
    }
}

impl From<crate::accounts::model::Forbidden> for AppError {
    fn from(error: crate::accounts::model::Forbidden) -> Self {
        AppError::Forbidden(error.0)
    }
}

impl From<AccountError> for AppError {
    fn from(error: AccountError) -> Self {
        match error {
            AccountError::Unauthenticated(reason) => AppError::Unauthenticated(reason),
            AccountError::Forbidden(error) => error.into(),
            AccountError::NotFound(_) => AppError::NotFound(error.to_string()),
            AccountError::Conflict(_) => AppError::Conflict(error.to_string()),
            AccountError::Invalid(errors) => AppError::Invalid(errors),
            AccountError::Store(error) => error.into(),
        }
    }
}

impl From<JobError> for AppError {
    fn from(error: JobError) -> Self {
        match error {
            JobError::NotFound(_) => AppError::NotFound(error.to_string()),
            JobError::Invalid(errors) => AppError::Invalid(errors),
            JobError::QueueFull { .. } => AppError::QueueFull(error.to_string()),
            JobError::AlreadyFinished { .. }
            | JobError::OtherAnalysis { .. }
            | JobError::NotSucceeded { .. } => AppError::Conflict(error.to_string()),
            JobError::TraceDropped { .. } => AppError::Gone(error.to_string()),
            JobError::Unverifiable { .. } => AppError::Conflict(error.to_string()),
            JobError::Forbidden(error) => error.into(),
            JobError::Archive(error) => error.into(),
            JobError::Store(error) => error.into(),
        }
    }
}

impl From<StudyError> for AppError {
    fn from(error: StudyError) -> Self {
        match error {
            StudyError::NotFound(_) => AppError::NotFound(error.to_string()),
            StudyError::Invalid(errors) => AppError::Invalid(errors),
            StudyError::AlreadyFinished(_)
            | StudyError::MemberNotFinished { .. }
            | StudyError::MemberNotRunnable { .. } => AppError::Conflict(error.to_string()),
            StudyError::MemberNotFound { .. } => AppError::NotFound(error.to_string()),
            StudyError::Job(error) => error.into(),
            StudyError::Forbidden(error) => error.into(),
            StudyError::Archive(error) => error.into(),
            StudyError::Store(error) => error.into(),
        }
    }
}

impl From<ArchiveError> for AppError {
    fn from(error: ArchiveError) -> Self {
        match error {
            ArchiveError::NotFound(_) | ArchiveError::NoVersion { .. } => {
                AppError::NotFound(error.to_string())
            }
            ArchiveError::NameTaken { .. } | ArchiveError::ImportNameTaken { .. } => {
                AppError::Conflict(error.to_string())
            }
            ArchiveError::Invalid(errors) => AppError::Invalid(errors),
            ArchiveError::Forbidden(error) => error.into(),
            ArchiveError::Store(error) => error.into(),
        }
    }
}

impl From<TraceError> for AppError {
    fn from(error: TraceError) -> Self {
        match error {
            TraceError::Gone(_) => AppError::NotFound(error.to_string()),
            TraceError::SlowReader(_) => AppError::internal(error),
            TraceError::Store(error) => error.into(),
        }
    }
}

impl From<Vec<FieldError>> for AppError {
    fn from(errors: Vec<FieldError>) -> Self {
        AppError::Invalid(errors)
    }
}

/// The problem+json body (RFC 9457).
#[derive(Debug, Serialize, ToSchema)]
pub struct Problem {
    /// A relative URI naming the kind of problem, e.g. `/problems/validation-error`.
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// Every bad field, by dotted path (validation errors only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    #[schema(value_type = Vec<FieldErrorBody>)]
    pub errors: Vec<FieldError>,
}

/// One bad field of a request.
#[derive(Debug, Serialize, ToSchema)]
pub struct FieldErrorBody {
    /// Dotted path, e.g. `hydraulics.leakage_coefficient` or `engine.n2_rpm[2]`.
    pub field: String,
    pub message: String,
}

/// Seconds a client should wait before retrying a refused submission.
const RETRY_AFTER_S: &str = "5";

/// The error and the chain of its causes, for the log.
fn causes(error: &AppError) -> String {
    let mut text = error.to_string();
    let mut source = std::error::Error::source(error);
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let status = self.status();
        if status.is_server_error() {
            // The cause is logged once here and never shown to the client.
            tracing::error!(error = %causes(&self), "request failed");
        }
        let retry_after_s = match &self {
            AppError::QueueFull(_) | AppError::Busy(_) => Some(RETRY_AFTER_S.to_string()),
            AppError::TooManyRequests { retry_after_s, .. } => Some(retry_after_s.to_string()),
            _ => None,
        };
        let unauthenticated = matches!(self, AppError::Unauthenticated(_));
        // The rest of the body is left unread: the connection cannot carry another request.
        let body_unread = matches!(
            self,
            AppError::PayloadTooLarge { .. } | AppError::BodyTimeout
        );
        let problem = Problem {
            kind: format!("/problems/{}", self.kind()),
            title: status.canonical_reason().unwrap_or("Error").to_string(),
            status: status.as_u16(),
            detail: self.detail(),
            errors: match self {
                AppError::Invalid(errors) => errors,
                _ => Vec::new(),
            },
        };
        let mut response = (status, axum::Json(problem)).into_response();
        let headers = response.headers_mut();
        headers.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if let Some(seconds) = retry_after_s.and_then(|s| HeaderValue::from_str(&s).ok()) {
            headers.insert(header::RETRY_AFTER, seconds);
        }
        if body_unread {
            headers.insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        if unauthenticated {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}
