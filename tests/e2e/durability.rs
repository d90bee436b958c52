//! Accepted jobs survive `kill -9`, run exactly once to a result, and run in parallel.

use std::collections::HashSet;

use serde_json::json;

use crate::fixtures::{id_of, short_scenario};
use crate::harness::TestServer;

/// Simulated seconds per job: long enough that a run reports progress (every 250 ms)
/// before it ends, even on a machine a few times faster than this one.
const DURATION_S: i64 = 100;
/// Samples of its trace at the default output interval of 1 ms, both ends included.
const SAMPLES: i64 = DURATION_S * 1000 + 1;

#[tokio::test]
async fn kill_9_mid_run_loses_no_job_and_gives_none_two_results() {
    let mut server = TestServer::start(&["--workers", "2"]).await;
    let mut ids = Vec::new();
    for n in 0..20 {
        let job = json!({ "scenario": { "duration_s": DURATION_S }, "label": format!("job {n}") });
        ids.push(id_of(&server.jobs().submit(&job).await.expect(202)));
    }
    // Kill once some jobs are done and a run is well under way but far from done.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(240);
    loop {
        let jobs = server.jobs().list_all("", 100).await;
        let succeeded = jobs.iter().filter(|j| j["status"] == "succeeded").count();
        let midway = jobs.iter().any(|j| {
            j["status"] == "running" && (0.01..0.9).contains(&j["progress"].as_f64().unwrap())
        });
        if succeeded >= 1 && midway {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no run to interrupt: {jobs:?}"
        );
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    server.kill();

    server.restart().await;
    for id in &ids {
        let job = server.jobs().wait_finished(id).await;
        assert_eq!(job["status"], "succeeded", "{job}");
    }
    let jobs = server.jobs().list_all("", 100).await;
    assert_eq!(jobs.len(), 20, "no job lost, none added");
    let attempts: i64 = jobs.iter().map(|j| j["attempts"].as_i64().unwrap()).sum();
    assert!(
        attempts > 20,
        "the interrupted runs ran again from the start"
    );

    // Every job has exactly one stored trace: its blocks numbered 0, 1, ... without a gap
    // or a repeat, holding every sample once (whatever the block size).
    let mut db = server.db.connect().await;
    let rows: Vec<(String, i64, i64, i64, i64, i64)> = db
        .fetch_all(
            "SELECT job_id, count(*), count(DISTINCT block), min(block), max(block), \
             CAST(sum(samples) AS BIGINT) FROM trace_blocks GROUP BY job_id",
            &[],
        )
        .await
        .unwrap();
    let traced: HashSet<&str> = rows.iter().map(|(id, ..)| id.as_str()).collect();
    assert_eq!(
        traced,
        ids.iter().map(String::as_str).collect::<HashSet<_>>()
    );
    for (id, blocks, distinct, first, last, samples) in &rows {
        assert_eq!(blocks, distinct, "job {id}: a block stored twice");
        assert_eq!(
            (*first, *last),
            (0, blocks - 1),
            "job {id}: blocks 0..{blocks}"
        );
        assert_eq!(*samples, SAMPLES, "job {id}: every sample once");
        let trace = server.jobs().trace(id, "channels=time_s").await.expect(200);
        assert_eq!(trace["points"], SAMPLES, "job {id}: the served trace");
    }
    let (results,): (i64,) = db
        .fetch_one(
            "SELECT count(*) FROM jobs WHERE status = 'succeeded' AND metrics IS NOT NULL",
            &[],
        )
        .await
        .unwrap();
    assert_eq!(results, 20);
}

#[tokio::test]
async fn fifty_concurrent_submissions_all_complete_with_runs_in_parallel() {
    let server = TestServer::start(&["--workers", "2"]).await;
    let submissions = (0..50).map(|n| {
        let server = &server;
        async move {
            server
                .jobs()
                .submit(&json!({ "scenario": short_scenario(2.0), "label": format!("burst {n}") }))
                .await
                .expect(202)
        }
    });
    let accepted = futures_util::future::join_all(submissions).await;
    let ids: HashSet<String> = accepted.iter().map(id_of).collect();
    assert_eq!(ids.len(), 50);
    let mut runs = Vec::new();
    for id in &ids {
        let job = server.jobs().wait_finished(id).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(job["attempts"], 1);
        runs.push((
            job["started_at"].as_str().unwrap().to_string(),
            job["finished_at"].as_str().unwrap().to_string(),
        ));
    }
    // RFC 3339 UTC timestamps of one format order as strings.
    runs.sort();
    let overlapping = runs.windows(2).any(|pair| pair[1].0 < pair[0].1);
    assert!(
        overlapping,
        "two workers ran jobs at the same time: {runs:?}"
    );
}
