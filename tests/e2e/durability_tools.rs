//! The tools that keep data: every export imports into a server with the same settings,
//! and `csdlab backup` copies a running server's database.

use std::time::Instant;

use serde_json::{Value, json};

use crate::fixtures::id_of;
use crate::harness::TestApp;

/// Versions in the long history: more than any body under the 1 MiB API limit holds.
const LONG_HISTORY: usize = 2_000;

/// An export file, as a server writes it, of a scenario with `versions` versions (each a
/// different leakage coefficient, all with a 40-point N2 profile).
fn export_file(name: &str, versions: usize) -> Value {
    let n2_rpm: Vec<[f64; 2]> = (0..40)
        .map(|i| [f64::from(i) * 0.05, 11000.0 + f64::from(i % 4) * 250.0])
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
        file_bytes > 1 << 20,
        "over the API's 1 MiB: {file_bytes} bytes"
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
async fn the_import_limit_is_its_own_and_every_other_body_keeps_1_mib() {
    let fits = export_file("fits", LONG_HISTORY);
    let limit_bytes = fits.to_string().len() + 1000;
    let limit = limit_bytes.to_string();
    let app = TestApp::spawn(&["--import-limit-bytes", &limit]).await;
    app.archive().import(&fits, None).await.expect(201);
    let over = export_file("over", 2 * LONG_HISTORY);
    let problem = app.archive().import(&over, None).await.expect_problem(413);
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains(&format!("{limit} bytes")),
        "the import's own limit: {problem}"
    );
    // A scenario body of 1.5 MiB is refused at 1 MiB, whatever the import limit.
    let description = "x".repeat(3 << 19);
    let body = json!({ "name": "big", "description": description });
    let problem = app.archive().create(&body).await.expect_problem(413);
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains(&format!("{} bytes", 1 << 20)),
        "{problem}"
    );
}
