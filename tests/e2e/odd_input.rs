//! Odd input (issue 12, item 7): duplicate JSON keys, invisible and direction-changing
//! characters in text people read, names that differ only by Unicode form, case or
//! look-alike letters, runs that turn non-finite, symlinks in the static root.

use serde_json::{Value, json};

use crate::fixtures::{error_fields, id_of};
use crate::harness::{TestApp, csdlab};

#[tokio::test]
async fn a_duplicate_json_key_at_any_depth_is_400_naming_its_path() {
    let app = TestApp::spawn(&[]).await;
    let body = r#"{"scenario": {"controller": {"pid": {"kp": 1, "kp": 1e308}}}}"#;
    let problem = app.post_raw("/api/v1/jobs", body).await.expect_problem(400);
    let detail = problem["detail"].as_str().unwrap();
    assert!(
        detail.contains(r#"duplicate key "kp" at scenario.controller.pid.kp"#),
        "{problem}"
    );
    let top = r#"{"name": "a", "name": "b", "scenario": {}}"#;
    let problem = app
        .post_raw("/api/v1/scenarios", top)
        .await
        .expect_problem(400);
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains(r#"duplicate key "name" at name"#),
        "{problem}"
    );
    // The same key in two list items is not a duplicate.
    let siblings = r#"{"scenario": {"duration_s": 0.1,
        "engine": {"n2_rpm": [[0, 11000], [1, 11000]]}}, "label": "ok"}"#;
    app.post_raw("/api/v1/jobs", siblings).await.expect(202);
}

#[test]
fn csdlab_run_refuses_a_scenario_file_with_a_duplicate_key() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"{"duration_s": 0.1, "hydraulics": {"leakage_coefficient": 1e-12,
        "leakage_coefficient": 2e-12}}"#;
    std::fs::write(dir.path().join("scenario.json"), text).unwrap();
    let output = csdlab(["run", "scenario.json"], dir.path());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(r#"duplicate key "leakage_coefficient" at hydraulics.leakage_coefficient"#),
        "{stderr}"
    );
    assert!(output.stdout.is_empty());
}

#[tokio::test]
async fn invisible_and_direction_changing_characters_are_422_naming_the_field() {
    let app = TestApp::spawn(&[]).await;
    let scenario = json!({ "duration_s": 0.1 });
    for (text, code) in [
        ("run\u{7}", "U+0007"),
        ("run\u{9B}", "U+009B"),
        ("txt\u{202E}exe", "U+202E"),
        ("a\u{2067}b", "U+2067"),
        ("a\u{200F}b", "U+200F"),
        ("a\u{200B}b", "U+200B"),
        ("\u{FEFF}ab", "U+FEFF"),
    ] {
        let label = app
            .jobs()
            .submit(&json!({ "scenario": scenario, "label": text }))
            .await
            .expect_problem(422);
        assert_field_names(&label, "label", code);
        let archived = app
            .archive()
            .create(&json!({
                "name": text,
                "description": format!("line\n\t{text}"),
                "tags": ["ok", text],
                "scenario": scenario,
            }))
            .await
            .expect_problem(422);
        for field in ["name", "description", "tags[1]"] {
            assert_field_names(&archived, field, code);
        }
        let token = app
            .post_json("/api/v1/tokens", &json!({ "name": text }))
            .await
            .expect_problem(422);
        assert_field_names(&token, "name", code);
    }
    // Line breaks and tabs are a description's own; any script is a name's.
    app.archive()
        .create(&json!({
            "name": "Zürich – Κέρκυρα – 東京",
            "description": "first\r\n\tsecond\nthird",
            "scenario": scenario,
        }))
        .await
        .expect(201);
}

/// `problem` lists `field` with a message naming the character `code`.
fn assert_field_names(problem: &Value, field: &str, code: &str) {
    let named = problem["errors"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e["field"] == field && e["message"].as_str().unwrap().contains(code));
    assert!(named, "{field} {code}: {problem}");
}

#[tokio::test]
async fn names_clash_after_nfkc_and_case_folding_and_look_alikes_are_refused() {
    let app = TestApp::spawn(&[]).await;
    let create = |name: &str| json!({ "name": name, "scenario": { "duration_s": 0.1 } });
    let first = app.archive().create(&create("ÄBC")).await.expect(201);
    for clash in ["äbc", "A\u{308}BC", "Ä\u{FF22}\u{FF23}"] {
        let problem = app
            .archive()
            .create(&create(clash))
            .await
            .expect_problem(409);
        assert!(
            problem["detail"].as_str().unwrap().contains(&id_of(&first)),
            "{clash}: {problem}"
        );
    }
    // A look-alike of a whole name (Cyrillic роса for Latin poca) clashes by its skeleton.
    let leaky = app.archive().create(&create("Poca test")).await.expect(201);
    let look_alike = app
        .archive()
        .create(&create("\u{440}\u{43E}\u{441}\u{430} test"))
        .await
        .expect_problem(409);
    assert!(
        look_alike["detail"]
            .as_str()
            .unwrap()
            .contains(&id_of(&leaky)),
        "{look_alike}"
    );
    // A word that mixes scripts is refused outright, clash or not.
    let mixed = app
        .archive()
        .create(&create("Pump w\u{435}ar"))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&mixed), ["name"], "{mixed}");
    // A rename onto another's key clashes; to its own key in another case does not.
    let other = app.archive().create(&create("Other")).await.expect(201);
    app.archive()
        .put(&id_of(&other), &create("Straße"))
        .await
        .expect(201);
    app.archive()
        .create(&create("STRASSE"))
        .await
        .expect_problem(409);
    app.archive()
        .put(&id_of(&first), &create("äbc"))
        .await
        .expect(201);
}

#[tokio::test]
async fn a_run_that_turns_non_finite_fails_as_unstable_naming_time_and_quantity() {
    let app = TestApp::spawn(&[]).await;
    let id = app
        .jobs()
        .submit_scenario(json!({ "duration_s": 0.5, "controller": { "pid": { "kp": 1e308 } } }))
        .await;
    let job = app.jobs().wait_finished(&id).await;
    assert_eq!(job["status"], "failed", "{job}");
    let error = job["error"].as_str().unwrap();
    assert!(
        error.starts_with("numerically unstable at t = 0.001000 s: pid_output_mm became inf"),
        "{job}"
    );
    // Nothing of it was stored: no trace with a null or an inf in it.
    app.jobs().trace(&id, "").await.expect_problem(409);
}

#[tokio::test]
async fn a_symlink_out_of_the_static_root_is_not_served() {
    let outside = tempfile::tempdir().unwrap();
    std::fs::write(outside.path().join("secret.txt"), "outside the root").unwrap();
    std::fs::create_dir(outside.path().join("dir")).unwrap();
    std::fs::write(outside.path().join("dir/index.html"), "outside too").unwrap();
    let root = tempfile::tempdir().unwrap();
    std::fs::write(root.path().join("index.html"), "<p>page</p>").unwrap();
    std::fs::write(root.path().join("inside.txt"), "inside").unwrap();
    std::fs::create_dir(root.path().join("sub")).unwrap();
    let link = |target: &std::path::Path, name: &str| {
        std::os::unix::fs::symlink(target, root.path().join(name)).unwrap();
    };
    link(&outside.path().join("secret.txt"), "secret.txt");
    link(&outside.path().join("dir"), "dir");
    link(&outside.path().join("secret.txt"), "sub/index.html");
    link(&root.path().join("inside.txt"), "alias.txt");
    let app = TestApp::spawn(&["--static-dir", root.path().to_str().unwrap()]).await;

    let page = app.get("/").await;
    assert_eq!(
        (page.status(), page.text()),
        (200, "<p>page</p>".to_string())
    );
    // A link that stays inside the root is served.
    let alias = app.get("/alias.txt").await;
    assert_eq!((alias.status(), alias.text()), (200, "inside".to_string()));
    for path in [
        "/secret.txt",
        "/%73ecret.txt",
        "/dir/index.html",
        "/dir/",
        "/sub/",
        "/sub/index.html",
    ] {
        let answer = app.get(path).await;
        assert_eq!(answer.status(), 404, "{path}: {}", answer.text());
        assert!(!answer.text().contains("outside"), "{path}");
    }
}
