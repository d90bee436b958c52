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
