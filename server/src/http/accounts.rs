//! Signing in and out, `/me`, API tokens, users and the audit log.

use axum::Json;
use axum::extract::{FromRequest, Path, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::auth::{client_address, session_secret};
use super::error::{AppError, Problem};
use super::extract::{ApiJson, ApiQuery};
use crate::accounts::model::{
    Authentication, CreatedToken, Login, NewToken, NewUser, Token, User, UserChange,
};
use crate::accounts::service::OpenedSession;
use crate::accounts::{Principal, Role};
use crate::app::state::AppState;
use crate::audit::{AuditPage, AuditQuery};

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(login))
        .routes(routes!(login_link))
        .routes(routes!(logout))
        .routes(routes!(me))
        .routes(routes!(tokens, create_token))
        .routes(routes!(revoke_token))
        .routes(routes!(users, add_user))
        .routes(routes!(update_user, delete_user))
        .routes(routes!(audit))
}

/// Who the caller is.
#[derive(Debug, Serialize, ToSchema)]
struct Me {
    user: String,
    role: Role,
    /// `session`, `token` or `none`.
    auth: &'static str,
    /// For a session: the `X-CSRF-Token` its state changes must carry.
    csrf_token: Option<String>,
}

impl From<&Principal> for Me {
    fn from(principal: &Principal) -> Self {
        let (auth, csrf_token) = match &principal.authentication {
            Authentication::Session { csrf_token } => ("session", Some(csrf_token.clone())),
            Authentication::Token => ("token", None),
            Authentication::None => ("none", None),
        };
        Me {
            user: principal.user.clone(),
            role: principal.role,
            auth,
            csrf_token,
        }
    }
}

fn signed_in(state: &AppState, opened: &OpenedSession, response: Response) -> Response {
    let mut response = response;
    response.headers_mut().insert(
        header::SET_COOKIE,
        state.gate.session_cookie(&opened.secret),
    );
    response
}

/// Sign in with a password: a session cookie (HttpOnly, SameSite=Strict).
#[utoipa::path(post, path = "/api/v1/login", tag = "access", request_body = Login,
    responses((status = 200, body = Me, headers(("Set-Cookie" = String))),
              (status = 401, description = "Wrong user or password", body = Problem),
              (status = 429, description = "Too many attempts; see Retry-After", body = Problem)))]
async fn login(State(state): State<AppState>, request: Request) -> Result<Response, AppError> {
    let address = client_address(&request);
    let ApiJson(login): ApiJson<Login> = ApiJson::from_request(request, &state).await?;
    if let Err(wait) = state.gate.login_attempt(&address, &login.user) {
        return Err(AppError::TooManyRequests {
            what: "sign-in attempts",
            retry_after_s: wait.as_secs() + 1,
        });
    }
    let opened = state.accounts.login(login, &address).await?;
    let body = Json(Me::from(&opened.principal)).into_response();
    Ok(signed_in(&state, &opened, body))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
struct OnceQuery {
    /// The one-time secret `csdlab login-link` printed.
    once: String,
}

/// Sign in with a one-time login link, then go to the page.
#[utoipa::path(get, path = "/login", tag = "access", params(OnceQuery),
    responses((status = 303, description = "Signed in; to `/`", headers(("Set-Cookie" = String))),
              (status = 401, description = "Used, expired or unknown", body = Problem),
              (status = 422, description = "No `once`", body = Problem)))]
async fn login_link(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<OnceQuery>,
    request: Request,
) -> Result<Response, AppError> {
    let address = client_address(&request);
    let opened = state
        .accounts
        .login_with_link(&query.once, &address)
        .await?;
    let redirect = (StatusCode::SEE_OTHER, [(header::LOCATION, "/")]).into_response();
    Ok(signed_in(&state, &opened, redirect))
}

/// Sign out: the session ends at once.
#[utoipa::path(post, path = "/api/v1/logout", tag = "access",
    responses((status = 204, description = "Signed out"), (status = 401, body = Problem)))]
async fn logout(
    State(state): State<AppState>,
    principal: Principal,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    if let Some(secret) = session_secret(&headers) {
        state.accounts.logout(&principal, secret).await?;
    }
    let mut response = StatusCode::NO_CONTENT.into_response();
    response
        .headers_mut()
        .insert(header::SET_COOKIE, state.gate.cleared_cookie());
    Ok(response)
}

/// Who the caller is, and a session's CSRF token.
#[utoipa::path(get, path = "/api/v1/me", tag = "access",
    responses((status = 200, body = Me), (status = 401, body = Problem)))]
async fn me(principal: Principal) -> Json<Me> {
    Json(Me::from(&principal))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
struct TokensQuery {
    /// Admins: another user's tokens.
    user: Option<String>,
}

#[derive(Debug, Serialize, ToSchema)]
struct TokenList {
    items: Vec<Token>,
}

/// The caller's API tokens (never their secrets).
#[utoipa::path(get, path = "/api/v1/tokens", tag = "access", params(TokensQuery),
    responses((status = 200, body = TokenList), (status = 401, body = Problem),
              (status = 403, body = Problem)))]
async fn tokens(
    State(state): State<AppState>,
    principal: Principal,
    ApiQuery(query): ApiQuery<TokensQuery>,
) -> Result<Json<TokenList>, AppError> {
    let items = state
        .accounts
        .tokens(&principal, query.user.as_deref())
        .await?;
    Ok(Json(TokenList { items }))
}

/// A new API token for the caller; its secret is in this answer only.
#[utoipa::path(post, path = "/api/v1/tokens", tag = "access", request_body = NewToken,
    responses((status = 201, body = CreatedToken), (status = 401, body = Problem),
              (status = 415, body = Problem), (status = 422, body = Problem)))]
async fn create_token(
    State(state): State<AppState>,
    principal: Principal,
    ApiJson(request): ApiJson<NewToken>,
) -> Result<(StatusCode, Json<CreatedToken>), AppError> {
    let created = state.accounts.create_token(&principal, request).await?;
    Ok((StatusCode::CREATED, Json(created)))
}

/// Revoke a token: its owner or an admin.
#[utoipa::path(delete, path = "/api/v1/tokens/{id}", tag = "access",
    params(("id" = String, Path, description = "Token id")),
    responses((status = 204, description = "Revoked"), (status = 401, body = Problem),
              (status = 404, body = Problem)))]
async fn revoke_token(
    State(state): State<AppState>,
    principal: Principal,
    Path(id): Path<String>,
) -> Result<StatusCode, AppError> {
    state.accounts.revoke_token(&principal, &id).await?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Debug, Serialize, ToSchema)]
struct UserList {
    items: Vec<User>,
}

/// Every user (admins).
#[utoipa::path(get, path = "/api/v1/users", tag = "access",
    responses((status = 200, body = UserList), (status = 401, body = Problem),
              (status = 403, body = Problem)))]
async fn users(
    State(state): State<AppState>,
    principal: Principal,
) -> Result<Json<UserList>, AppError> {
    let items = state.accounts.users(&principal).await?;
    Ok(Json(UserList { items }))
}

/// Add a user (admins).
#[utoipa::path(post, path = "/api/v1/users", tag = "access", request_body = NewUser,
    responses((status = 201, body = User), (status = 403, body = Problem),
              (status = 409, description = "The name is taken", body = Problem),
              (status = 422, body = Problem)))]
async fn add_user(
    State(state): State<AppState>,
    principal: Principal,
    ApiJson(user): ApiJson<NewUser>,
) -> Result<(StatusCode, Json<User>), AppError> {
    let user = state.accounts.add_user(&principal, user).await?;
    Ok((StatusCode::CREATED, Json(user)))
}

/// Change a user's role or password (admins); a new password ends their sessions.
#[utoipa::path(patch, path = "/api/v1/users/{name}", tag = "access", request_body = UserChange,
    params(("name" = String, Path, description = "User name")),
    responses((status = 200, body = User), (status = 403, body = Problem),
              (status = 404, body = Problem), (status = 422, body = Problem)))]
async fn update_user(
    State(state): State<AppState>,
    principal: Principal,
    Path(name): Path<String>,
    ApiJson(change): ApiJson<UserChange>,
) -> Result<Json<User>, AppError> {
    Ok(Json(
        state
            .accounts
            .update_user(&principal, &name, change)
            .await?,
    ))
}

/// Delete a user with their sessions, tokens and grants (admins).
#[utoipa::path(delete, path = "/api/v1/users/{name}", tag = "access",
    params(("name" = String, Path, description = "User name")),
    responses((status = 204, description = "Deleted"), (status = 403, body = Problem),
              (status = 404, body = Problem)))]
async fn delete_user(
    State(state): State<AppState>,
    principal: Principal,
    Path(name): Path<String>,
) -> Result<StatusCode, AppError> {
    state.accounts.delete_user(&principal, &name).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The audit log, newest first (admins).
#[utoipa::path(get, path = "/api/v1/audit", tag = "access", params(AuditQuery),
    responses((status = 200, body = AuditPage), (status = 403, body = Problem),
              (status = 422, body = Problem)))]
async fn audit(
    State(state): State<AppState>,
    principal: Principal,
    ApiQuery(query): ApiQuery<AuditQuery>,
) -> Result<Json<AuditPage>, AppError> {
    principal.require(Role::Admin, "reading the audit log")?;
    let (items, next_cursor) = state.audit.list(query.parse()?).await?;
    Ok(Json(AuditPage { items, next_cursor }))
}
