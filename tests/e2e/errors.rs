//! Every error class answers with its status and a problem+json body, never a 500.

use serde_json::json;

use crate::fixtures::{error_fields, id_of, long_scenario, short_scenario};
use crate::harness::TestApp;

#[tokio::test]
async fn bad_requests_get_400_413_422_and_404_as_problem_json() {
    let app = TestApp::spawn(&[]).await;

    let malformed = app
        .post_raw("/api/v1/jobs", r#"{"scenario": {"duration_s": 1"#)
        .await
        .expect_problem(400);
    assert!(
        malformed["detail"].as_str().unwrap().contains("JSON"),
        "{malformed}"
    );

    let invalid = json!({ "scenario": {
        "duration_s": -1,
        "hydraulics": { "leakage_coefficient": -1e-12 },
        "engine": { "n2_rpm": [[0, 11000], [1, 11000], [1, 12000]] },
    }});
    let problem = app.jobs().submit(&invalid).await.expect_problem(422);
    let fields = error_fields(&problem);
    assert!(fields.contains(&"duration_s".to_string()), "{problem}");
    assert!(
        fields.contains(&"hydraulics.leakage_coefficient".to_string()),
        "{problem}"
    );
    assert!(
        fields.iter().any(|f| f.starts_with("engine.n2_rpm")),
        "{problem}"
    );
    assert!(fields.len() >= 3, "every error is listed: {problem}");

    let unknown = json!({ "scenario": { "hydraulics": { "leakage_coefficent": 1e-12 } } });
    let problem = app.jobs().submit(&unknown).await.expect_problem(422);
    assert_eq!(error_fields(&problem), ["hydraulics.leakage_coefficent"]);
    assert!(
        problem["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("unknown field")
    );

    let unknown_top = json!({ "scenaro": {} });
    let problem = app.jobs().submit(&unknown_top).await.expect_problem(422);
    assert_eq!(error_fields(&problem), ["scenaro"]);

    let wrong_type = json!({ "scenario": { "duration_s": "ten" } });
    let problem = app.jobs().submit(&wrong_type).await.expect_problem(422);
    assert_eq!(error_fields(&problem), ["duration_s"]);

    let bad_analysis = json!({ "scenario": {}, "analysis": "steady" });
    let problem = app.jobs().submit(&bad_analysis).await.expect_problem(422);
    assert_eq!(error_fields(&problem), ["analysis"]);

    let no_scenario = app.jobs().submit(&json!({})).await.expect_problem(422);
    assert_eq!(error_fields(&no_scenario), ["scenario"]);

    // Over the 8 MiB body limit.
    let huge = json!({ "scenario": {}, "label": "x".repeat(9 << 20) });
    app.jobs().submit(&huge).await.expect_problem(413);

    let missing = "01a272a1-0000-7000-8000-000000000000";
    for path in ["", "/trace", "/trace.csv", "/events", "/characteristic"] {
        app.get(&format!("/api/v1/jobs/{missing}{path}"))
            .await
            .expect_problem(404);
    }
    app.jobs().cancel(missing).await.expect_problem(404);
    app.get("/api/v1/no-such-thing").await.expect_problem(404);

    let id = app.jobs().submit_scenario(short_scenario(0.1)).await;
    let problem = app
        .jobs()
        .trace(&id, "max_points=1&channels=nope")
        .await
        .expect_problem(422);
    let mut fields = error_fields(&problem);
    fields.sort();
    assert_eq!(fields, ["channels", "max_points"]);

    // A repeated query parameter is a 422 problem naming the query, on every route that
    // takes one.
    for path in [
        "/api/v1/jobs?status=queued&status=running",
        "/api/v1/scenarios?tag=a&tag=b",
        "/api/v1/scenarios/diff?a_job=x&a_job=y",
    ] {
        let problem = app.get(path).await.expect_problem(422);
        assert_eq!(error_fields(&problem), ["query"], "{path}: {problem}");
    }
    let problem = app
        .post_json("/api/v1/scenarios/import?rename=a&rename=b", &json!({}))
        .await
        .expect_problem(422);
    assert_eq!(error_fields(&problem), ["query"], "{problem}");
}

#[tokio::test]
async fn a_full_queue_answers_429_with_retry_after_and_unfinished_traces_409() {
    let app = TestApp::spawn(&["--workers", "1", "--queue-cap", "2"]).await;
    let running = app.jobs().submit_scenario(long_scenario()).await;
    app.jobs()
        .wait_until(&running, "running", |job| job["status"] == "running")
        .await;
    let queued = app.jobs().submit_scenario(short_scenario(0.1)).await;
    app.jobs().submit_scenario(short_scenario(0.1)).await;

    let refused = app
        .jobs()
        .submit(&json!({ "scenario": short_scenario(0.1) }))
        .await;
    let retry: u64 = refused.header("retry-after").parse().unwrap();
    assert!(retry >= 1);
    refused.expect_problem(429);

    for id in [&running, &queued] {
        let problem = app.jobs().trace(id, "").await.expect_problem(409);
        let detail = problem["detail"].as_str().unwrap();
        assert!(
            detail.contains("running") || detail.contains("queued"),
            "{detail}"
        );
    }
}

#[tokio::test]
async fn unstable_runs_time_caps_and_panics_fail_only_their_own_job() {
    let app = TestApp::spawn(&[
        "--workers",
        "1",
        "--job-time-cap-s",
        "0.5",
        "--fault-injection",
    ])
    .await;
    let unstable = id_of(
        &app.jobs()
            .submit(&json!({ "scenario": { "duration_s": 0.5, "hydraulics": { "bulk_modulus_pa": 1e14 } } }))
            .await
            .expect(202),
    );
    let capped = app.jobs().submit_scenario(long_scenario()).await;
    let panics = id_of(
        &app.jobs()
            .submit(&json!({ "scenario": short_scenario(0.1), "label": "panic" }))
            .await
            .expect(202),
    );
    let fine = app.jobs().submit_scenario(short_scenario(0.1)).await;

    let job = app.jobs().wait_finished(&unstable).await;
    assert_eq!(job["status"], "failed");
    assert!(
        job["error"]
            .as_str()
            .unwrap()
            .contains("numerically unstable"),
        "{job}"
    );
    // A failed run has a receipt: what it failed on, with no trace to hash.
    let receipt = &job["receipt"];
    assert_eq!(
        receipt["scenario_sha256"].as_str().map(str::len),
        Some(64),
        "{job}"
    );
    assert!(receipt["trace_sha256"].is_null(), "{job}");
    assert!(receipt["kernel"].is_string(), "{job}");

    let job = app.jobs().wait_finished(&capped).await;
    assert_eq!(job["status"], "failed");
    assert!(job["error"].as_str().unwrap().contains("time cap"), "{job}");

    let job = app.jobs().wait_finished(&panics).await;
    assert_eq!(job["status"], "failed");
    assert!(job["error"].as_str().unwrap().contains("panicked"), "{job}");

    assert_eq!(app.jobs().wait_finished(&fine).await["status"], "succeeded");

    let metrics = app.get("/metrics").await.text();
    assert!(
        !metrics.contains("status=\"500\""),
        "no request answered 500:\n{metrics}"
    );
}
