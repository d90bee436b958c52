//! Recorded profiles (issue 18) through the API and the CLI: a two-hour, 16 Hz N2
//! recording with bad rows is refused by row; cleaned, it becomes a few thousand
//! breakpoints within its tolerance of every sample, a job runs on it, and the API's
//! preview, the job and `csdlab run --n2-csv` give the same breakpoints. The scenario keeps
//! where its profile came from; the archive and a study's base keep it too.

use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use crate::fixtures::id_of;
use crate::harness::{TestApp, csdlab};

/// The CFM56-3's 100 % N2, rpm: the scenario's default `engine.n2_rated_rpm`.
const RATED_RPM: f64 = 14_460.0;
/// The decimation tolerance the tests ask for, % of the rated N2.
const TOLERANCE_PERCENT: f64 = 0.1;

#[path = "../../sim-core/benches/support/flight.rs"]
mod flight;

use flight::flight_n2_percent;

fn csv_of(rows: &[String]) -> String {
    let mut csv = String::from("time,N2\n");
    for row in rows {
        csv.push_str(row);
        csv.push('\n');
    }
    csv
}

fn spec(csv: &str) -> Value {
    json!({
        "csv": csv,
        "name": "flight-0042.csv",
        "time_column": "time",
        "value_column": "N2",
        "unit": "%",
        "tolerance": TOLERANCE_PERCENT,
    })
}

/// The line through `points` at `t`, as MODEL.md §2 defines a profile (linear between
/// points, held outside): the test's own reading, not the server's.
fn line_at(points: &[Value], t: f64) -> f64 {
    let point = |p: &Value| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
    let after = points.partition_point(|p| point(p).0 <= t);
    if after == 0 {
        return point(&points[0]).1;
    }
    if after == points.len() {
        return point(&points[after - 1]).1;
    }
    let ((t0, v0), (t1, v1)) = (point(&points[after - 1]), point(&points[after]));
    v0 + (v1 - v0) * (t - t0) / (t1 - t0)
}

#[tokio::test]
async fn a_two_hour_recording_is_refused_by_its_bad_rows_and_runs_when_cleaned() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let rows = flight_n2_percent(16);
    let mut lines: Vec<String> = rows.iter().map(|(t, v)| format!("{t},{v}")).collect();
    // Five bad rows, each at a known line of the file (data row i is line i + 2).
    let bad = [
        (1_000, format!("{},", rows[1_000].0)),
        (20_000, format!("{},NaN", rows[20_000].0)),
        (
            50_000,
            format!("{},{}", rows[50_000].0 - 1.0, rows[50_000].1),
        ),
        (80_000, lines[79_999].clone()),
        (100_000, format!("{},n/a", rows[100_000].0)),
    ];
    let mut dirty = lines.clone();
    for (i, row) in &bad {
        dirty[*i] = row.clone();
    }
    let scenario = |csv: &str| json!({"scenario": {"duration_s": 1.0, "engine": {"n2_rpm": spec(csv)}}, "label": "flight"});
    let problem = app
        .jobs()
        .submit(&scenario(&csv_of(&dirty)))
        .await
        .expect_problem(422);
    let errors = problem["errors"].as_array().unwrap();
    let reported: Vec<(String, String)> = errors
        .iter()
        .map(|e| {
            (
                e["field"].as_str().unwrap().into(),
                e["message"].as_str().unwrap().into(),
            )
        })
        .collect();
    let expected_rows: Vec<String> = bad.iter().map(|(i, _)| format!("row {} ", i + 2)).collect();
    assert_eq!(
        reported.len(),
        bad.len(),
        "one problem per bad row: {reported:?}"
    );
    for ((field, message), row) in reported.iter().zip(&expected_rows) {
        assert_eq!(field, "engine.n2_rpm.csv");
        assert!(
            message.starts_with(row.trim_end()) && message[row.len() - 1..].starts_with([',', ':']),
            "{message:?} names {row:?}"
        );
    }
    assert!(
        reported[0].1.contains(r#"column "N2": blank cell"#),
        "{reported:?}"
    );
    assert!(reported[3].1.contains("repeats row 80001"), "{reported:?}");
    let jobs = app.jobs().list("limit=10").await.expect(200);
    assert_eq!(jobs["items"].as_array().unwrap().len(), 0, "nothing stored");

    // Cleaned: the bad rows dropped.
    for (i, _) in bad.iter().rev() {
        lines.remove(*i);
    }
    let clean: Vec<(f64, f64)> = lines
        .iter()
        .map(|l| {
            let (t, v) = l.split_once(',').unwrap();
            (t.parse().unwrap(), v.parse().unwrap())
        })
        .collect();
    let csv = csv_of(&lines);
    assert_eq!(clean.len(), 115_195);
    let id = id_of(&app.jobs().submit(&scenario(&csv)).await.expect(202));
    let job = app.jobs().wait_finished(&id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let engine = &job["scenario"]["engine"];
    let points = engine["n2_rpm"].as_array().unwrap();
    eprintln!("{} rows -> {} breakpoints", clean.len(), points.len());
    // The swing needs a point every ten seconds or so (a chord of a sine of amplitude A
    // over a length L deviates A·(2πL/90)²/8): hundreds, not the 115,195 rows.
    assert!(
        (200..=5_000).contains(&points.len()),
        "a few thousand at most: {}",
        points.len()
    );
    // Every sample within the tolerance of the line the job ran on (the rated speed
    // converts both; 1e-9 rpm covers the rounding of the conversion).
    let tolerance_rpm = TOLERANCE_PERCENT * RATED_RPM / 100.0;
    let worst = clean
        .iter()
        .map(|&(t, percent)| (line_at(points, t) - percent * RATED_RPM / 100.0).abs())
        .fold(0.0, f64::max);
    assert!(
        worst <= tolerance_rpm + 1e-9,
        "worst {worst} rpm over {tolerance_rpm}"
    );
    let source = &engine["n2_source"];
    assert_eq!(source["file"], "flight-0042.csv");
    assert_eq!(source["rows"], 115_195);
    assert_eq!(source["unit"], "%");
    assert_eq!(source["value_column"], "N2");
    assert_eq!(source["rated_rpm"], RATED_RPM);
    assert_eq!(source["tolerance"], TOLERANCE_PERCENT);
    assert_eq!(source["breakpoints"], points.len());
    assert!(source["max_deviation"].as_f64().unwrap() <= TOLERANCE_PERCENT);
    let sha = format!("{:x}", Sha256::digest(csv.as_bytes()));
    assert_eq!(source["sha256"], sha);
    let job_text = job.to_string();
    assert!(
        !job_text.contains("time,N2") && job_text.len() < csv.len() / 10,
        "the job keeps the breakpoints, not the file: {} bytes",
        job_text.len()
    );

    // The preview gives the same breakpoints and source.
    let preview = app
        .post_json(
            "/api/v1/recordings/preview",
            &json!({"quantity": "n2", "recording": spec(&csv)}),
        )
        .await
        .expect(200);
    assert_eq!(&preview["breakpoints"], &engine["n2_rpm"]);
    assert_eq!(&preview["source"], source);
    let samples = preview["samples"].as_array().unwrap();
    assert!(
        samples.len() <= 4000 && samples.len() > 1000,
        "{}",
        samples.len()
    );

    // And so does the CLI, from the file, with the options in the scenario file.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("flight-0042.csv"), &csv).unwrap();
    let mut options = spec("");
    options.as_object_mut().unwrap().remove("csv");
    options.as_object_mut().unwrap().remove("name");
    let document = json!({"duration_s": 0.2, "engine": {"n2_rpm": options}});
    std::fs::write(dir.path().join("scenario.json"), document.to_string()).unwrap();
    let out = csdlab(
        ["run", "scenario.json", "--n2-csv", "flight-0042.csv"],
        dir.path(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(&run["scenario"]["engine"]["n2_rpm"], &engine["n2_rpm"]);
    assert_eq!(&run["scenario"]["engine"]["n2_source"], source);
}

#[tokio::test]
async fn the_cli_names_each_bad_row_and_runs_nothing() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("n2.csv"),
        "t;N2\n0;9000\n0,5;9100\n1;\n1,5;9200\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("s.json"), r#"{"duration_s": 0.1}"#).unwrap();
    let out = csdlab(["run", "s.json", "--n2-csv", "n2.csv"], dir.path());
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.trim(),
        r#"engine.n2_rpm.csv: row 4, column "N2": blank cell"#
    );
    assert!(out.stdout.is_empty());
}

#[tokio::test]
async fn the_archive_and_a_study_keep_where_a_profile_came_from() {
    let app = TestApp::spawn(&[]).await;
    // A load log in kVA with a power factor, with a step (two rows at one time).
    let csv = "t_ms;S\n0;25\n4000;25\n4000;50\n8000;50\n";
    let load = json!({"csv": csv, "name": "bus.csv", "time_unit": "ms", "unit": "kVA",
                      "power_factor": 0.8, "value_column": "S", "time_column": "t_ms"});
    let created = app
        .archive()
        .create(&json!({"name": "bus log", "scenario": {"duration_s": 1.0, "load": {"power_kw": load}}}))
        .await
        .expect(201);
    let id = id_of(&created);
    let scenario = &app.archive().get(&id).await.expect(200)["scenario"];
    assert_eq!(
        scenario["load"]["power_kw"],
        json!([[0.0, 20.0], [4.0, 20.0], [4.0, 40.0], [8.0, 40.0]])
    );
    let source = &scenario["load"]["power_source"];
    assert_eq!(source["file"], "bus.csv");
    assert_eq!(source["unit"], "kVA");
    assert_eq!(source["power_factor"], 0.8);
    assert_eq!(source["rows"], 4);
    assert_eq!(
        source["sha256"],
        format!("{:x}", Sha256::digest(csv.as_bytes()))
    );
    assert!(
        !scenario.to_string().contains("4000;"),
        "no csv text in the archive"
    );

    let study = app
        .post_json("/api/v1/studies", &json!({
            "name": "bus log × leakage",
            "base": {"scenario": {"duration_s": 0.5, "load": {"power_kw": load}}},
            "parameters": [{"path": "hydraulics.leakage_coefficient", "values": [2e-12, 4e-12]}],
            "design": {"kind": "grid"},
        }))
        .await
        .expect(202);
    let study_id = id_of(&study);
    let done = app.studies().wait_succeeded(&study_id, 2).await;
    let base = &done["definition"]["base"]["scenario"];
    assert_eq!(&base["load"]["power_source"], source, "{done}");
    assert_eq!(base["load"]["power_kw"], scenario["load"]["power_kw"]);
}
