//! The scenario archive (issue 5): versions, runs from the archive, search, diff,
//! export/import, and every refusal as problem+json with nothing stored.

use std::collections::BTreeSet;

use serde_json::{Value, json};

use crate::fixtures::{error_fields, id_of, names};
use crate::harness::TestApp;

/// The fields of a scenario or version resource that say who made it, when and where
/// (its id): what differs between an exported scenario and its import.
const PROVENANCE: [&str; 9] = [
    "id",
    "author",
    "created_at",
    "updated_at",
    "original_author",
    "original_created_at",
    "owner",
    "grants",
    "my_access",
];

/// `resource` without the fields `keys`.
fn without(resource: &Value, keys: &[&str]) -> Value {
    let mut resource = resource.clone();
    if let Some(object) = resource.as_object_mut() {
        for key in keys {
            object.remove(*key);
        }
    }
    resource
}

/// A short scenario (0.2 simulated seconds) with a given leakage coefficient and PID kp.
fn document(leakage: f64, kp: f64) -> Value {
    json!({
        "duration_s": 0.2,
        "hydraulics": { "leakage_coefficient": leakage },
        "controller": { "pid": { "kp": kp } },
    })
}

#[tokio::test]
async fn create_and_two_updates_give_three_readable_runnable_versions() {
    let app = TestApp::spawn(&[]).await;
    // The author is whoever is authenticated: a header naming someone else is ignored.
    let first = app
        .send(reqwest::Method::POST, "/api/v1/scenarios", |r| {
            r.header("X-Csdlab-User", "ana").json(&json!({
                "name": "Leaky pump",
                "description": "worn pump, high leakage",
                "tags": ["pump", "leakage"],
                "scenario": document(4e-12, 2e-6),
            }))
        })
        .await;
    let location = first.header("location").to_string();
    let v1 = first.expect(201);
    let id = id_of(&v1);
    assert_eq!(location, format!("/api/v1/scenarios/{id}/versions/1"));
    assert_eq!(v1["version"], 1);
    assert_eq!(
        v1["author"], "tester",
        "the authenticated user is the author, not the X-Csdlab-User header"
    );
    // Defaults filled in: the tolerance; the step is left to it (issue 19).
    assert_eq!(
        v1["scenario"]["solver"]["tolerance_hz"], 0.01,
        "stored resolved: defaults filled in"
    );
    assert!(v1["scenario"]["solver"].get("step_s").is_none());

    // A body cannot name the author.
    let v2_body = json!({
        "name": "Leaky pump",
        "description": "worn pump, higher leakage",
        "tags": ["pump", "leakage"],
        "scenario": document(6e-12, 2e-6),
    });
    let mut with_author = v2_body.clone();
    with_author["author"] = json!("ben");
    let refused = app
        .archive()
        .put(&id, &with_author)
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&refused), ["author"], "{refused}");
    assert!(
        refused["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("unknown field"),
        "{refused}"
    );
    let v2 = app.archive().put(&id, &v2_body).await.expect(201);
    assert_eq!(
        (v2["version"].as_i64(), v2["author"].as_str()),
        (Some(2), Some("tester")),
        "the refused write made no version"
    );
    // Another user's version is theirs.
    let ada = app.user("ada", "admin").await;
    let v3_body = json!({
        "name": "Leaky pump, new PID",
        "tags": ["pump", "pid"],
        "scenario": document(6e-12, 3e-6),
    });
    let v3 = ada.archive().put(&id, &v3_body).await.expect(201);
    assert_eq!(v3["version"], 3);
    assert_eq!(v3["author"], "ada");
    assert_eq!(v3["changed"], true);

    // The same content again makes no version.
    let same = app.archive().put(&id, &v3_body).await.expect(200);
    assert_eq!(
        (same["version"].as_i64(), same["changed"].as_bool()),
        (Some(3), Some(false))
    );

    let history = app.archive().versions(&id).await.expect(200);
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

    let latest = app.archive().get(&id).await.expect(200);
    assert_eq!(latest["version"], 3);
    assert_eq!(latest["name"], "Leaky pump, new PID");

    let expected = [(1, 4e-12, 2e-6), (2, 6e-12, 2e-6), (3, 6e-12, 3e-6)];
    let mut jobs = Vec::new();
    for (number, leakage, kp) in expected {
        let version = app.archive().version(&id, number).await.expect(200);
        assert_eq!(version["version"], number);
        assert_eq!(version["latest_version"], 3);
        assert_eq!(
            version["scenario"]["hydraulics"]["leakage_coefficient"],
            leakage
        );
        assert_eq!(version["scenario"]["controller"]["pid"]["kp"], kp);
        let job = app
            .jobs()
            .submit(&json!({ "scenario_id": id, "version": number }))
            .await
            .expect(202);
        jobs.push((number, id_of(&job), version["scenario"].clone()));
    }
    // Without a version, a job runs the latest.
    let latest_job = app
        .jobs()
        .submit(&json!({ "scenario_id": id }))
        .await
        .expect(202);
    jobs.push((3, id_of(&latest_job), latest["scenario"].clone()));

    for (number, job_id, scenario) in jobs {
        let job = app.jobs().wait_finished(&job_id).await;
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
    let app = TestApp::spawn(&[]).await;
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
        let body = json!({
            "name": name, "description": description, "tags": tags, "scenario": document(2e-12, 2e-6),
        });
        app.archive().create(&body).await.expect(201);
    }

    // Newest first, three pages of at most 3.
    let all = names(&app.archive().list_all("", 3).await);
    let expected: Vec<String> = archive
        .iter()
        .rev()
        .map(|(name, ..)| name.to_string())
        .collect();
    assert_eq!(all, expected);

    // Name or description, ignoring case.
    let found = names(&app.archive().list_all("q=PUMP", 2).await);
    assert_eq!(
        found,
        ["Pump relief", "Cold start", "Leaky pump"].map(String::from)
    );
    let found: BTreeSet<String> = names(&app.archive().list_all("q=gain", 1).await)
        .into_iter()
        .collect();
    assert_eq!(
        found,
        BTreeSet::from(["Gain study 1".to_string(), "Gain study 2".to_string()])
    );
    // `%` is a character to find, not a wildcard.
    assert_eq!(
        names(&app.archive().list_all("q=%25", 2).await),
        ["100% load"]
    );

    // A tag, ignoring case; tag and text together.
    let tagged = names(&app.archive().list_all("tag=pump", 2).await);
    assert_eq!(
        tagged,
        ["Gain study 2", "Pump relief", "Leaky pump"].map(String::from)
    );
    assert_eq!(
        names(&app.archive().list_all("tag=pump&q=gain", 2).await),
        ["Gain study 2"]
    );
    assert!(names(&app.archive().list_all("tag=nothing", 2).await).is_empty());

    // A new version moves a scenario to the front.
    let leaky = app.archive().list("q=leaky").await.expect(200);
    let id = id_of(&leaky["items"][0]);
    app.archive()
        .put(
            &id,
            &json!({
                "name": "Leaky pump", "tags": ["pump"], "scenario": document(5e-12, 2e-6),
            }),
        )
        .await
        .expect(201);
    assert_eq!(
        names(&app.archive().list_all("tag=pump", 2).await)[0],
        "Leaky pump"
    );

    for bad in ["limit=0", "limit=101", "cursor=abc"] {
        let problem = app.archive().list(bad).await.expect_problem(422);
        assert_eq!(error_fields(&problem), [bad.split('=').next().unwrap()]);
    }
}

#[tokio::test]
async fn a_diff_names_exactly_the_changed_fields() {
    let app = TestApp::spawn(&[]).await;
    let v1 = app
        .archive()
        .create(&json!({ "name": "Diffed", "scenario": document(4e-12, 2e-6) }))
        .await
        .expect(201);
    let id = id_of(&v1);
    let mut changed = document(6e-12, 2e-6);
    changed["engine"] = json!({ "n2_rpm": [[0, 11000], [0.1, 11500]] });
    changed["controller"]["feedforward"] = json!("none");
    app.archive()
        .put(&id, &json!({ "name": "Diffed", "scenario": changed }))
        .await
        .expect(201);

    let diff = app.archive().diff(&id, 1, 2).await.expect(200);
    assert_eq!(
        diff,
        json!({ "changes": [
            { "path": "engine.n2_rpm", "a": [[0.0, 11000.0]], "b": [[0.0, 11000.0], [0.1, 11500.0]] },
            { "path": "hydraulics.leakage_coefficient", "a": 4e-12, "b": 6e-12 },
            { "path": "controller.feedforward", "a": "auto", "b": "none" },
        ]}),
        "only the changed leaves, in document order"
    );
    let reverse = app.archive().diff(&id, 2, 1).await.expect(200);
    assert_eq!(
        reverse["changes"][1],
        json!({ "path": "hydraulics.leakage_coefficient", "a": 6e-12, "b": 4e-12 })
    );
    let none = app.archive().diff(&id, 2, 2).await.expect(200);
    assert_eq!(none, json!({ "changes": [] }));
    app.archive().diff(&id, 1, 3).await.expect_problem(404);

    // The compare view's diff: the documents two jobs ran.
    let a = app
        .jobs()
        .submit(&json!({ "scenario_id": id, "version": 1 }))
        .await
        .expect(202);
    let b = app
        .jobs()
        .submit(&json!({ "scenario": document(4e-12, 3e-6) }))
        .await
        .expect(202);
    let jobs = app
        .archive()
        .diff_jobs(&id_of(&a), &id_of(&b))
        .await
        .expect(200);
    assert_eq!(
        jobs,
        json!({ "changes": [{ "path": "controller.pid.kp", "a": 2e-6, "b": 3e-6 }] })
    );
    let missing = app
        .get("/api/v1/scenarios/diff?a_job=x")
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&missing), ["a_job", "b_job"]);
    app.archive()
        .diff_jobs(&id_of(&a), "nope")
        .await
        .expect_problem(404);
}

#[tokio::test]
async fn export_then_import_into_a_fresh_database_reproduces_the_history() {
    let source = TestApp::spawn(&[]).await;
    let v1 = source
        .archive()
        .create(&json!({
            "name": "Travelling", "description": "v1", "tags": ["a"],
            "scenario": document(2e-12, 2e-6),
        }))
        .await
        .expect(201);
    let id = id_of(&v1);
    for (n, author) in [(2, "ben"), (3, "cy")] {
        let body = json!({
            "name": "Travelling", "description": format!("v{n}"), "tags": ["a", format!("t{n}")],
            "scenario": document(f64::from(n) * 1e-12, 2e-6),
        });
        let writer = source.user(author, "admin").await;
        let version = writer.archive().put(&id, &body).await.expect(201);
        assert_eq!(version["author"], author);
    }
    let response = source.archive().export(&id).await;
    let disposition = response.header("content-disposition").to_string();
    assert_eq!(
        disposition,
        "attachment; filename=\"Travelling.csdlab-scenario.json\""
    );
    let file = response.expect(200);
    assert_eq!(file["format"], "csdlab-scenario-export");
    assert_eq!(file["format_version"], 1);
    assert_eq!(file["versions"].as_array().unwrap().len(), 3);

    // The importer authors every imported version now; the file's authors and dates are
    // kept as the originals.
    let target = TestApp::spawn(&[]).await;
    let ida = target.user("ida", "editor").await;
    let imported = ida.archive().import(&file, None).await.expect(201);
    let new_id = id_of(&imported);
    assert_eq!(imported["version"], 3);
    assert_eq!(imported["owner"], "ida", "{imported}");

    let history = |page: Value| -> Vec<Value> {
        page["items"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| without(v, &PROVENANCE))
            .collect()
    };
    assert_eq!(
        history(source.archive().versions(&id).await.expect(200)),
        history(target.archive().versions(&new_id).await.expect(200)),
        "the same history: numbers, names, descriptions, tags"
    );
    for (n, author) in [(1, "tester"), (2, "ben"), (3, "cy")] {
        let a = source.archive().version(&id, n).await.expect(200);
        let b = target.archive().version(&new_id, n).await.expect(200);
        assert_eq!(
            without(&a, &PROVENANCE),
            without(&b, &PROVENANCE),
            "version {n} is the same after the round trip"
        );
        assert_eq!(a["author"], author);
        assert_eq!(b["author"], "ida", "the importing user authors version {n}");
        assert_eq!(b["original_author"], author, "version {n}: {b}");
        assert_eq!(
            b["original_created_at"], a["created_at"],
            "version {n}: {b}"
        );
        assert!(
            b["created_at"].as_str().unwrap() >= a["created_at"].as_str().unwrap(),
            "version {n} is stored at import time: {b}"
        );
    }
    let summary = |page: Value| without(&page["items"][0], &PROVENANCE);
    assert_eq!(
        summary(source.archive().list("").await.expect(200)),
        summary(target.archive().list("").await.expect(200)),
        "the listing agrees: name, tags, latest version"
    );
    // Exported again, the file holds the same history (its authors and dates are now
    // the import's).
    let export_again = target.archive().export(&new_id).await.expect(200);
    let content = |file: &Value| -> Value {
        let versions: Vec<Value> = file["versions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| {
                json!([
                    v["version"],
                    v["name"],
                    v["description"],
                    v["tags"],
                    v["scenario"]
                ])
            })
            .collect();
        let s = &file["scenario"];
        json!({ "scenario": [s["name"], s["description"], s["tags"]], "versions": versions })
    };
    assert_eq!(
        content(&export_again),
        content(&file),
        "the imported scenario exports the same history"
    );

    // A second import of the same file clashes by name unless renamed.
    let clash = target
        .archive()
        .import(&file, None)
        .await
        .expect_problem(409);
    assert!(
        clash["detail"].as_str().unwrap().contains("rename"),
        "{clash}"
    );
    let renamed = target
        .archive()
        .import(&file, Some("Travelling 2"))
        .await
        .expect(201);
    assert_eq!(renamed["name"], "Travelling 2");
    assert_eq!(target.archive().list_all("", 100).await.len(), 2);
}

#[tokio::test]
async fn bad_input_is_refused_as_problem_json_and_nothing_is_stored() {
    let app = TestApp::spawn(&[]).await;
    let v1 = app
        .archive()
        .create(&json!({ "name": "Only one", "scenario": document(2e-12, 2e-6) }))
        .await
        .expect(201);
    let id = id_of(&v1);

    // An invalid scenario document: every bad field, by its path in the scenario.
    let invalid = app
        .archive()
        .create(&json!({
            "name": "Broken",
            "scenario": { "duration_s": -1, "hydraulics": { "leakage_coefficient": -1e-12 } },
        }))
        .await
        .expect_problem(422);
    let fields = error_fields(&invalid);
    assert!(fields.contains(&"duration_s".to_string()), "{invalid}");
    assert!(
        fields.contains(&"hydraulics.leakage_coefficient".to_string()),
        "{invalid}"
    );
    let unknown = app
        .archive()
        .create(&json!({ "name": "Typo", "scenario": { "hydraulics": { "leakage": 1 } } }))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&unknown), ["hydraulics.leakage"]);
    let unknown_top = app
        .archive()
        .create(&json!({ "name": "Typo", "tag": ["x"], "scenario": {} }))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&unknown_top), ["tag"]);

    // Name, tags, description, scenario: all problems at once.
    let tags: Vec<String> = (0..21).map(|i| format!("t{i}")).collect();
    let metadata = app
        .archive()
        .create(&json!({ "name": "  ", "tags": tags, "description": "x".repeat(10_001) }))
        .await
        .expect_problem(422);
    assert_eq!(
        error_fields(&metadata),
        ["name", "description", "tags", "scenario"]
    );
    let long_tag = app
        .archive()
        .create(&json!({
            "name": "x".repeat(201), "tags": ["ok", "y".repeat(51), "OK"], "scenario": {},
        }))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&long_tag), ["name", "tags[1]", "tags[2]"]);
    app.post_raw("/api/v1/scenarios", "{\"name\": ")
        .await
        .expect_problem(400);

    // Names are unique ignoring case, on create and on rename.
    let clash = app
        .archive()
        .create(&json!({ "name": "ONLY ONE", "scenario": {} }))
        .await
        .expect_problem(409);
    assert!(
        clash["detail"]
            .as_str()
            .unwrap()
            .contains("already has a scenario named"),
        "{clash}"
    );
    let other = app
        .archive()
        .create(&json!({ "name": "Second", "scenario": {} }))
        .await
        .expect(201);
    let rename = app
        .archive()
        .put(
            &id_of(&other),
            &json!({ "name": "only one", "scenario": {} }),
        )
        .await
        .expect_problem(409);
    assert!(
        rename["detail"]
            .as_str()
            .unwrap()
            .contains("already has a scenario named"),
        "{rename}"
    );
    app.archive()
        .put(
            &id,
            &json!({ "name": "Only one", "scenario": { "duration_s": 0 } }),
        )
        .await
        .expect_problem(422);

    // Unknown scenarios and versions.
    app.archive().get("nope").await.expect_problem(404);
    app.archive().versions("nope").await.expect_problem(404);
    app.archive()
        .put("nope", &json!({ "name": "X", "scenario": {} }))
        .await
        .expect_problem(404);
    let missing = app.archive().version(&id, 2).await.expect_problem(404);
    assert!(
        missing["detail"].as_str().unwrap().contains("no version 2"),
        "{missing}"
    );
    app.archive().version(&id, "one").await.expect_problem(404);
    let no_version = app
        .jobs()
        .submit(&json!({ "scenario_id": id, "version": 2 }))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&no_version), ["version"]);
    let no_scenario = app
        .jobs()
        .submit(&json!({ "scenario_id": "nope" }))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&no_scenario), ["scenario_id"]);
    let both = app
        .jobs()
        .submit(&json!({ "scenario_id": id, "scenario": {} }))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&both), ["scenario_id"]);

    // An import file with one bad version stores nothing at all.
    let mut file = app.archive().export(&id).await.expect(200);
    let mut second = file["versions"][0].clone();
    second["version"] = json!(2);
    second["scenario"]["hydraulics"]["leakage_coefficient"] = json!(-1);
    file["versions"].as_array_mut().unwrap().push(second);
    let bad_file = app
        .archive()
        .import(&file, Some("Imported"))
        .await
        .expect_problem(422);
    assert_eq!(
        error_fields(&bad_file),
        ["versions[1].scenario.hydraulics.leakage_coefficient"]
    );
    file["format_version"] = json!(2);
    file["versions"][1]["version"] = json!(5);
    let bad_file = app
        .archive()
        .import(&file, Some("Imported"))
        .await
        .expect_problem(422);
    assert_eq!(
        error_fields(&bad_file),
        [
            "format_version",
            "versions[1].version",
            "versions[1].scenario.hydraulics.leakage_coefficient"
        ]
    );
    let clash = app
        .archive()
        .import(
            &json!({
                "format": "csdlab-scenario-export", "format_version": 1,
                "scenario": file["scenario"], "versions": [file["versions"][0]],
            }),
            None,
        )
        .await
        .expect_problem(409);
    assert!(
        clash["detail"].as_str().unwrap().contains("rename"),
        "{clash}"
    );

    assert_eq!(
        names(&app.archive().list_all("", 10).await),
        ["Second", "Only one"],
        "nothing else was stored"
    );
    let history = app.archive().versions(&id).await.expect(200);
    assert_eq!(history["items"].as_array().unwrap().len(), 1);
    let all_jobs = app.jobs().list("").await.expect(200);
    assert!(
        all_jobs["items"].as_array().unwrap().is_empty(),
        "no job was queued"
    );
}

#[tokio::test]
async fn deleting_a_scenario_keeps_the_jobs_that_ran_it() {
    let app = TestApp::spawn(&[]).await;
    let v1 = app
        .archive()
        .create(&json!({ "name": "Short-lived", "scenario": document(3e-12, 2e-6) }))
        .await
        .expect(201);
    let id = id_of(&v1);
    let job = app
        .jobs()
        .submit(&json!({ "scenario_id": id }))
        .await
        .expect(202);
    let job = app.jobs().wait_finished(&id_of(&job)).await;
    assert_eq!(job["status"], "succeeded", "{job}");

    let deleted = app.archive().delete(&id).await;
    assert_eq!(deleted.status(), 204);
    app.archive().get(&id).await.expect_problem(404);
    app.archive().version(&id, 1).await.expect_problem(404);
    app.archive().delete(&id).await.expect_problem(404);
    assert_eq!(app.archive().list_all("", 100).await.len(), 0);

    let kept = app.jobs().get(&id_of(&job)).await.expect(200);
    assert_eq!(kept["status"], "succeeded");
    assert_eq!(kept["scenario_id"], id.as_str());
    assert_eq!(kept["scenario_version"], 1);
    assert_eq!(
        kept["scenario"], v1["scenario"],
        "the job still shows the document it ran"
    );
    // The name is free again.
    app.archive()
        .create(&json!({ "name": "Short-lived", "scenario": {} }))
        .await
        .expect(201);
}

#[tokio::test]
async fn the_openapi_document_describes_the_archive() {
    let app = TestApp::spawn(&[]).await;
    let doc = app.get("/api/v1/openapi.json").await.expect(200);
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
