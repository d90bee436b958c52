//! The OpenAPI document: what each handler's `#[utoipa::path]` says, completed with what
//! the layers around every handler can answer (the `Host` check, the principal and its
//! rate, a session's CSRF check, the JSON body extractor, the database, a panic), every
//! error as `application/problem+json`.

use utoipa::OpenApi;
use utoipa::openapi::link::LinkBuilder;
use utoipa::openapi::path::{Operation, PathItem};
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

/// The operations that create a resource, the path parameter naming it, and where its
/// value is in their answer: each answer links to every operation on the resource.
const CREATORS: [(&str, &str, &str, &str); 6] = [
    ("/api/v1/jobs", "/api/v1/jobs/{id}", "id", "/id"),
    ("/api/v1/scenarios", "/api/v1/scenarios/{id}", "id", "/id"),
    (
        "/api/v1/scenarios/import",
        "/api/v1/scenarios/{id}",
        "id",
        "/id",
    ),
    ("/api/v1/studies", "/api/v1/studies/{id}", "id", "/id"),
    ("/api/v1/tokens", "/api/v1/tokens/{id}", "id", "/id"),
    ("/api/v1/users", "/api/v1/users/{name}", "name", "/name"),
];

/// Completes the merged document of every route: the answers of the layers, each
/// operation's security as [`needs_principal`] decides it, errors as problem+json, the
/// links from a created resource to its operations.
pub fn complete(openapi: &mut utoipa::openapi::OpenApi) {
    complete_operations(openapi);
    for (creator, resource, parameter, pointer) in CREATORS {
        link_created(openapi, creator, resource, parameter, pointer);
    }
}

/// Every operation slot of a path item, with its method.
fn operations_mut(item: &mut PathItem) -> [(&'static str, &mut Option<Operation>); 8] {
    [
        ("GET", &mut item.get),
        ("PUT", &mut item.put),
        ("POST", &mut item.post),
        ("DELETE", &mut item.delete),
        ("OPTIONS", &mut item.options),
        ("HEAD", &mut item.head),
        ("PATCH", &mut item.patch),
        ("TRACE", &mut item.trace),
    ]
}

/// Links the success answer of `POST creator` to every operation under `resource`, its
/// `parameter` taken from the answer's body at `pointer`.
fn link_created(
    openapi: &mut utoipa::openapi::OpenApi,
    creator: &str,
    resource: &str,
    parameter: &str,
    pointer: &str,
) {
    let mut targets = Vec::new();
    for (path, item) in openapi.paths.paths.iter_mut() {
        if path != resource && !path.starts_with(&format!("{resource}/")) {
            continue;
        }
        // Only the operations the created resource's id alone identifies.
        if path.matches('{').count() > 1 {
            continue;
        }
        for (_, operation) in operations_mut(item) {
            if let Some(id) = operation.as_ref().and_then(|o| o.operation_id.clone()) {
                targets.push(id);
            }
        }
    }
    let Some(post) = openapi
        .paths
        .paths
        .get_mut(creator)
        .and_then(|item| item.post.as_mut())
    else {
        panic!("no POST {creator} to link from");
    };
    let created = post
        .responses
        .responses
        .iter_mut()
        .find(|(status, _)| status.starts_with('2'));
    if let Some((_, RefOr::T(response))) = created {
        for target in targets {
            let link = LinkBuilder::new()
                .operation_id(&target)
                .parameter(parameter, format!("$response.body#{pointer}"))
                .build();
            response.links.insert(target, RefOr::T(link));
        }
    }
}

fn complete_operations(openapi: &mut utoipa::openapi::OpenApi) {
    for (path, item) in openapi.paths.paths.iter_mut() {
        for (method, operation) in operations_mut(item) {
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

/// The document as JSON text, with what utoipa 5.5 cannot write:
/// - a link's `operationId` (its `Link` writes `operation_id`, which no client reads);
/// - an event stream's schema, which is one event's: its name, and its `data` as JSON of
///   the schema the handler names (`contentSchema` is JSON Schema's, not utoipa's).
pub fn to_json(openapi: &utoipa::openapi::OpenApi) -> String {
    let mut document = serde_json::to_value(openapi).expect("the OpenAPI document serialises");
    let operations = document["paths"]
        .as_object_mut()
        .into_iter()
        .flat_map(|paths| paths.values_mut())
        .filter_map(|item| item.as_object_mut())
        .flat_map(|item| item.values_mut());
    for operation in operations {
        let links = operation
            .get_mut("responses")
            .and_then(|responses| responses.as_object_mut())
            .into_iter()
            .flat_map(|responses| responses.values_mut())
            .filter_map(|response| response.get_mut("links")?.as_object_mut())
            .flat_map(|links| links.values_mut())
            .filter_map(|link| link.as_object_mut());
        for link in links {
            if let Some(id) = link.remove("operation_id") {
                link.insert("operationId".to_string(), id);
            }
        }
        let streams = operation
            .get_mut("responses")
            .and_then(|responses| responses.as_object_mut())
            .into_iter()
            .flat_map(|responses| responses.values_mut())
            .filter_map(|response| response.pointer_mut("/content/text~1event-stream/schema"));
        for schema in streams {
            *schema = serde_json::json!({
                "type": "object",
                "required": ["event", "data"],
                "properties": {
                    "event": {"type": "string", "enum": ["progress", "status"]},
                    "data": {
                        "type": "string",
                        "contentMediaType": "application/json",
                        "contentSchema": schema.clone(),
                    },
                },
            });
        }
    }
    serde_json::to_string(&document).expect("JSON serialises")
}
