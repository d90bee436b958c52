//! Cancel and graceful shutdown.

use crate::harness::TestServer;

use crate::{cancel, delete_job, expect_problem, long_scenario, short_scenario, submit_scenario};

#[tokio::test]
async fn cancelling_a_running_job_stops_it_and_frees_its_worker() {
    let server = TestServer::start_with(&["--workers", "1"]).await;
    let long = submit_scenario(&server, long_scenario()).await;
    server
        .wait_until(&long, "running with progress", |job| {
            job["status"] == "running" && job["progress"].as_f64().unwrap() > 0.0
        })
        .await;
    let response = cancel(&server, &long).await;
    assert_eq!(response.status(), 200);
    let cancelled: serde_json::Value = response.json().await.unwrap();
    assert_eq!(cancelled["status"], "cancelled");

    // The only worker is free again: the cancelled run really stopped.
    let next = submit_scenario(&server, short_scenario(0.1)).await;
    assert_eq!(server.wait_finished(&next).await["status"], "succeeded");

    let later = server.job(&long).await;
    assert_eq!(later["status"], "cancelled");
    assert_eq!(
        later["progress"], cancelled["progress"],
        "no progress after the cancel"
    );
    assert!(later["metrics"].is_null());

    assert_eq!(
        cancel(&server, &long).await.status(),
        200,
        "cancelling twice is harmless"
    );
    expect_problem(cancel(&server, &next).await, 409).await;
}

#[tokio::test]
async fn sigterm_returns_the_running_job_to_the_queue_and_it_runs_again() {
    let mut server = TestServer::start_with(&["--workers", "1"]).await;
    let id = submit_scenario(&server, long_scenario()).await;
    server
        .wait_until(&id, "running", |job| job["status"] == "running")
        .await;
    let status = server.terminate().await;
    assert!(status.success(), "a graceful shutdown exits 0: {status}");
    assert!(
        server.logs().contains("back in the queue"),
        "{}",
        server.logs()
    );

    server.restart().await;
    let job = server
        .wait_until(&id, "running its second attempt", |job| {
            job["status"] == "running" && job["attempts"] == 2
        })
        .await;
    assert!(job["error"].is_null());
}

#[tokio::test]
async fn deleting_a_running_job_stops_it_and_ends_its_event_stream() {
    let server = TestServer::start_with(&["--workers", "1"]).await;
    let long = submit_scenario(&server, long_scenario()).await;
    server
        .wait_until(&long, "running", |job| job["status"] == "running")
        .await;
    let stream = crate::jobs::open_events(&server, &long).await;
    let deleted = delete_job(&server, &long).await;
    let events = tokio::time::timeout(
        std::time::Duration::from_secs(60),
        crate::jobs::collect_events(stream),
    )
    .await
    .expect("the event stream of a deleted job ends");
    assert_eq!(deleted.status(), 204);
    assert!(
        events
            .iter()
            .all(|(kind, _)| kind == "status" || kind == "progress")
    );

    let next = submit_scenario(&server, short_scenario(0.1)).await;
    assert_eq!(server.wait_finished(&next).await["status"], "succeeded");
}
