//! The tools that keep data: every export imports into a server with the same settings,
//! and `csdlab backup` copies a running server's database.

use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use sqlx::Connection;

use crate::fixtures::{id_of, short_scenario};
use crate::harness::{TestApp, TestDb, TestServer, csdlab, sqlite_only};

/// Versions in the long history: more than any body under the 8 MiB API limit holds.
const LONG_HISTORY: usize = 2_000;

/// An export file, as a server writes it, of a scenario with `versions` versions (each a
/// different leakage coefficient, all with a 320-point N2 profile).
fn export_file(name: &str, versions: usize) -> Value {
    let n2_rpm: Vec<[f64; 2]> = (0..320)
        .map(|i| [f64::from(i) * 0.00625, 11000.0 + f64::from(i % 4) * 250.0])
        .collect();
    let versions: Vec<Value> = (1..=versions)
        .map(|v| {
            json!({
                "version": v,
                "created_at": format!("2025-01-{:02}T12:00:{:02}.000Z", 1 + v % 28, v % 60),
                "author": format!("author-{}", v % 7),
                "name": name,
                "description": format!("step {v} of a long tuning session"),
                "tags": ["tuning", format!("batch-{}", v / 100)],
                "scenario": {
                    "duration_s": 2,
                    "engine": { "n2_rpm": n2_rpm },
                    "hydraulics": { "leakage_coefficient": 1e-12 * (1.0 + v as f64 / 1000.0) },
                },
            })
        })
        .collect();
    json!({
        "format": "csdlab-scenario-export",
        "format_version": 1,
        "scenario": {
            "name": name,
            "description": "",
            "tags": ["tuning"],
            "author": "author-0",
            "created_at": "2025-01-01T12:00:00.000Z",
        },
        "versions": versions,
    })
}

/// What a history keeps from the file: each version's number, original author and date,
/// metadata and document.
fn history(export: &Value) -> Vec<Value> {
    export["versions"]
        .as_array()
        .expect("an export has versions")
        .to_vec()
}

#[tokio::test]
async fn a_two_thousand_version_history_imports_exports_and_imports_again() {
    let source = TestApp::spawn(&[]).await;
    let file = export_file("long history", LONG_HISTORY);
    let file_bytes = file.to_string().len();
    assert!(
        file_bytes > 8 << 20,
        "over the API's 8 MiB: {file_bytes} bytes"
    );

    let started = Instant::now();
    let imported = source.archive().import(&file, None).await.expect(201);
    let import_s = started.elapsed().as_secs_f64();
    assert_eq!(imported["version"], LONG_HISTORY as i64);
    let id = id_of(&imported);
    let export = source.archive().export(&id).await;
    let export_bytes = export.text().len();
    let export = export.expect(200);
    eprintln!(
        "{LONG_HISTORY} versions: file {file_bytes} bytes imported in {import_s:.2} s; \
         its export {export_bytes} bytes"
    );
    assert_eq!(history(&export).len(), LONG_HISTORY);
    for (sent, kept) in history(&file).iter().zip(history(&export)) {
        for field in [
            "version",
            "created_at",
            "author",
            "name",
            "description",
            "tags",
        ] {
            assert_eq!(
                sent[field], kept[field],
                "{field} of version {}",
                sent["version"]
            );
        }
        assert_eq!(
            kept["scenario"]["hydraulics"]["leakage_coefficient"],
            sent["scenario"]["hydraulics"]["leakage_coefficient"]
        );
    }

    // The export, bigger than the file (its documents are resolved), imports into a fresh
    // server with the same settings, to the same history.
    assert!(export_bytes > file_bytes);
    let target = TestApp::spawn(&[]).await;
    let again = target.archive().import(&export, None).await.expect(201);
    let exported_again = target.archive().export(&id_of(&again)).await.expect(200);
    assert_eq!(history(&exported_again), history(&export));
    let listed = target.archive().versions(&id_of(&again)).await.expect(200);
    assert_eq!(listed["items"].as_array().unwrap().len(), LONG_HISTORY);
}

#[tokio::test]
async fn the_import_limit_is_its_own_and_every_other_body_keeps_8_mib() {
    let fits = export_file("fits", LONG_HISTORY);
    let limit_bytes = fits.to_string().len() + 1000;
    let limit = limit_bytes.to_string();
    let app = TestApp::spawn(&["--import-limit-bytes", &limit]).await;
    app.archive().import(&fits, None).await.expect(201);
    // Far over the limit: refused by its Content-Length, and the client, still sending
    // the rest, reads the 413 (the server reads and drops it as it closes).
    let over = export_file("over", 2 * LONG_HISTORY);
    let problem = app.archive().import(&over, None).await.expect_problem(413);
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains(&format!("{limit} bytes")),
        "the import's own limit: {problem}"
    );
    // A scenario body of 9 MiB is refused at 8 MiB, whatever the import limit.
    let description = "x".repeat(9 << 20);
    let body = json!({ "name": "big", "description": description });
    let problem = app.archive().create(&body).await.expect_problem(413);
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains(&format!("{} bytes", 8 << 20)),
        "{problem}"
    );
}

/// The ids of the jobs that have succeeded on `server`.
async fn succeeded(server: &TestServer) -> HashSet<String> {
    let jobs = server.jobs().list_all("status=succeeded", 500).await;
    jobs.iter().map(id_of).collect()
}

#[tokio::test]
async fn a_backup_under_load_starts_a_server_with_every_job_done_before_it() {
    if sqlite_only("csdlab backup copies a SQLite file; PostgreSQL is backed up by its own tools") {
        return;
    }
    let server = TestServer::start(&["--workers", "2"]).await;
    let job = json!({ "scenario": short_scenario(2.0), "label": "before" });
    for _ in 0..12 {
        server.jobs().submit(&job).await.expect(202);
    }
    let deadline = Instant::now() + Duration::from_secs(240);
    let mut before = succeeded(&server).await;
    while before.len() < 6 {
        assert!(Instant::now() < deadline, "no jobs succeeded in time");
        tokio::time::sleep(Duration::from_millis(50)).await;
        before = succeeded(&server).await;
    }

    // Submissions go on, and the workers write results, while the backup runs.
    let stop = Arc::new(AtomicBool::new(false));
    let load = {
        let (client, stop) = (server.at(server.base_url().to_string()), Arc::clone(&stop));
        tokio::spawn(async move {
            let job = json!({ "scenario": short_scenario(2.0), "label": "during" });
            let mut submitted = 0;
            while !stop.load(Ordering::Relaxed) {
                client.jobs().submit(&job).await.expect(202);
                submitted += 1;
            }
            submitted
        })
    };
    tokio::time::sleep(Duration::from_millis(200)).await;
    let backup = TestDb::fresh();
    let copy = backup.file().to_path_buf();
    let output = {
        let (db, copy, dir) = (
            server.db.file().to_path_buf(),
            copy.clone(),
            backup.dir().to_path_buf(),
        );
        tokio::task::spawn_blocking(move || {
            csdlab(
                [
                    "backup".as_ref(),
                    "--db".as_ref(),
                    db.as_os_str(),
                    "--to".as_ref(),
                    copy.as_os_str(),
                ],
                &dir,
            )
        })
        .await
        .unwrap()
    };
    tokio::time::sleep(Duration::from_millis(200)).await;
    stop.store(true, Ordering::Relaxed);
    let submitted_during = load.await.unwrap();
    assert!(
        output.status.success(),
        "csdlab backup: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(
        String::from_utf8_lossy(&output.stdout).trim(),
        copy.display().to_string()
    );
    assert!(submitted_during > 0);
    let again = csdlab(
        [
            "backup".as_ref(),
            "--db".as_ref(),
            server.db.file().as_os_str(),
            "--to".as_ref(),
            copy.as_os_str(),
        ],
        backup.dir(),
    );
    assert!(!again.status.success(), "a backup never overwrites a file");

    let url = format!("sqlite://{}?mode=ro", copy.display());
    let mut db = sqlx::SqliteConnection::connect(&url).await.unwrap();
    let integrity: String = sqlx::query_scalar("PRAGMA integrity_check")
        .fetch_one(&mut db)
        .await
        .unwrap();
    assert_eq!(integrity, "ok");
    db.close().await.unwrap();

    let restored = TestServer::start_from(&backup, &server, &["--workers", "1"]).await;
    let restored_succeeded = succeeded(&restored).await;
    eprintln!(
        "{} jobs succeeded before the backup, {} in the copy; {submitted_during} submitted during it",
        before.len(),
        restored_succeeded.len()
    );
    for id in &before {
        assert!(
            restored_succeeded.contains(id),
            "job {id} is in the copy, succeeded"
        );
        let original = server.jobs().trace_csv(id, "").await;
        let copied = restored.jobs().trace_csv(id, "").await;
        assert_eq!(original.status(), 200);
        assert_eq!(
            original.text().lines().count(),
            1 + 2001,
            "header and every sample"
        );
        assert!(
            original.text() == copied.text(),
            "job {id}: the copy's trace is the original's, byte for byte"
        );
    }
}
