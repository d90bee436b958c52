//! Storage (issue 12, item 4): the `--max-db-bytes` quota and a full disk answer 507 and
//! fail a run "storage full" without breaking anything else, and it all works again once
//! jobs are deleted.

use std::path::Path;

use serde_json::json;

use crate::fixtures::{id_of, short_scenario};
use crate::harness::{TestDb, TestServer, sqlite_only};

/// 20,001 samples: about 1.45 MB stored.
fn twenty_seconds() -> serde_json::Value {
    json!({ "duration_s": 20 })
}

fn file_bytes(path: &Path) -> u64 {
    std::fs::metadata(path).map(|m| m.len()).unwrap_or(0)
}

#[tokio::test]
async fn over_the_quota_a_submission_gets_507_a_run_fails_storage_full_and_deletes_bring_it_back() {
    if sqlite_only("measures the SQLite file, which deletes shrink; PostgreSQL's files do not") {
        return;
    }
    // A database holding one succeeded job of 20,001 samples.
    let mut first = TestServer::start(&["--workers", "1"]).await;
    let kept = first.jobs().submit_scenario(twenty_seconds()).await;
    assert_eq!(
        first.jobs().wait_finished(&kept).await["status"],
        "succeeded"
    );
    let kept_csv = first.jobs().trace_csv(&kept, "").await;
    assert_eq!(kept_csv.status(), 200);
    let kept_csv = kept_csv.text();
    first.terminate().await;
    let holding = file_bytes(first.db.file());
    assert!(holding > 1_000_000, "one trace: {holding} bytes");

    // Room for a submission but not for its results: the run fails, and says why.
    let quota = (holding + 400_000).to_string();
    let mut second = TestServer::start_from(
        &first.db,
        &first,
        &["--workers", "1", "--max-db-bytes", &quota],
    )
    .await;
    let starved = second.jobs().submit_scenario(twenty_seconds()).await;
    let failed = second.jobs().wait_finished(&starved).await;
    assert_eq!(failed["status"], "failed", "{failed}");
    let error = failed["error"].as_str().unwrap();
    assert!(error.starts_with("storage full"), "{error}");
    assert!(error.contains("--max-db-bytes"), "{error}");
    second.jobs().trace(&starved, "").await.expect_problem(409);
    second.terminate().await;

    // Over the quota: submissions and archive writes are refused; reads, health and
    // deletes go on.
    let mut third = TestServer::start_from(
        &second.db,
        &first,
        &["--workers", "1", "--max-db-bytes", "300000"],
    )
    .await;
    let problem = third
        .jobs()
        .submit(&json!({ "scenario": short_scenario(0.1) }))
        .await
        .expect_problem(507);
    assert_eq!(problem["type"], "/problems/storage-full", "{problem}");
    assert_eq!(problem["title"], "Insufficient Storage");
    let detail = problem["detail"].as_str().unwrap();
    assert!(
        detail.contains("quota (--max-db-bytes) is 300000"),
        "{detail}"
    );
    assert!(detail.contains("delete jobs"), "{detail}");
    let archived = third
        .archive()
        .create(&json!({ "name": "Refused", "scenario": short_scenario(0.1) }))
        .await
        .expect_problem(507);
    assert_eq!(archived["type"], "/problems/storage-full");
    assert_eq!(third.get("/healthz").await.status(), 200);
    assert_eq!(third.get("/readyz").await.status(), 200);
    let read = third.jobs().trace_csv(&kept, "").await;
    assert_eq!(read.status(), 200);
    assert_eq!(read.text(), kept_csv);
    assert_eq!(third.jobs().get(&starved).await.status(), 200);

    // Space freed: deleting the jobs shrinks the file, and submissions are taken again.
    let before = file_bytes(third.db.file());
    assert_eq!(third.jobs().delete(&kept).await.status(), 204);
    assert_eq!(third.jobs().delete(&starved).await.status(), 204);
    let after = file_bytes(third.db.file());
    assert!(
        after < before / 2,
        "deletes shrink the file: {before} -> {after} bytes"
    );
    let again = third
        .jobs()
        .submit(&json!({ "scenario": short_scenario(0.1) }))
        .await
        .expect(202);
    let again = id_of(&again);
    assert_eq!(
        third.jobs().wait_finished(&again).await["status"],
        "succeeded"
    );
    let created = third
        .archive()
        .create(&json!({ "name": "Taken", "scenario": short_scenario(0.1) }))
        .await;
    assert_eq!(created.status(), 201, "{}", created.text());
    third.terminate().await;
}

/// Sets every job's `finished_at` to a date long past, in the stopped server's database:
/// the retention's cutoff is computed from it, so no clock has to move.
async fn finished_long_ago(db: &TestDb) {
    db.connect()
        .await
        .execute(
            "UPDATE jobs SET finished_at = '2000-01-01T00:00:00.000Z'",
            &[],
        )
        .await
        .unwrap();
}

#[tokio::test]
async fn retention_drops_old_unpinned_traces_keeps_their_metrics_and_answers_410() {
    let mut server = TestServer::start(&["--workers", "1"]).await;
    let dropped = server.jobs().submit_scenario(short_scenario(0.5)).await;
    let pinned = server.jobs().submit_scenario(short_scenario(0.5)).await;
    for id in [&dropped, &pinned] {
        assert_eq!(server.jobs().wait_finished(id).await["status"], "succeeded");
    }
    // Pinning follows the rule of deleting: the owner or an admin, not another editor.
    let other = server.user("other-editor", "editor").await;
    other
        .send(
            reqwest::Method::PUT,
            &format!("/api/v1/jobs/{pinned}/pin"),
            |r| r,
        )
        .await
        .expect_problem(403);
    let job = server
        .send(
            reqwest::Method::PUT,
            &format!("/api/v1/jobs/{pinned}/pin"),
            |r| r,
        )
        .await
        .expect(200);
    assert_eq!(
        (job["pinned"].clone(), job["trace_dropped"].clone()),
        (json!(true), json!(false))
    );
    // Unpin and pin again: DELETE takes it off.
    let job = server
        .send(
            reqwest::Method::DELETE,
            &format!("/api/v1/jobs/{dropped}/pin"),
            |r| r,
        )
        .await
        .expect(200);
    assert_eq!(job["pinned"], false);
    server
        .send(reqwest::Method::PUT, "/api/v1/jobs/no-such-job/pin", |r| r)
        .await
        .expect_problem(404);
    let metrics = server.jobs().get(&dropped).await.expect(200)["metrics"].clone();
    server.terminate().await;
    finished_long_ago(&server.db).await;

    // Without retention nothing is dropped, however old.
    server.restart().await;
    server.jobs().trace(&dropped, "").await.expect(200);
    server.terminate().await;

    let mut kept = TestServer::start_from(
        &server.db,
        &server,
        &["--workers", "1", "--trace-retention-days", "30"],
    )
    .await;
    // The retention's first pass runs at start; wait for it (a hang guard, not a speed
    // requirement).
    let guard = std::time::Instant::now();
    // The job resource, not the trace, is polled: a trace read while its blocks are
    // dropped ends early, as one read while its job is deleted does.
    while kept.jobs().get(&dropped).await.expect(200)["trace_dropped"] != true {
        assert!(
            guard.elapsed() < std::time::Duration::from_secs(30),
            "retention ran"
        );
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    let problem = kept.jobs().trace(&dropped, "").await.expect_problem(410);
    assert_eq!(problem["type"], "/problems/gone");
    let detail = problem["detail"].as_str().unwrap();
    assert!(
        detail.contains("dropped by the trace retention"),
        "{detail}"
    );
    kept.jobs()
        .trace_csv(&dropped, "")
        .await
        .expect_problem(410);
    let job = kept.jobs().get(&dropped).await.expect(200);
    assert_eq!(job["trace_dropped"], true);
    assert_eq!(job["status"], "succeeded");
    assert_eq!(job["metrics"], metrics, "the metrics stay");
    assert!(job["verdicts"].is_array());
    // Verify holds a re-run to the receipt's trace hash: the trace itself is gone.
    let verified = kept
        .post_json(&format!("/api/v1/jobs/{dropped}/verify"), &json!({}))
        .await
        .expect(200);
    assert_eq!(verified["identical"], true, "{verified}");
    assert_eq!(verified["trace"]["by"], "sha256", "{verified}");
    assert_eq!(
        verified["rerun"]["trace_sha256"],
        job["receipt"]["trace_sha256"]
    );
    // The pinned job keeps its trace.
    let job = kept.jobs().get(&pinned).await.expect(200);
    assert_eq!(
        (job["pinned"].clone(), job["trace_dropped"].clone()),
        (json!(true), json!(false))
    );
    kept.jobs().trace(&pinned, "").await.expect(200);
    // The job list says the same of both.
    let listed = kept.jobs().list_all("", 100).await;
    let flags = |id: &str| {
        let item = listed.iter().find(|j| j["id"] == id).expect("listed");
        (item["pinned"].clone(), item["trace_dropped"].clone())
    };
    assert_eq!(flags(&dropped), (json!(false), json!(true)));
    assert_eq!(flags(&pinned), (json!(true), json!(false)));
    kept.terminate().await;
}
