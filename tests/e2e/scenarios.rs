//! The scenario archive (issue 5): versions, runs from the archive, search, diff,
//! export/import, and every refusal as problem+json with nothing stored.

use std::collections::BTreeSet;

use crate::harness::TestServer;
use serde_json::{Value, json};

use crate::{error_fields, expect_problem, id_of};

/// A short scenario (0.2 simulated seconds) with a given leakage coefficient and PID kp.
fn document(leakage: f64, kp: f64) -> Value {
    json!({
        "duration_s": 0.2,
        "hydraulics": { "leakage_coefficient": leakage },
        "controller": { "pid": { "kp": kp } },
    })
}

async fn send(
    server: &TestServer,
    method: reqwest::Method,
    path: &str,
    body: Option<&Value>,
) -> reqwest::Response {
    let mut request = server.client().request(method, server.url(path));
    if let Some(body) = body {
        request = request.json(body);
    }
    request.send().await.expect("the request is answered")
}

async fn post_to(server: &TestServer, path: &str, body: Value) -> reqwest::Response {
    send(server, reqwest::Method::POST, path, Some(&body)).await
}

/// Reads a JSON answer, asserting its status first.
async fn expect_json(response: reqwest::Response, status: u16) -> Value {
    let actual = response.status().as_u16();
    let text = response.text().await.expect("a body");
    assert_eq!(actual, status, "unexpected status; body: {text}");
    serde_json::from_str(&text).expect("a JSON body")
}

async fn create(server: &TestServer, body: &Value) -> Value {
    expect_json(
        post_to(server, "/api/v1/scenarios", body.clone()).await,
        201,
    )
    .await
}

async fn put(server: &TestServer, id: &str, body: &Value) -> reqwest::Response {
    let path = format!("/api/v1/scenarios/{id}");
    send(server, reqwest::Method::PUT, &path, Some(body)).await
}

async fn delete(server: &TestServer, id: &str) -> reqwest::Response {
    let path = format!("/api/v1/scenarios/{id}");
    send(server, reqwest::Method::DELETE, &path, None).await
}

/// Every page of `GET /api/v1/scenarios?{query}` (with `limit`), names in order.
async fn list_all(server: &TestServer, query: &str, limit: usize) -> Vec<String> {
    let mut names = Vec::new();
    let mut cursor: Option<String> = None;
    let mut pages = 0;
    loop {
        let mut path = format!("/api/v1/scenarios?limit={limit}&{query}");
        if let Some(cursor) = &cursor {
            path.push_str(&format!("&cursor={cursor}"));
        }
        let page = server.get_json(&path).await;
        let items = page["items"].as_array().unwrap();
        assert!(
            items.len() <= limit,
            "a page holds at most `limit` items: {page}"
        );
        names.extend(
            items
                .iter()
                .map(|s| s["name"].as_str().unwrap().to_string()),
        );
        pages += 1;
        assert!(pages < 50, "pagination does not end");
        match page["next_cursor"].as_str() {
            Some(next) => cursor = Some(next.to_string()),
            None => return names,
        }
    }
}

async fn scenario_count(server: &TestServer) -> usize {
    list_all(server, "", 100).await.len()
}

#[tokio::test]
async fn create_and_two_updates_give_three_readable_runnable_versions() {
    let server = TestServer::start().await;
    let first = server
        .client()
        .post(server.url("/api/v1/scenarios"))
        .header("X-Csdlab-User", "ana")
        .json(&json!({
            "name": "Leaky pump",
            "description": "worn pump, high leakage",
            "tags": ["pump", "leakage"],
            "scenario": document(4e-12, 2e-6),
        }))
        .send()
        .await
        .unwrap();
    let location = first.headers()["location"].to_str().unwrap().to_string();
    let v1 = expect_json(first, 201).await;
    let id = id_of(&v1);
    assert_eq!(location, format!("/api/v1/scenarios/{id}/versions/1"));
    assert_eq!(v1["version"], 1);
    assert_eq!(
        v1["author"], "ana",
        "the X-Csdlab-User header names the author"
    );
    assert_eq!(
        v1["scenario"]["solver"]["step_s"], 1e-5,
        "stored resolved: defaults filled in"
    );

    let v2 = expect_json(
        put(
            &server,
            &id,
            &json!({
                "name": "Leaky pump",
                "description": "worn pump, higher leakage",
                "tags": ["pump", "leakage"],
                "author": "ben",
                "scenario": document(6e-12, 2e-6),
            }),
        )
        .await,
        201,
    )
    .await;
    assert_eq!(
        (v2["version"].as_i64(), v2["author"].as_str()),
        (Some(2), Some("ben"))
    );
    let v3_body = json!({
        "name": "Leaky pump, new PID",
        "tags": ["pump", "pid"],
        "scenario": document(6e-12, 3e-6),
    });
    let v3 = expect_json(put(&server, &id, &v3_body).await, 201).await;
    assert_eq!(v3["version"], 3);
    assert_eq!(v3["author"], "anonymous");
    assert_eq!(v3["changed"], true);

    // The same content again makes no version.
    let same = expect_json(put(&server, &id, &v3_body).await, 200).await;
    assert_eq!(
        (same["version"].as_i64(), same["changed"].as_bool()),
        (Some(3), Some(false))
    );

    let history = server
        .get_json(&format!("/api/v1/scenarios/{id}/versions"))
        .await;
    let numbers: Vec<i64> = history["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["version"].as_i64().unwrap())
        .collect();
    assert_eq!(numbers, [3, 2, 1], "the history, newest first");
    assert_eq!(
        history["items"][2]["description"],
        "worn pump, high leakage"
    );

    let latest = server.get_json(&format!("/api/v1/scenarios/{id}")).await;
    assert_eq!(latest["version"], 3);
    assert_eq!(latest["name"], "Leaky pump, new PID");

    let expected = [(1, 4e-12, 2e-6), (2, 6e-12, 2e-6), (3, 6e-12, 3e-6)];
    let mut jobs = Vec::new();
    for (number, leakage, kp) in expected {
        let version = server
            .get_json(&format!("/api/v1/scenarios/{id}/versions/{number}"))
            .await;
        assert_eq!(version["version"], number);
        assert_eq!(version["latest_version"], 3);
        assert_eq!(
            version["scenario"]["hydraulics"]["leakage_coefficient"],
            leakage
        );
        assert_eq!(version["scenario"]["controller"]["pid"]["kp"], kp);
        let job = server
            .submit(&json!({ "scenario_id": id, "version": number }))
            .await;
        jobs.push((number, id_of(&job), version["scenario"].clone()));
    }
    // Without a version, a job runs the latest.
    let latest_job = server.submit(&json!({ "scenario_id": id })).await;
    jobs.push((3, id_of(&latest_job), latest["scenario"].clone()));

    for (number, job_id, scenario) in jobs {
        let job = server.wait_finished(&job_id).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(job["scenario_id"], id.as_str());
        assert_eq!(job["scenario_version"], number);
        assert_eq!(
            job["scenario"], scenario,
            "the job ran version {number}'s document"
        );
    }
}

#[tokio::test]
async fn search_and_tag_filter_find_exactly_the_expected_scenarios_across_pages() {
    let server = TestServer::start().await;
    let archive = [
        ("Leaky pump", "worn pump", &["pump", "leakage"][..]),
        (
            "Cold start",
            "icing minimum N2, pump warm-up",
            &["engine"][..],
        ),
        ("Load steps", "20 to 45 kW", &["load"][..]),
        ("Pump relief", "relief valve opens", &["PUMP", "relief"][..]),
        ("Gain study 1", "PID gains", &["pid"][..]),
        ("Gain study 2", "PID gains, faster", &["pid", "pump"][..]),
        ("100% load", "literal percent in the name", &["load"][..]),
    ];
    for (name, description, tags) in archive {
        create(&server, &json!({
            "name": name, "description": description, "tags": tags, "scenario": document(2e-12, 2e-6),
        }))
        .await;
    }

    // Newest first, three pages of at most 3.
    let all = list_all(&server, "", 3).await;
    let expected: Vec<String> = archive
        .iter()
        .rev()
        .map(|(name, ..)| name.to_string())
        .collect();
    assert_eq!(all, expected);

    // Name or description, ignoring case.
    let found = list_all(&server, "q=PUMP", 2).await;
    assert_eq!(
        found,
        ["Pump relief", "Cold start", "Leaky pump"].map(String::from)
    );
    let found: BTreeSet<String> = list_all(&server, "q=gain", 1).await.into_iter().collect();
    assert_eq!(
        found,
        BTreeSet::from(["Gain study 1".to_string(), "Gain study 2".to_string()])
    );
    // `%` is a character to find, not a wildcard.
    assert_eq!(list_all(&server, "q=%25", 2).await, ["100% load"]);

    // A tag, ignoring case; tag and text together.
    let tagged = list_all(&server, "tag=pump", 2).await;
    assert_eq!(
        tagged,
        ["Gain study 2", "Pump relief", "Leaky pump"].map(String::from)
    );
    assert_eq!(
        list_all(&server, "tag=pump&q=gain", 2).await,
        ["Gain study 2"]
    );
    assert!(list_all(&server, "tag=nothing", 2).await.is_empty());

    // A new version moves a scenario to the front.
    let leaky = server.get_json("/api/v1/scenarios?q=leaky").await;
    let id = id_of(&leaky["items"][0]);
    expect_json(
        put(
            &server,
            &id,
            &json!({
                "name": "Leaky pump", "tags": ["pump"], "scenario": document(5e-12, 2e-6),
            }),
        )
        .await,
        201,
    )
    .await;
    assert_eq!(list_all(&server, "tag=pump", 2).await[0], "Leaky pump");

    for bad in ["limit=0", "limit=101", "cursor=abc"] {
        let problem =
            expect_problem(server.get(&format!("/api/v1/scenarios?{bad}")).await, 422).await;
        assert_eq!(error_fields(&problem), [bad.split('=').next().unwrap()]);
    }
}

#[tokio::test]
async fn a_diff_names_exactly_the_changed_fields() {
    let server = TestServer::start().await;
    let v1 = create(
        &server,
        &json!({ "name": "Diffed", "scenario": document(4e-12, 2e-6) }),
    )
    .await;
    let id = id_of(&v1);
    let mut changed = document(6e-12, 2e-6);
    changed["engine"] = json!({ "n2_rpm": [[0, 11000], [0.1, 11500]] });
    changed["controller"]["feedforward"] = json!("none");
    expect_json(
        put(
            &server,
            &id,
            &json!({ "name": "Diffed", "scenario": changed }),
        )
        .await,
        201,
    )
    .await;

    let diff = server
        .get_json(&format!("/api/v1/scenarios/{id}/versions/1/diff/2"))
        .await;
    assert_eq!(
        diff,
        json!({ "changes": [
            { "path": "engine.n2_rpm", "a": [[0.0, 11000.0]], "b": [[0.0, 11000.0], [0.1, 11500.0]] },
            { "path": "hydraulics.leakage_coefficient", "a": 4e-12, "b": 6e-12 },
            { "path": "controller.feedforward", "a": "auto", "b": "none" },
        ]}),
        "only the changed leaves, in document order"
    );
    let reverse = server
        .get_json(&format!("/api/v1/scenarios/{id}/versions/2/diff/1"))
        .await;
    assert_eq!(
        reverse["changes"][1],
        json!({ "path": "hydraulics.leakage_coefficient", "a": 6e-12, "b": 4e-12 })
    );
    let none = server
        .get_json(&format!("/api/v1/scenarios/{id}/versions/2/diff/2"))
        .await;
    assert_eq!(none, json!({ "changes": [] }));
    expect_problem(
        server
            .get(&format!("/api/v1/scenarios/{id}/versions/1/diff/3"))
            .await,
        404,
    )
    .await;

    // The compare view's diff: the documents two jobs ran.
    let a = server
        .submit(&json!({ "scenario_id": id, "version": 1 }))
        .await;
    let b = server
        .submit(&json!({ "scenario": document(4e-12, 3e-6) }))
        .await;
    let path = format!(
        "/api/v1/scenarios/diff?a_job={}&b_job={}",
        id_of(&a),
        id_of(&b)
    );
    let jobs = server.get_json(&path).await;
    assert_eq!(
        jobs,
        json!({ "changes": [{ "path": "controller.pid.kp", "a": 2e-6, "b": 3e-6 }] })
    );
    let missing = expect_problem(server.get("/api/v1/scenarios/diff?a_job=x").await, 422).await;
    assert_eq!(error_fields(&missing), ["a_job", "b_job"]);
    expect_problem(
        server
            .get(&format!(
                "/api/v1/scenarios/diff?a_job={}&b_job=nope",
                id_of(&a)
            ))
            .await,
        404,
    )
    .await;
}

#[tokio::test]
async fn export_then_import_into_a_fresh_database_reproduces_the_history() {
    let source = TestServer::start().await;
    let v1 = create(
        &source,
        &json!({
            "name": "Travelling", "description": "v1", "tags": ["a"], "author": "ana",
            "scenario": document(2e-12, 2e-6),
        }),
    )
    .await;
    let id = id_of(&v1);
    for (n, author) in [(2, "ben"), (3, "cy")] {
        let body = json!({
            "name": "Travelling", "description": format!("v{n}"), "tags": ["a", format!("t{n}")],
            "author": author, "scenario": document(f64::from(n) * 1e-12, 2e-6),
        });
        expect_json(put(&source, &id, &body).await, 201).await;
    }
    let response = source.get(&format!("/api/v1/scenarios/{id}/export")).await;
    let disposition = response.headers()["content-disposition"]
        .to_str()
        .unwrap()
        .to_string();
    assert_eq!(
        disposition,
        "attachment; filename=\"Travelling.csdlab-scenario.json\""
    );
    let file = expect_json(response, 200).await;
    assert_eq!(file["format"], "csdlab-scenario-export");
    assert_eq!(file["format_version"], 1);
    assert_eq!(file["versions"].as_array().unwrap().len(), 3);

    let target = TestServer::start().await;
    let imported = expect_json(
        post_to(&target, "/api/v1/scenarios/import", file.clone()).await,
        201,
    )
    .await;
    let new_id = id_of(&imported);
    assert_eq!(imported["version"], 3);

    assert_eq!(
        source
            .get_json(&format!("/api/v1/scenarios/{id}/versions"))
            .await,
        target
            .get_json(&format!("/api/v1/scenarios/{new_id}/versions"))
            .await,
        "the same history: numbers, names, tags, authors, timestamps"
    );
    for n in 1..=3 {
        let mut a = source
            .get_json(&format!("/api/v1/scenarios/{id}/versions/{n}"))
            .await;
        let mut b = target
            .get_json(&format!("/api/v1/scenarios/{new_id}/versions/{n}"))
            .await;
        a["id"] = Value::Null;
        b["id"] = Value::Null;
        assert_eq!(a, b, "version {n} is the same after the round trip");
    }
    let summary = |page: Value| {
        let mut item = page["items"][0].clone();
        item["id"] = Value::Null;
        item
    };
    assert_eq!(
        summary(source.get_json("/api/v1/scenarios").await),
        summary(target.get_json("/api/v1/scenarios").await),
        "the listing agrees: name, author, timestamps, latest version"
    );
    let export_again = target
        .get_json(&format!("/api/v1/scenarios/{new_id}/export"))
        .await;
    assert_eq!(
        export_again, file,
        "the imported scenario exports the same file"
    );

    // A second import of the same file clashes by name unless renamed.
    let clash = expect_problem(
        post_to(&target, "/api/v1/scenarios/import", file.clone()).await,
        409,
    )
    .await;
    assert!(
        clash["detail"].as_str().unwrap().contains("rename"),
        "{clash}"
    );
    let renamed = expect_json(
        post_to(
            &target,
            "/api/v1/scenarios/import?rename=Travelling%202",
            file.clone(),
        )
        .await,
        201,
    )
    .await;
    assert_eq!(renamed["name"], "Travelling 2");
    assert_eq!(scenario_count(&target).await, 2);
}

#[tokio::test]
async fn bad_input_is_refused_as_problem_json_and_nothing_is_stored() {
    let server = TestServer::start().await;
    let v1 = create(
        &server,
        &json!({ "name": "Only one", "scenario": document(2e-12, 2e-6) }),
    )
    .await;
    let id = id_of(&v1);
    let post = |body: Value| post_to(&server, "/api/v1/scenarios", body);

    // An invalid scenario document: every bad field, by its path in the scenario.
    let invalid = expect_problem(
        post(json!({
            "name": "Broken",
            "scenario": { "duration_s": -1, "hydraulics": { "leakage_coefficient": -1e-12 } },
        }))
        .await,
        422,
    )
    .await;
    let fields = error_fields(&invalid);
    assert!(fields.contains(&"duration_s".to_string()), "{invalid}");
    assert!(
        fields.contains(&"hydraulics.leakage_coefficient".to_string()),
        "{invalid}"
    );
    let unknown = expect_problem(
        post(json!({ "name": "Typo", "scenario": { "hydraulics": { "leakage": 1 } } })).await,
        422,
    )
    .await;
    assert_eq!(error_fields(&unknown), ["hydraulics.leakage"]);
    let unknown_top = expect_problem(
        post(json!({ "name": "Typo", "tag": ["x"], "scenario": {} })).await,
        422,
    )
    .await;
    assert_eq!(error_fields(&unknown_top), ["tag"]);

    // Name, tags, description, scenario: all problems at once.
    let tags: Vec<String> = (0..21).map(|i| format!("t{i}")).collect();
    let metadata = expect_problem(
        post(json!({ "name": "  ", "tags": tags, "description": "x".repeat(10_001) })).await,
        422,
    )
    .await;
    assert_eq!(
        error_fields(&metadata),
        ["name", "description", "tags", "scenario"]
    );
    let long_tag = expect_problem(
        post(json!({
            "name": "x".repeat(201), "tags": ["ok", "y".repeat(51), "OK"], "scenario": {},
        }))
        .await,
        422,
    )
    .await;
    assert_eq!(error_fields(&long_tag), ["name", "tags[1]", "tags[2]"]);
    expect_problem(
        server
            .client()
            .post(server.url("/api/v1/scenarios"))
            .header("content-type", "application/json")
            .body("{\"name\": ")
            .send()
            .await
            .unwrap(),
        400,
    )
    .await;

    // Names are unique ignoring case, on create and on rename.
    let clash = expect_problem(
        post(json!({ "name": "ONLY ONE", "scenario": {} })).await,
        409,
    )
    .await;
    assert!(
        clash["detail"]
            .as_str()
            .unwrap()
            .contains("already has a scenario named"),
        "{clash}"
    );
    let other = create(&server, &json!({ "name": "Second", "scenario": {} })).await;
    let rename = expect_problem(
        put(
            &server,
            &id_of(&other),
            &json!({ "name": "only one", "scenario": {} }),
        )
        .await,
        409,
    )
    .await;
    assert!(
        rename["detail"]
            .as_str()
            .unwrap()
            .contains("already has a scenario named"),
        "{rename}"
    );
    expect_problem(
        put(
            &server,
            &id,
            &json!({ "name": "Only one", "scenario": { "duration_s": 0 } }),
        )
        .await,
        422,
    )
    .await;

    // Unknown scenarios and versions.
    expect_problem(server.get("/api/v1/scenarios/nope").await, 404).await;
    expect_problem(server.get("/api/v1/scenarios/nope/versions").await, 404).await;
    expect_problem(
        put(&server, "nope", &json!({ "name": "X", "scenario": {} })).await,
        404,
    )
    .await;
    let missing = expect_problem(
        server
            .get(&format!("/api/v1/scenarios/{id}/versions/2"))
            .await,
        404,
    )
    .await;
    assert!(
        missing["detail"].as_str().unwrap().contains("no version 2"),
        "{missing}"
    );
    expect_problem(
        server
            .get(&format!("/api/v1/scenarios/{id}/versions/one"))
            .await,
        404,
    )
    .await;
    let jobs = |body: Value| post_to(&server, "/api/v1/jobs", body);
    let no_version =
        expect_problem(jobs(json!({ "scenario_id": id, "version": 2 })).await, 422).await;
    assert_eq!(error_fields(&no_version), ["version"]);
    let no_scenario = expect_problem(jobs(json!({ "scenario_id": "nope" })).await, 422).await;
    assert_eq!(error_fields(&no_scenario), ["scenario_id"]);
    let both = expect_problem(
        jobs(json!({ "scenario_id": id, "scenario": {} })).await,
        422,
    )
    .await;
    assert_eq!(error_fields(&both), ["scenario_id"]);

    // An import file with one bad version stores nothing at all.
    let mut file = server
        .get_json(&format!("/api/v1/scenarios/{id}/export"))
        .await;
    let mut second = file["versions"][0].clone();
    second["version"] = json!(2);
    second["scenario"]["hydraulics"]["leakage_coefficient"] = json!(-1);
    file["versions"].as_array_mut().unwrap().push(second);
    let rename = "/api/v1/scenarios/import?rename=Imported";
    let bad_file = expect_problem(post_to(&server, rename, file.clone()).await, 422).await;
    assert_eq!(
        error_fields(&bad_file),
        ["versions[1].scenario.hydraulics.leakage_coefficient"]
    );
    file["format_version"] = json!(2);
    file["versions"][1]["version"] = json!(5);
    let bad_file = expect_problem(post_to(&server, rename, file.clone()).await, 422).await;
    assert_eq!(
        error_fields(&bad_file),
        [
            "format_version",
            "versions[1].version",
            "versions[1].scenario.hydraulics.leakage_coefficient"
        ]
    );
    let clash = expect_problem(
        post_to(
            &server,
            "/api/v1/scenarios/import",
            json!({
                "format": "csdlab-scenario-export", "format_version": 1,
                "scenario": file["scenario"], "versions": [file["versions"][0]],
            }),
        )
        .await,
        409,
    )
    .await;
    assert!(
        clash["detail"].as_str().unwrap().contains("rename"),
        "{clash}"
    );

    assert_eq!(
        list_all(&server, "", 10).await,
        ["Second", "Only one"],
        "nothing else was stored"
    );
    let history = server
        .get_json(&format!("/api/v1/scenarios/{id}/versions"))
        .await;
    assert_eq!(history["items"].as_array().unwrap().len(), 1);
    let all_jobs = server.get_json("/api/v1/jobs").await;
    assert!(
        all_jobs["items"].as_array().unwrap().is_empty(),
        "no job was queued"
    );
}

#[tokio::test]
async fn deleting_a_scenario_keeps_the_jobs_that_ran_it() {
    let server = TestServer::start().await;
    let v1 = create(
        &server,
        &json!({ "name": "Short-lived", "scenario": document(3e-12, 2e-6) }),
    )
    .await;
    let id = id_of(&v1);
    let job = server.submit(&json!({ "scenario_id": id })).await;
    let job = server.wait_finished(&id_of(&job)).await;
    assert_eq!(job["status"], "succeeded", "{job}");

    let deleted = delete(&server, &id).await;
    assert_eq!(deleted.status(), 204);
    expect_problem(server.get(&format!("/api/v1/scenarios/{id}")).await, 404).await;
    expect_problem(
        server
            .get(&format!("/api/v1/scenarios/{id}/versions/1"))
            .await,
        404,
    )
    .await;
    expect_problem(delete(&server, &id).await, 404).await;
    assert_eq!(scenario_count(&server).await, 0);

    let kept = server.job(&id_of(&job)).await;
    assert_eq!(kept["status"], "succeeded");
    assert_eq!(kept["scenario_id"], id.as_str());
    assert_eq!(kept["scenario_version"], 1);
    assert_eq!(
        kept["scenario"], v1["scenario"],
        "the job still shows the document it ran"
    );
    // The name is free again.
    create(&server, &json!({ "name": "Short-lived", "scenario": {} })).await;
}

#[tokio::test]
async fn the_openapi_document_describes_the_archive() {
    let server = TestServer::start().await;
    let doc = server.get_json("/api/v1/openapi.json").await;
    for path in [
        "/api/v1/scenarios",
        "/api/v1/scenarios/{id}",
        "/api/v1/scenarios/{id}/versions",
        "/api/v1/scenarios/{id}/versions/{version}",
        "/api/v1/scenarios/{id}/versions/{a}/diff/{b}",
        "/api/v1/scenarios/diff",
        "/api/v1/scenarios/{id}/export",
        "/api/v1/scenarios/import",
    ] {
        assert!(doc["paths"][path].is_object(), "{path} is documented");
    }
    for schema in ["ScenarioVersion", "ScenarioPage", "Diff", "ExportFile"] {
        assert!(
            doc["components"]["schemas"][schema].is_object(),
            "{schema} is documented"
        );
    }
}
