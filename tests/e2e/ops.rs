//! Health, readiness, metrics, OpenAPI, presets and the page.

use crate::harness::TestServer;

#[tokio::test]
async fn operations_endpoints_answer() {
    let server = TestServer::start().await;
    assert_eq!(server.get("/healthz").await.status(), 200);
    assert_eq!(server.get("/readyz").await.status(), 200);

    let metrics = server.get("/metrics").await.text().await.unwrap();
    for name in [
        "csdlab_queue_depth",
        "csdlab_jobs{status=\"succeeded\"}",
        "csdlab_job_run_seconds_count",
        "csdlab_http_requests_total{method=\"GET\",status=\"200\"}",
    ] {
        assert!(metrics.contains(name), "{name} missing from\n{metrics}");
    }

    let openapi = server.get_json("/api/v1/openapi.json").await;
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

    let presets = server.get_json("/api/v1/presets").await;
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
    assert_eq!(
        b737["scenario"]["solver"]["step_s"], 1e-5,
        "complete, defaults filled in"
    );

    // The harness always serves the workspace's static/, whose index.html is tracked.
    let page = server.get("/").await;
    assert_eq!(page.status(), 200);
    assert!(
        page.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
}
