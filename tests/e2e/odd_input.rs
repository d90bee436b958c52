//! Odd input (issue 12, item 7): duplicate JSON keys, invisible and direction-changing
//! characters in text people read, names that differ only by Unicode form, case or
//! look-alike letters, runs that turn non-finite, symlinks in the static root.

use serde_json::json;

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
