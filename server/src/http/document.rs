//! The OpenAPI document: what each handler's `#[utoipa::path]` says, completed with what
//! the layers around every handler can answer (the `Host` check, the principal and its
//! rate, a session's CSRF check, the JSON body extractor, the database, a panic), every
//! error as `application/problem+json`.

use utoipa::OpenApi;
use utoipa::openapi::path::Operation;
use utoipa::openapi::schema::Ref;
use utoipa::openapi::security::{ApiKey, ApiKeyValue, HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::{Content, RefOr, Response};

use super::auth::needs_principal;
use super::error::{FieldErrorBody, Problem};

/// The media type of every error answer (RFC 9457).
pub const PROBLEM_JSON: &str = "application/problem+json";

#[derive(OpenApi)]
#[openapi(
    info(
        title = "csdlab",
        description = "Aircraft constant-speed-drive simulation jobs and the team-shared \
                       scenario archive. Every /api/v1 route but `POST /api/v1/login` needs \
                       a principal: `Authorization: Bearer csdlab_…` or the session cookie \
                       of `POST /api/v1/login` (whose state changes carry `X-CSRF-Token` \
                       and this server's `Origin`). Every error is \
                       `application/problem+json` (RFC 9457), invalid fields each by its \
                       dotted path in `errors`."
    ),
    components(schemas(Problem, FieldErrorBody, crate::jobs::events::JobEvent)),
    modifiers(&Credentials),
    security(("bearer" = []), ("session" = []))
)]
pub struct ApiDoc;

/// The two ways to be a principal: an API token, or the session cookie of a sign-in.
struct Credentials;

impl utoipa::Modify for Credentials {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .bearer_format("csdlab_…")
                    .build(),
            ),
        );
        components.add_security_scheme(
            "session",
            SecurityScheme::ApiKey(ApiKey::Cookie(ApiKeyValue::new(
                crate::gate::SESSION_COOKIE,
            ))),
        );
    }
}

/// Completes the merged document of every route: the answers of the layers, each
/// operation's security as [`needs_principal`] decides it, errors as problem+json.
pub fn complete(openapi: &mut utoipa::openapi::OpenApi) {
    for (path, item) in openapi.paths.paths.iter_mut() {
        let operations = [
            ("GET", &mut item.get),
            ("PUT", &mut item.put),
            ("POST", &mut item.post),
            ("DELETE", &mut item.delete),
            ("OPTIONS", &mut item.options),
            ("HEAD", &mut item.head),
            ("PATCH", &mut item.patch),
            ("TRACE", &mut item.trace),
        ];
        for (method, operation) in operations {
            if let Some(operation) = operation {
                complete_operation(method, path, operation);
            }
        }
    }
}

fn complete_operation(method: &str, path: &str, operation: &mut Operation) {
    let method: axum::http::Method = method.parse().expect("an HTTP method");
    let principal = needs_principal(&method, path);
    let api = path.starts_with("/api/v1");
    let change = !matches!(method, axum::http::Method::GET | axum::http::Method::HEAD);
    // Handlers' names repeat across resources (`read`, `delete`): the tag makes them unique.
    if let (Some(id), Some(tag)) = (
        &operation.operation_id,
        operation.tags.as_ref().and_then(|t| t.first()),
    ) {
        operation.operation_id = Some(format!("{tag}_{id}"));
    }
    if !principal {
        // Served to anyone: no credentials at all.
        operation.security = Some(Vec::new());
    }
    let mut answers: Vec<(u16, &str)> = vec![
        (421, "The `Host` is not this server's (see `--public-url`)"),
        (500, "An internal error; logged with its cause, never shown"),
    ];
    if principal {
        answers.push((
            401,
            "No principal: sign in, or send `Authorization: Bearer csdlab_…`",
        ));
        answers.push((429, "Over the principal's request rate; see `Retry-After`"));
    }
    if api {
        answers.push((503, "The database is busy; see `Retry-After`"));
    }
    if principal && change {
        answers.push((
            403,
            "A session's change without its `X-CSRF-Token`, or from another `Origin`",
        ));
    }
    if api && change {
        answers.push((
            507,
            "Storage full: over `--max-db-bytes`, or the disk is full",
        ));
    }
    if operation.request_body.is_some() {
        answers.extend([
            (400, "Malformed JSON, or a duplicate key"),
            (408, "The body stopped arriving (see `--body-timeout-s`)"),
            (413, "The body is over the limit"),
            (415, "The body is not `Content-Type: application/json`"),
            (422, "Invalid fields, each by its dotted path"),
        ]);
    }
    let responses = &mut operation.responses.responses;
    for (status, description) in answers {
        responses
            .entry(status.to_string())
            .or_insert_with(|| RefOr::T(Response::new(description)));
    }
    for (status, response) in responses.iter_mut() {
        if let RefOr::T(response) = response {
            let error = status.parse::<u16>().is_ok_and(|status| status >= 400);
            as_problem(response, error);
        }
    }
}

/// A [`Problem`] body is said to be problem+json, and an error answer without a body
/// given has one.
fn as_problem(response: &mut Response, error: bool) {
    let names_problem = response.content.get("application/json").is_some_and(|content| {
        matches!(&content.schema, Some(RefOr::Ref(r)) if r.ref_location.ends_with("/Problem"))
    });
    if names_problem {
        let content = response
            .content
            .shift_remove("application/json")
            .expect("named above");
        response.content.insert(PROBLEM_JSON.to_string(), content);
    } else if error && response.content.is_empty() {
        response.content.insert(
            PROBLEM_JSON.to_string(),
            Content::new(Some(Ref::from_schema_name("Problem"))),
        );
    }
}
