//! Health, readiness, metrics, OpenAPI, presets, channels and the page.

use crate::fixtures::CHANNEL_NAMES;
use crate::harness::TestApp;

#[tokio::test]
async fn operations_endpoints_answer() {
    let app = TestApp::spawn(&[]).await;
    assert_eq!(app.get("/healthz").await.status(), 200);
    assert_eq!(app.get("/readyz").await.status(), 200);

    let metrics = app.get("/metrics").await.text();
    for name in [
        "csdlab_queue_depth",
        "csdlab_jobs{status=\"succeeded\"}",
        "csdlab_job_run_seconds_count",
        "csdlab_http_requests_total{method=\"GET\",status=\"200\"}",
    ] {
        assert!(metrics.contains(name), "{name} missing from\n{metrics}");
    }

    let openapi = app.get("/api/v1/openapi.json").await.expect(200);
    assert!(openapi["openapi"].as_str().unwrap().starts_with("3."));
    for path in [
        "/api/v1/jobs",
        "/api/v1/jobs/{id}",
        "/api/v1/jobs/{id}/cancel",
        "/api/v1/jobs/{id}/events",
        "/api/v1/jobs/{id}/trace",
        "/api/v1/jobs/{id}/trace.csv",
        "/api/v1/jobs/{id}/characteristic",
        "/api/v1/presets",
        "/healthz",
        "/readyz",
        "/metrics",
    ] {
        assert!(
            openapi["paths"][path].is_object(),
            "{path} is not documented"
        );
    }
    assert!(openapi["components"]["schemas"]["JobResource"].is_object());

    let presets = app.get("/api/v1/presets").await.expect(200);
    let names: Vec<&str> = presets
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    for name in [
        "b737-mission",
        "test-stand",
        "load-steps",
        "characteristic-table1",
    ] {
        assert!(names.contains(&name), "{names:?}");
    }
    let b737 = &presets[0];
    assert!(b737["description"].is_string());
    assert_eq!(b737["scenario"]["duration_s"], 40.0);
    // Defaults filled in: the tolerance; the step is left to it (issue 19).
    assert_eq!(
        b737["scenario"]["solver"]["tolerance_hz"], 0.01,
        "complete, defaults filled in"
    );
    assert!(b737["scenario"]["solver"].get("step_s").is_none());

    // The harness always serves the workspace's static/, whose index.html is tracked.
    let page = app.get("/").await;
    assert_eq!(page.status(), 200);
    assert!(page.header("content-type").starts_with("text/html"));
}

#[tokio::test]
async fn the_channel_list_names_the_trace_columns_in_order_with_their_units() {
    let app = TestApp::spawn(&[]).await;
    let answer = app.get("/api/v1/channels").await;
    assert_eq!(answer.header("content-type"), "application/json");
    let channels = answer.expect(200);
    let channels = channels.as_array().expect("a list of channels");
    let names: Vec<&str> = channels
        .iter()
        .map(|c| c["name"].as_str().expect("a channel has a name"))
        .collect();
    assert_eq!(names, CHANNEL_NAMES, "the CSV header, in order");
    for channel in channels {
        let unit = channel["unit"].as_str();
        assert!(unit.is_some_and(|u| !u.is_empty()), "{channel}");
    }
}

/// Reads go to read-only connections: with another connection holding SQLite's write lock
/// (so that every write waits for it), readiness, a job list and a job still answer, and
/// the writer takes the next POST once the lock is let go.
#[tokio::test]
async fn reads_answer_while_the_write_lock_is_held() {
    use sqlx::Connection;

    if crate::harness::sqlite_only("about SQLite's one writer; PostgreSQL has no database lock") {
        return;
    }
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let id = app
        .jobs()
        .submit_scenario(serde_json::json!({ "duration_s": 0.01 }))
        .await;
    app.jobs().wait_finished(&id).await;

    let url = format!("sqlite://{}?mode=rw", app.db.file().display());
    let mut holder = sqlx::SqliteConnection::connect(&url).await.unwrap();
    sqlx::query("BEGIN IMMEDIATE")
        .execute(&mut holder)
        .await
        .unwrap();
    // A write that waits for the lock: the server's one writer is stuck in it.
    let submitter = crate::harness::Api::clone(&app);
    let post = tokio::spawn(async move {
        submitter
            .jobs()
            .submit(&serde_json::json!({ "scenario": { "duration_s": 0.01 } }))
            .await
            .status()
    });

    assert_eq!(app.get("/readyz").await.status(), 200);
    let list = app.get("/api/v1/jobs").await.expect(200);
    assert!(!list["items"].as_array().unwrap().is_empty(), "{list}");
    assert_eq!(app.jobs().get(&id).await.expect(200)["status"], "succeeded");
    assert!(
        !post.is_finished(),
        "the reads answered while the POST still waited for the writer"
    );

    sqlx::query("ROLLBACK").execute(&mut holder).await.unwrap();
    assert_eq!(
        post.await.unwrap(),
        202,
        "the writer goes on once the lock is free"
    );
}
