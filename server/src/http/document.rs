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
    components(schemas(
        Problem,
        FieldErrorBody,
        crate::jobs::events::JobEvent,
        sim_core::recording::RecordingSpec
    )),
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

#[cfg(test)]
mod tests {
    use serde_json::{Value, json};

    /// `schema`, or what its `$ref` names in the document's components.
    fn resolve<'a>(document: &'a Value, schema: &'a Value) -> &'a Value {
        match schema.get("$ref").and_then(Value::as_str) {
            Some(reference) => {
                let name = reference.rsplit('/').next().expect("a named reference");
                let found = &document["components"]["schemas"][name];
                assert!(found.is_object(), "{reference} is in the components");
                found
            }
            None => schema,
        }
    }

    const BOUNDS: [&str; 5] = [
        "minimum",
        "maximum",
        "exclusiveMinimum",
        "exclusiveMaximum",
        "multipleOf",
    ];

    /// Every property below `schema` that states a numeric bound, by dotted path. A
    /// section is a `$ref` (wrapped in a one-item `oneOf` beside its default); a profile's
    /// `oneOf` of breakpoints or a recording is a leaf.
    fn bounded(document: &Value, schema: &Value, path: &str, out: &mut Vec<(String, Value)>) {
        let schema = resolve(document, schema);
        if let Some([only]) = schema
            .get("oneOf")
            .and_then(Value::as_array)
            .map(Vec::as_slice)
        {
            return bounded(document, only, path, out);
        }
        if let Some(properties) = schema.get("properties").and_then(Value::as_object) {
            for (name, property) in properties {
                let path = if path.is_empty() {
                    name.clone()
                } else {
                    format!("{path}.{name}")
                };
                bounded(document, property, &path, out);
            }
        } else if BOUNDS.iter().any(|bound| schema.get(bound).is_some()) {
            out.push((path.to_string(), schema.clone()));
        }
    }

    /// The default scenario with `value` at dotted `path`, as a document.
    fn with(path: &str, value: Value) -> Value {
        let mut document = serde_json::to_value(sim_core::Scenario::default()).unwrap();
        // An optional field the default leaves out (`solver.step_s`) goes into its parent.
        let (parent, name) = path.rsplit_once('.').unwrap_or(("", path));
        let pointer = if parent.is_empty() {
            String::new()
        } else {
            format!("/{}", parent.replace('.', "/"))
        };
        document
            .pointer_mut(&pointer)
            .and_then(Value::as_object_mut)
            .expect("a scenario field's parent")
            .insert(name.to_string(), value);
        document
    }

    fn errors_at(path: &str, value: &Value) -> Vec<String> {
        match crate::input::scenario(with(path, value.clone())) {
            Ok(_) => Vec::new(),
            Err(errors) => errors
                .into_iter()
                .filter(|e| e.field == path)
                .map(|e| e.message)
                .collect(),
        }
    }

    /// The document's scenario schema and sim-core's validation agree at every bound the
    /// schema states: a value just beyond it is refused at that field, and an inclusive
    /// bound itself is accepted there (other fields may then object, as the duration to a
    /// step that does not divide it: only the field's own errors are read).
    #[test]
    fn every_bound_of_the_scenario_schema_is_one_validation_enforces() {
        let document: Value = serde_json::from_str(super::super::openapi_json()).unwrap();
        let scenario = &document["components"]["schemas"]["Scenario"];
        let mut fields = Vec::new();
        bounded(&document, scenario, "", &mut fields);
        let paths: Vec<&str> = fields.iter().map(|(p, _)| p.as_str()).collect();
        assert_eq!(fields.len(), 33, "bounded fields: {paths:?}");
        for must in [
            "duration_s",
            "solver.step_s",
            "solver.tolerance_hz",
            "hydraulics.pistons",
            "generator.poles",
        ] {
            assert!(paths.contains(&must), "{must} in {paths:?}");
        }
        for (path, schema) in &fields {
            let integer = schema["type"] == "integer";
            let number = |key: &str| schema.get(key).and_then(Value::as_f64);
            let beyond = |bound: f64, sign: f64| {
                if integer {
                    json!(bound as i64 + sign as i64)
                } else {
                    json!(bound + sign * (bound.abs() * 1e-6).max(1e-12))
                }
            };
            let mut refused = Vec::new();
            let mut accepted = Vec::new();
            if let Some(min) = number("minimum") {
                refused.push(beyond(min, -1.0));
                accepted.push(if integer {
                    json!(min as i64)
                } else {
                    json!(min)
                });
            }
            if let Some(max) = number("maximum") {
                refused.push(beyond(max, 1.0));
                accepted.push(json!(max));
            }
            if let Some(min) = number("exclusiveMinimum") {
                refused.push(json!(min));
            }
            if let Some(max) = number("exclusiveMaximum") {
                refused.push(json!(max));
            }
            if let Some(step) = number("multipleOf") {
                let low = number("minimum").unwrap_or(0.0);
                refused.push(json!((low + step / 2.0) as i64));
            }
            for value in refused {
                assert!(
                    !errors_at(path, &value).is_empty(),
                    "{path} = {value} is beyond the schema's {schema} but validation accepts it"
                );
            }
            for value in accepted {
                let errors = errors_at(path, &value);
                assert!(
                    errors.is_empty(),
                    "{path} = {value} is within the schema's {schema} but refused: {errors:?}"
                );
            }
        }
    }
}
