//! Who a request is, and what every request must be to be served at all: a known `Host`,
//! a principal for the API, a CSRF token and a same-origin `Origin` for a cookie's state
//! changes, and within the principal's request rate. Also the answers' security headers.

use std::net::SocketAddr;
use std::sync::Arc;

use axum::extract::{ConnectInfo, FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::error::AppError;
use crate::accounts::model::{Authentication, LOCAL_USER};
use crate::accounts::{AccountError, Principal, Role};
use crate::app::state::AppState;
use crate::config::AuthMode;
use crate::gate::Gate;

/// The header a cookie-authenticated state change carries its CSRF token in.
pub const CSRF_HEADER: &str = "x-csrf-token";
/// API routes served without a principal.
const OPEN_ROUTES: [(&Method, &str); 1] = [(&Method::POST, "/api/v1/login")];

/// The client's address, as the audit log records it.
pub fn client_address(request: &Request) -> String {
    request
        .extensions()
        .get::<ConnectInfo<SocketAddr>>()
        .map_or_else(
            || "unknown".to_string(),
            |ConnectInfo(addr)| addr.ip().to_string(),
        )
}

/// The session cookie's secret, if the request carries one.
pub fn session_secret(headers: &HeaderMap) -> Option<&str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|value| value.to_str().ok())
        .flat_map(|cookies| cookies.split(';'))
        .find_map(|cookie| cookie.trim().strip_prefix("csdlab_session="))
        .filter(|secret| !secret.is_empty())
}

/// Whether a request of `method` to `path` must be a principal's (`path` may be a route's
/// template: `/api/v1/jobs/{id}`).
pub fn needs_principal(method: &Method, path: &str) -> bool {
    path.starts_with("/api/v1")
        && !OPEN_ROUTES
            .iter()
            .any(|(open_method, open)| *open_method == method && *open == path)
}

fn is_state_change(method: &Method) -> bool {
    !matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS)
}

/// Every request: a known `Host`, then (API routes) a principal within its rate, and the
/// CSRF checks of a cookie's state change.
pub async fn admit(State(state): State<AppState>, mut request: Request, next: Next) -> Response {
    let gate = Arc::clone(&state.gate);
    let host = request
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .map(str::to_string)
        .or_else(|| request.uri().authority().map(|a| a.to_string()));
    let Some(host) = host.filter(|host| gate.host_allowed(host)) else {
        return AppError::MisdirectedRequest.into_response();
    };
    let path = request.uri().path();
    if !path.starts_with("/api/v1") {
        return next.run(request).await;
    }
    if !needs_principal(request.method(), path) {
        // Signing in from another site's page would sign the browser in as someone else.
        if let Some(origin) = request.headers().get(header::ORIGIN)
            && origin.to_str().ok() != Some(gate.origin(&host).as_str())
        {
            return AppError::Forbidden("sign in from this server's own page".to_string())
                .into_response();
        }
        return next.run(request).await;
    }
    let address = client_address(&request);
    let principal = match identify(&state, request.headers(), address).await {
        Ok(principal) => principal,
        Err(error) => return error.into_response(),
    };
    if let Err(wait) = gate.request(&principal.user) {
        return AppError::TooManyRequests {
            what: "requests",
            retry_after_s: wait.as_secs() + 1,
        }
        .into_response();
    }
    if let Authentication::Session { csrf_token } = &principal.authentication
        && is_state_change(request.method())
        && let Err(error) = check_csrf(&gate, &host, request.headers(), csrf_token)
    {
        return error.into_response();
    }
    request.extensions_mut().insert(principal);
    next.run(request).await
}

/// The principal a request proves, by bearer token, then session cookie.
async fn identify(
    state: &AppState,
    headers: &HeaderMap,
    address: String,
) -> Result<Principal, AppError> {
    if state.gate.mode == AuthMode::None {
        return Ok(Principal {
            user: LOCAL_USER.to_string(),
            role: Role::Admin,
            authentication: Authentication::None,
            address,
        });
    }
    if let Some(authorization) = headers.get(header::AUTHORIZATION) {
        let token = authorization
            .to_str()
            .ok()
            .and_then(|value| value.strip_prefix("Bearer "))
            .ok_or(AppError::Unauthenticated(
                "the Authorization header must be `Bearer csdlab_…`",
            ))?;
        return Ok(state.accounts.by_token(token.trim(), &address).await?);
    }
    if let Some(secret) = session_secret(headers) {
        return Ok(state.accounts.by_session(secret, &address).await?);
    }
    Err(AccountError::Unauthenticated(
        "sign in, or send an API token as `Authorization: Bearer csdlab_…`",
    )
    .into())
}

/// A cookie's state change must come from this server's own page: with its CSRF token,
/// and an `Origin` that is this server.
fn check_csrf(
    gate: &Gate,
    host: &str,
    headers: &HeaderMap,
    csrf_token: &str,
) -> Result<(), AppError> {
    let expected = gate.origin(host);
    let origin = headers.get(header::ORIGIN).and_then(|o| o.to_str().ok());
    if origin.is_none_or(|origin| !origin.eq_ignore_ascii_case(&expected)) {
        return Err(AppError::Forbidden(format!(
            "a signed-in change must come from this server's page (Origin {expected})"
        )));
    }
    let sent = headers.get(CSRF_HEADER).and_then(|t| t.to_str().ok());
    if sent != Some(csrf_token) {
        return Err(AppError::Forbidden(
            "a signed-in change needs the X-CSRF-Token header that /api/v1/me gives".to_string(),
        ));
    }
    Ok(())
}

/// The request's principal, as [`admit`] found it.
impl<S: Send + Sync> FromRequestParts<S> for Principal {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, AppError> {
        parts
            .extensions
            .get::<Principal>()
            .cloned()
            .ok_or(AppError::Unauthenticated("this route needs a principal"))
    }
}
