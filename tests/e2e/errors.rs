//! Every error class answers with its status and a problem+json body, never a 500.

use crate::harness::TestServer;
use serde_json::{Value, json};

use crate::{
    cancel, error_fields, expect_problem, id_of, long_scenario, short_scenario, submit_scenario,
};

async fn post_raw(server: &TestServer, body: impl Into<reqwest::Body>) -> reqwest::Response {
    server
        .client()
        .post(server.url("/api/v1/jobs"))
        .header("content-type", "application/json")
        .body(body)
        .send()
        .await
        .unwrap()
}

async fn post(server: &TestServer, body: &Value) -> reqwest::Response {
    post_raw(server, body.to_string()).await
}

#[tokio::test]
async fn bad_requests_get_400_413_422_and_404_as_problem_json() {
    let server = TestServer::start().await;

    let malformed = expect_problem(
        post_raw(&server, r#"{"scenario": {"duration_s": 1"#).await,
        400,
    )
    .await;
    assert!(
        malformed["detail"].as_str().unwrap().contains("JSON"),
        "{malformed}"
    );

    let invalid = json!({ "scenario": {
        "duration_s": -1,
        "hydraulics": { "leakage_coefficient": -1e-12 },
        "engine": { "n2_rpm": [[0, 11000], [1, 11000], [1, 12000]] },
    }});
    let problem = expect_problem(post(&server, &invalid).await, 422).await;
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
    let problem = expect_problem(post(&server, &unknown).await, 422).await;
    assert_eq!(error_fields(&problem), ["hydraulics.leakage_coefficent"]);
    assert!(
        problem["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("unknown field")
    );

    let unknown_top = json!({ "scenaro": {} });
    let problem = expect_problem(post(&server, &unknown_top).await, 422).await;
    assert_eq!(error_fields(&problem), ["scenaro"]);

    let wrong_type = json!({ "scenario": { "duration_s": "ten" } });
    let problem = expect_problem(post(&server, &wrong_type).await, 422).await;
    assert_eq!(error_fields(&problem), ["duration_s"]);

    let bad_analysis = json!({ "scenario": {}, "analysis": "steady" });
    let problem = expect_problem(post(&server, &bad_analysis).await, 422).await;
    assert_eq!(error_fields(&problem), ["analysis"]);

    let no_scenario = expect_problem(post(&server, &json!({})).await, 422).await;
    assert_eq!(error_fields(&no_scenario), ["scenario"]);

    let huge = json!({ "scenario": {}, "label": "x".repeat(1_200_000) });
    expect_problem(post(&server, &huge).await, 413).await;

    let missing = "01a272a1-0000-7000-8000-000000000000";
    for path in ["", "/trace", "/trace.csv", "/events", "/characteristic"] {
        let response = server.get(&format!("/api/v1/jobs/{missing}{path}")).await;
        expect_problem(response, 404).await;
    }
    expect_problem(cancel(&server, missing).await, 404).await;
    expect_problem(server.get("/api/v1/no-such-thing").await, 404).await;

    let id = submit_scenario(&server, short_scenario(0.1)).await;
    let response = server
        .get(&format!(
            "/api/v1/jobs/{id}/trace?max_points=1&channels=nope"
        ))
        .await;
    let problem = expect_problem(response, 422).await;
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
        let problem = expect_problem(server.get(path).await, 422).await;
        assert_eq!(error_fields(&problem), ["query"], "{path}: {problem}");
    }
    let import = server
        .client()
        .post(server.url("/api/v1/scenarios/import?rename=a&rename=b"))
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    let problem = expect_problem(import, 422).await;
    assert_eq!(error_fields(&problem), ["query"], "{problem}");
}

#[tokio::test]
async fn a_full_queue_answers_429_with_retry_after_and_unfinished_traces_409() {
    let server = TestServer::start_with(&["--workers", "1", "--queue-cap", "2"]).await;
    let running = submit_scenario(&server, long_scenario()).await;
    server
        .wait_until(&running, "running", |job| job["status"] == "running")
        .await;
    let queued = submit_scenario(&server, short_scenario(0.1)).await;
    submit_scenario(&server, short_scenario(0.1)).await;

    let refused = post(&server, &json!({ "scenario": short_scenario(0.1) })).await;
    assert!(refused.headers().contains_key("retry-after"));
    let retry: u64 = refused.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!(retry >= 1);
    expect_problem(refused, 429).await;

    for id in [&running, &queued] {
        let response = server.get(&format!("/api/v1/jobs/{id}/trace")).await;
        let problem = expect_problem(response, 409).await;
        let detail = problem["detail"].as_str().unwrap();
        assert!(
            detail.contains("running") || detail.contains("queued"),
            "{detail}"
        );
    }
}

#[tokio::test]
async fn unstable_runs_time_caps_and_panics_fail_only_their_own_job() {
    let server = TestServer::start_with(&[
        "--workers",
        "1",
        "--job-time-cap-s",
        "0.5",
        "--fault-injection",
    ])
    .await;
    let unstable = id_of(
        &server
            .submit(&json!({ "scenario": { "duration_s": 0.5, "hydraulics": { "bulk_modulus_pa": 1e14 } } }))
            .await,
    );
    let capped = submit_scenario(&server, long_scenario()).await;
    let panics = id_of(
        &server
            .submit(&json!({ "scenario": short_scenario(0.1), "label": "panic" }))
            .await,
    );
    let fine = submit_scenario(&server, short_scenario(0.1)).await;

    let job = server.wait_finished(&unstable).await;
    assert_eq!(job["status"], "failed");
    assert!(
        job["error"]
            .as_str()
            .unwrap()
            .contains("numerically unstable"),
        "{job}"
    );

    let job = server.wait_finished(&capped).await;
    assert_eq!(job["status"], "failed");
    assert!(job["error"].as_str().unwrap().contains("time cap"), "{job}");

    let job = server.wait_finished(&panics).await;
    assert_eq!(job["status"], "failed");
    assert!(job["error"].as_str().unwrap().contains("panicked"), "{job}");

    assert_eq!(server.wait_finished(&fine).await["status"], "succeeded");

    let metrics = server.get("/metrics").await.text().await.unwrap();
    assert!(
        !metrics.contains("status=\"500\""),
        "no request answered 500:\n{metrics}"
    );
}
