//! The OpenAPI document tells the truth (issue 17): schemathesis (PyPI) generates requests
//! from it and checks the answers against it; the router has exactly its routes; the
//! Python example of the README runs against the server.

use std::process::Command;

use reqwest::Method;
use serde_json::{Value, json};

use crate::harness::{ADMIN, TestApp, create_token, workspace_root};

/// The methods a route could have; the document's operations are among them.
const METHODS: [&str; 5] = ["GET", "PUT", "POST", "DELETE", "PATCH"];
/// The phases schemathesis runs: all of them.
const PHASES: [&str; 4] = ["examples", "coverage", "fuzzing", "stateful"];
/// Generated cases per operation and phase: a bounded run of about half a minute. More
/// by hand: see the README.
const MAX_EXAMPLES: &str = "25";
/// The run's seed, so that a failure repeats.
const SEED: &str = "17";

/// The app schemathesis runs against. Its request rate is raised: one principal sends
/// thousands of requests in seconds, and the 429 answers would hide what the document
/// says of everything else (the rate limit and its documented 429 are tested in
/// access.rs).
async fn app() -> TestApp {
    TestApp::spawn(&["--rate-limit-per-s", "1000000"]).await
}

/// The document, as a client reads it.
async fn document(app: &TestApp) -> Value {
    app.get("/api/v1/openapi.json").await.expect(200)
}

/// Every `(method, path)` the document has, e.g. `("DELETE", "/api/v1/jobs/{id}")`.
fn operations(document: &Value) -> Vec<(String, String)> {
    let paths = document["paths"]
        .as_object()
        .expect("the document has paths");
    let mut operations = Vec::new();
    for (path, item) in paths {
        for method in item.as_object().expect("a path item is an object").keys() {
            operations.push((method.to_uppercase(), path.clone()));
        }
    }
    operations
}

/// `path` with each `{parameter}` filled in with a value no resource has.
fn concrete(path: &str) -> String {
    let mut url = String::new();
    let mut rest = path;
    while let Some(start) = rest.find('{') {
        let end = rest[start..].find('}').expect("a closed parameter") + start;
        url.push_str(&rest[..start]);
        url.push('1');
        rest = &rest[end + 1..];
    }
    url.push_str(rest);
    url
}

/// Whether an answer is the router's own: no route for the path, or none for the method.
fn is_routers_own(status: u16, body: &str) -> bool {
    let problem: Value = serde_json::from_str(body).unwrap_or(Value::Null);
    status == 405 || (status == 404 && problem["detail"] == "no such resource")
}

#[tokio::test]
async fn the_document_has_every_route_of_the_router_and_no_other() {
    let app = app().await;
    let document = document(&app).await;
    let operations = operations(&document);
    assert!(operations.len() >= 50, "{} operations", operations.len());
    // Every operation is routed: its answer is the handler's (e.g. 404 "there is no job
    // 1", 415 for a missing body), never the router's 404 or 405.
    for (method, path) in &operations {
        let url = concrete(path);
        let method = Method::from_bytes(method.as_bytes()).unwrap();
        let answer = app.send(method.clone(), &url, |r| r).await;
        assert!(
            !is_routers_own(answer.status(), &answer.text()),
            "{method} {path} is documented, but {url} answers {}: {}",
            answer.status(),
            answer.text()
        );
    }
    // Every other method of a documented path is the router's 405: it has no route the
    // document lacks there.
    let documented: std::collections::BTreeSet<_> = operations.iter().cloned().collect();
    let paths: std::collections::BTreeSet<_> = operations.iter().map(|(_, p)| p).collect();
    for path in paths {
        for method in METHODS {
            if documented.contains(&(method.to_string(), path.clone())) {
                continue;
            }
            let url = concrete(path);
            let answer = app
                .send(Method::from_bytes(method.as_bytes()).unwrap(), &url, |r| r)
                .await;
            assert_eq!(
                answer.status(),
                405,
                "{method} {url} is not documented: {}",
                answer.text()
            );
            let allow = answer.header("allow").to_string();
            answer.expect_problem(405);
            assert!(
                !allow.is_empty(),
                "{method} {url}: a 405 names what is allowed"
            );
        }
    }
    // Outside the document on purpose: the page's static files (the router's fallback),
    // and every other /api/v1 path, which is the router's 404 problem.
    let page = app.get("/").await;
    assert_eq!(page.status(), 200);
    assert!(page.header("content-type").starts_with("text/html"));
    let icon = app.get("/favicon.svg").await;
    assert_eq!(icon.status(), 200);
    assert!(icon.header("content-type").starts_with("image/svg"));
    for path in [
        "/api/v1",
        "/api/v1/",
        "/api/v1/jobz",
        "/api/v1/jobs/1/tracee",
    ] {
        let answer = app.get(path).await;
        assert!(
            is_routers_own(answer.status(), &answer.text()),
            "{path} is undocumented but answers {}: {}",
            answer.status(),
            answer.text()
        );
        answer.expect_problem(404);
    }
}

#[tokio::test]
async fn every_error_is_documented_as_a_problem_and_the_open_routes_need_no_principal() {
    let app = app().await;
    let document = document(&app).await;
    for (method, path) in operations(&document) {
        let operation = &document["paths"][&path][method.to_lowercase()];
        let responses = operation["responses"].as_object().unwrap();
        for (status, response) in responses {
            if status.parse::<u16>().unwrap() < 400 {
                continue;
            }
            let content = &response["content"];
            let media_types: Vec<_> = content.as_object().into_iter().flatten().collect();
            assert_eq!(media_types.len(), 1, "{method} {path} {status}: {content}");
            assert_eq!(
                content["application/problem+json"]["schema"]["$ref"],
                "#/components/schemas/Problem",
                "{method} {path} {status}: {content}"
            );
        }
        let open = operation["security"] == json!([]);
        let needs_principal =
            path.starts_with("/api/v1") && !(method == "POST" && path == "/api/v1/login");
        assert_eq!(
            !open, needs_principal,
            "{method} {path}: {}",
            operation["security"]
        );
        if needs_principal {
            assert!(responses.contains_key("401"), "{method} {path}");
        }
    }
    let problem = &document["components"]["schemas"]["Problem"];
    for field in ["type", "title", "status", "detail", "errors"] {
        assert!(
            problem["properties"][field].is_object(),
            "{field}: {problem}"
        );
    }
    let schemes = &document["components"]["securitySchemes"];
    assert_eq!(schemes["bearer"]["scheme"], "bearer");
    assert_eq!(schemes["session"]["in"], "cookie");
    assert_eq!(schemes["session"]["name"], "csdlab_session");
    // The media types of the bodies that are not JSON.
    let ok = |path: &str| document["paths"][path]["get"]["responses"]["200"]["content"].clone();
    assert!(ok("/api/v1/jobs/{id}/trace.csv")["text/csv"].is_object());
    assert!(ok("/api/v1/studies/{id}/members.csv")["text/csv"].is_object());
    for (path, event) in [
        ("/api/v1/jobs/{id}/events", "JobEvent"),
        ("/api/v1/studies/{id}/events", "StudyEvent"),
    ] {
        // One event: its name, and its data as JSON of the event's schema.
        let event_schema = &ok(path)["text/event-stream"]["schema"];
        let data = &event_schema["properties"]["data"];
        assert_eq!(
            data["contentMediaType"], "application/json",
            "{event_schema}"
        );
        let reference = format!("#/components/schemas/{event}");
        assert_eq!(data["contentSchema"]["$ref"], reference, "{event_schema}");
    }
    // A created resource links to its operations, for clients and the stateful phase.
    let links = &document["paths"]["/api/v1/jobs"]["post"]["responses"]["202"]["links"];
    assert_eq!(links["jobs_read"]["operationId"], "jobs_read", "{links}");
    assert_eq!(links["jobs_read"]["parameters"]["id"], "$response.body#/id");
    // The main bodies carry an example (which the examples phase sends).
    for schema in ["SubmitJob", "ScenarioBody", "StudyDefinition"] {
        let example = &document["components"]["schemas"][schema]["example"];
        assert!(example.is_object(), "{schema} has no example");
    }
    // Operation ids are unique, as generated clients need.
    let mut ids: Vec<String> = operations(&document)
        .iter()
        .map(|(m, p)| document["paths"][p][m.to_lowercase()]["operationId"].to_string())
        .collect();
    let count = ids.len();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), count, "operation ids repeat");
}

#[tokio::test]
async fn what_schemathesis_found_is_fixed() {
    let app = app().await;
    // A struct's fields as an array were taken as the struct.
    let problem = app
        .patch_json("/api/v1/users/tester", &json!([null, null]))
        .await
        .expect_problem(422);
    assert_eq!(problem["errors"][0]["field"], "", "{problem}");
    assert_eq!(problem["errors"][0]["message"], "must be a JSON object");
    // The one-time link without its secret was a plain-text 400.
    let problem = app.get("/login").await.expect_problem(422);
    assert!(
        problem["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("once")
    );
    // 30.0 is the integer 30, as JSON Schema's `integer` has it.
    let created = app
        .post_json(
            "/api/v1/tokens",
            &json!({ "name": "thirty", "expires_in_days": 30.0 }),
        )
        .await
        .expect(201);
    assert!(
        created["token"].as_str().unwrap().starts_with("csdlab_"),
        "{created}"
    );
    let problem = app
        .post_json(
            "/api/v1/tokens",
            &json!({ "name": "half", "expires_in_days": 30.5 }),
        )
        .await
        .expect_problem(422);
    assert_eq!(
        problem["errors"][0]["field"], "expires_in_days",
        "{problem}"
    );
    // max_points is an int64, as the document says (the query is read before the job).
    let problem = app
        .get("/api/v1/jobs/1/trace?max_points=9223372036854775808")
        .await
        .expect_problem(422);
    assert_eq!(problem["errors"][0]["field"], "max_points", "{problem}");
}

/// The id of the admin's token named `name`.
async fn token_id(app: &TestApp, name: &str) -> String {
    let tokens = app.get("/api/v1/tokens").await.expect(200);
    let token = tokens["items"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == name)
        .unwrap_or_else(|| panic!("no token {name}: {tokens}"));
    token["id"].as_str().unwrap().to_string()
}

/// Whether schemathesis is installed: without it the test says so and is skipped, as the
/// browser tests are without Chromium, except under `CI=true` (`.ci/run` installs it).
fn schemathesis_installed() -> bool {
    let found = Command::new("schemathesis")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI=true but schemathesis is missing: .ci/run must pip install schemathesis"
        );
        eprintln!("skipped: schemathesis not installed (python3 -m pip install schemathesis)");
    }
    found
}

#[tokio::test]
async fn schemathesis_finds_nothing_wrong_with_the_document() {
    if !schemathesis_installed() {
        return;
    }
    let app = app().await;
    // The principal's spare user and token, for the operations that would otherwise
    // demote or revoke the principal itself (tests/e2e/openapi/schemathesis.toml).
    app.add_user("spare", "viewer", None).await;
    let db = app.db.clone();
    tokio::task::spawn_blocking(move || create_token(&db, ADMIN, "admin", &["--name", "spare"]))
        .await
        .unwrap();
    let spare_token = token_id(&app, "spare").await;
    let report_dir = tempfile::tempdir().unwrap();
    let report = report_dir.path().join("report.json");
    let config = workspace_root().join("tests/e2e/openapi/schemathesis.toml");
    let url = app.url("/api/v1/openapi.json");
    let authorization = format!("Authorization: Bearer {}", app.token().unwrap());
    let mut command = Command::new("schemathesis");
    command
        .arg("--config-file")
        .arg(&config)
        .args(["run", &url, "-H", &authorization, "--checks", "all"])
        .args(["--phases", &PHASES.join(","), "--seed", SEED])
        .args([
            "--max-examples",
            MAX_EXAMPLES,
            "--no-color",
            "--report",
            "json",
        ])
        .arg("--report-json-path")
        .arg(&report)
        .env("CSDLAB_SPARE_USER", "spare")
        .env("CSDLAB_SPARE_TOKEN_ID", &spare_token)
        .current_dir(report_dir.path());
    let started = std::time::Instant::now();
    let output = tokio::task::spawn_blocking(move || command.output())
        .await
        .unwrap()
        .expect("run schemathesis (`python3 -m pip install schemathesis`, as .ci/run does)");
    let took = started.elapsed();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "schemathesis failed ({}):\n{stdout}\n{stderr}",
        output.status
    );
    let report: Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let summary = format!("{stdout}\n{report:#}");
    assert_eq!(report["exit_code"], 0, "{summary}");
    assert_eq!(report["complete"], true, "{summary}");
    assert_eq!(report["failures"], json!([]), "{summary}");
    assert_eq!(report["errors"], json!([]), "{summary}");
    assert_eq!(report["test_cases"]["errored"], 0, "{summary}");
    for phase in PHASES {
        assert_eq!(
            report["phases"][phase]["status"], "success",
            "{phase}: {summary}"
        );
    }
    // Every operation of the document, none skipped or filtered out, but the document's
    // own, which schemathesis leaves out: it read it to begin with.
    let document = document(&app).await;
    let operations = operations(&document);
    assert!(operations.contains(&("GET".to_string(), "/api/v1/openapi.json".to_string())));
    let total = operations.len() - 1;
    assert_eq!(report["operations"]["total"], total, "{summary}");
    assert_eq!(report["operations"]["tested"], total, "{summary}");
    assert_eq!(report["operations"]["errored"], 0, "{summary}");
    let generated = report["test_cases"]["generated"].as_u64().unwrap();
    assert!(
        generated >= 25 * total as u64,
        "{generated} cases: {summary}"
    );
    // The principal lasted the run.
    app.get("/api/v1/me").await.expect(200);
    println!(
        "schemathesis: {generated} cases over {total} operations in {:.1} s",
        took.as_secs_f64()
    );
}

/// The Python example, as the README shows it.
fn python_example() -> String {
    let path = workspace_root().join("examples/python/csdlab_client.py");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The one line of `stdout` that starts with `label` and a space, the rest split.
fn printed<'a>(stdout: &'a str, label: &str) -> Vec<&'a str> {
    let lines: Vec<_> = stdout
        .lines()
        .filter_map(|line| line.strip_prefix(label)?.strip_prefix(' '))
        .collect();
    assert_eq!(lines.len(), 1, "one {label:?} line in {stdout}");
    lines[0].split(' ').collect()
}

#[tokio::test]
async fn the_python_example_runs_a_job_follows_it_and_reads_its_csv() {
    let app = app().await;
    let script = workspace_root().join("examples/python/csdlab_client.py");
    let output = Command::new("python3")
        .arg(&script)
        .env("CSDLAB_URL", app.base_url())
        .env("CSDLAB_TOKEN", app.token().unwrap())
        .current_dir(script.parent().unwrap())
        .output()
        .expect("run python3");
    let stdout = String::from_utf8_lossy(&output.stdout).to_string();
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // The job it printed is on the server, succeeded, with the example's label.
    let job_line = printed(&stdout, "job");
    let (id, status) = (job_line[0], job_line[1]);
    assert_eq!(status, "succeeded", "{stdout}");
    let job = app.jobs().get(id).await.expect(200);
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["label"], "from Python", "{job}");
    // What it read is the job's trace: its rows and its frequency's extremes.
    let csv = app.jobs().trace_csv(id, "channels=frequency_hz").await;
    assert_eq!(csv.status(), 200);
    let text = csv.text();
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let column = reader
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "frequency_hz")
        .unwrap();
    let frequency: Vec<f64> = reader
        .records()
        .map(|r| r.unwrap()[column].parse().unwrap())
        .collect();
    assert!(frequency.len() > 100, "{} rows", frequency.len());
    assert_eq!(printed(&stdout, "rows"), [frequency.len().to_string()]);
    let extremes = printed(&stdout, "frequency_hz");
    let min = frequency.iter().copied().fold(f64::INFINITY, f64::min);
    let max = frequency.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(extremes[0].parse::<f64>().unwrap(), min, "{stdout}");
    assert_eq!(extremes[1].parse::<f64>().unwrap(), max, "{stdout}");
}

#[test]
fn the_readme_shows_the_python_example_as_it_is() {
    let readme = std::fs::read_to_string(workspace_root().join("README.md")).unwrap();
    let script = python_example();
    let block = format!("```python\n{script}```\n");
    assert!(
        readme.contains(&block),
        "README.md's python block differs from examples/python/csdlab_client.py"
    );
}
