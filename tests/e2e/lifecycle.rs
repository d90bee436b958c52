//! Cancel and graceful shutdown.

use crate::fixtures::{long_scenario, short_scenario};
use crate::harness::TestServer;

#[tokio::test]
async fn cancelling_a_running_job_stops_it_and_frees_its_worker() {
    let server = TestServer::start(&["--workers", "1"]).await;
    let long = server.jobs().submit_scenario(long_scenario()).await;
    server
        .jobs()
        .wait_until(&long, "running with progress", |job| {
            job["status"] == "running" && job["progress"].as_f64().unwrap() > 0.0
        })
        .await;
    let cancelled = server.jobs().cancel(&long).await.expect(200);
    assert_eq!(cancelled["status"], "cancelled");

    // The only worker is free again: the cancelled run really stopped.
    let next = server.jobs().submit_scenario(short_scenario(0.1)).await;
    assert_eq!(
        server.jobs().wait_finished(&next).await["status"],
        "succeeded"
    );

    let later = server.jobs().get(&long).await.expect(200);
    assert_eq!(later["status"], "cancelled");
    assert_eq!(
        later["progress"], cancelled["progress"],
        "no progress after the cancel"
    );
    assert!(later["metrics"].is_null());

    assert_eq!(
        server.jobs().cancel(&long).await.status(),
        200,
        "cancelling twice is harmless"
    );
    server.jobs().cancel(&next).await.expect_problem(409);
}

#[tokio::test]
async fn sigterm_returns_the_running_job_to_the_queue_and_it_runs_again() {
    let mut server = TestServer::start(&["--workers", "1"]).await;
    let id = server.jobs().submit_scenario(long_scenario()).await;
    server
        .jobs()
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
        .jobs()
        .wait_until(&id, "running its second attempt", |job| {
            job["status"] == "running" && job["attempts"] == 2
        })
        .await;
    assert!(job["error"].is_null());
}

#[tokio::test]
async fn deleting_a_running_job_stops_it_and_ends_its_event_stream() {
    let server = TestServer::start(&["--workers", "1"]).await;
    let long = server.jobs().submit_scenario(long_scenario()).await;
    server
        .jobs()
        .wait_until(&long, "running", |job| job["status"] == "running")
        .await;
    let stream = server.jobs().events(&long).await;
    let deleted = server.jobs().delete(&long).await;
    let events = tokio::time::timeout(std::time::Duration::from_secs(60), stream.collect())
        .await
        .expect("the event stream of a deleted job ends");
    assert_eq!(deleted.status(), 204);
    assert!(
        events
            .iter()
            .all(|(kind, _)| kind == "status" || kind == "progress")
    );

    let next = server.jobs().submit_scenario(short_scenario(0.1)).await;
    assert_eq!(
        server.jobs().wait_finished(&next).await["status"],
        "succeeded"
    );
}
