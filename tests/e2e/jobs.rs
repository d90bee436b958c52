//! The happy paths: submit, poll, trace (JSON and CSV), characteristic, list, delete, SSE.

use std::collections::HashSet;
use std::ffi::OsStr;

use serde_json::{Value, json};

use crate::fixtures::{CHANNEL_NAMES, error_fields, id_of, long_scenario, short_scenario};
use crate::harness::{TestApp, csdlab};

/// Runs `csdlab run` on `scenario`, writing the CSV; returns (stdout JSON, CSV text).
fn csdlab_run(scenario: &Value, extra: &[&str]) -> (Value, String) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("scenario.json");
    let csv = dir.path().join("trace.csv");
    std::fs::write(&input, scenario.to_string()).unwrap();
    let mut args = vec![
        "run".as_ref(),
        input.as_os_str(),
        "--csv".as_ref(),
        csv.as_os_str(),
    ];
    args.extend(extra.iter().map(OsStr::new));
    let output = csdlab(args, dir.path());
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let result = serde_json::from_slice(&output.stdout).expect("JSON on stdout");
    (result, std::fs::read_to_string(&csv).unwrap_or_default())
}

#[tokio::test]
async fn a_submitted_job_succeeds_and_its_trace_agrees_with_csdlab_run() {
    let app = TestApp::spawn(&[]).await;
    let scenario = json!({
        "duration_s": 0.4,
        "load": { "power_kw": [[0, 20], [0.1, 20], [0.1, 40]] },
    });
    let response = app
        .jobs()
        .submit(&json!({ "scenario": scenario, "label": "agree" }))
        .await;
    let location = response.header("location").to_string();
    let accepted = response.expect(202);
    let id = id_of(&accepted);
    assert_eq!(location, format!("/api/v1/jobs/{id}"));
    assert_eq!(accepted["status"], "queued");
    assert_eq!(accepted["label"], "agree");
    assert_eq!(accepted["analysis"], "transient");
    // Defaults filled in: the tolerance; the step is left to it (issue 19).
    assert_eq!(
        accepted["scenario"]["solver"]["tolerance_hz"], 0.01,
        "defaults are filled in"
    );
    assert!(accepted["scenario"]["solver"].get("step_s").is_none());

    let job = app.jobs().wait_finished(&id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"], 1.0);
    assert_eq!(job["attempts"], 1);
    assert!(job["duration_s"].as_f64().unwrap() > 0.0);
    assert!(job["started_at"].is_string() && job["finished_at"].is_string());

    let (cli, cli_csv) = csdlab_run(&scenario, &[]);
    assert_eq!(cli["scenario"], job["scenario"]);
    assert_eq!(cli["analysis"], "transient");
    for key in ["metrics", "verdicts", "disturbances", "accuracy"] {
        assert_eq!(cli[key], job[key], "{key} differ");
    }
    assert!(!job["disturbances"].as_array().unwrap().is_empty());

    let http_csv = app.jobs().trace_csv(&id, "").await;
    assert_eq!(http_csv.status(), 200, "{}", http_csv.text());
    assert!(http_csv.header("content-type").starts_with("text/csv"));
    let http_csv = http_csv.text();
    assert_eq!(
        http_csv, cli_csv,
        "the served CSV is byte-for-byte the CLI's"
    );
    let mut lines = http_csv.lines();
    assert_eq!(lines.next().unwrap(), CHANNEL_NAMES.join(","));
    let rows: Vec<Vec<f64>> = lines
        .map(|line| line.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 401);

    let trace = app.jobs().trace(&id, "").await.expect(200);
    assert_eq!(trace["points"], 401);
    assert_eq!(trace["channels"], json!(CHANNEL_NAMES));
    assert_eq!(trace["units"]["frequency_hz"], "Hz");
    for (c, name) in CHANNEL_NAMES.iter().enumerate() {
        let from_csv: Vec<f64> = rows.iter().map(|row| row[c]).collect();
        assert_eq!(
            column(&trace, name),
            from_csv,
            "channel {name}: JSON and CSV differ"
        );
    }
}

#[tokio::test]
async fn a_job_reports_its_accuracy_and_a_tolerance_the_model_cannot_meet_is_refused() {
    let app = TestApp::spawn(&[]).await;
    // The default tolerance: the chosen step is the GCU period, 1e-4 s, and the estimate
    // is within 0.01 Hz; the list shows it too.
    let id = app.jobs().submit_scenario(short_scenario(0.5)).await;
    let job = app.jobs().wait_finished(&id).await;
    let accuracy = &job["accuracy"];
    assert_eq!(accuracy["step_s"], 1e-4, "{job}");
    assert_eq!(accuracy["step_source"], "chosen");
    assert_eq!(accuracy["companion_step_s"], 5e-5);
    assert_eq!(accuracy["tolerance_hz"], 0.01);
    assert_eq!(accuracy["within_tolerance"], true);
    let estimate = accuracy["estimated_error_hz"].as_f64().unwrap();
    let d = accuracy["companion_difference_hz"].as_f64().unwrap();
    assert!(estimate > 0.0 && estimate <= 0.01, "{accuracy}");
    assert!((estimate - (2.0 * d + 2e-8)).abs() <= 1e-15, "{accuracy}");
    assert!(accuracy["why"].as_str().unwrap().starts_with("chosen"));
    let listed = app.get("/api/v1/jobs").await.expect(200);
    let item = listed["items"]
        .as_array()
        .unwrap()
        .iter()
        .find(|j| j["id"] == id.as_str())
        .unwrap();
    assert_eq!(item["accuracy"]["estimated_error_hz"], estimate);
    assert_eq!(item["accuracy"]["step_s"], 1e-4);

    // A finer tolerance takes a finer step (the model's 4.5e-5 s, as T_c/3), and says so.
    let fine = json!({ "duration_s": 0.3, "solver": { "tolerance_hz": 1e-5 } });
    let id = app.jobs().submit_scenario(fine).await;
    let job = app.jobs().wait_finished(&id).await;
    assert_eq!(job["scenario"]["solver"]["tolerance_hz"], 1e-5);
    let step = job["accuracy"]["step_s"].as_f64().unwrap();
    assert!((step - 1e-4 / 3.0).abs() < 1e-18, "{job}");
    assert!(job["accuracy"]["estimated_error_hz"].as_f64().unwrap() <= 1e-5);

    // A given step is kept.
    let given = json!({ "duration_s": 0.3, "solver": { "step_s": 2e-5 } });
    let id = app.jobs().submit_scenario(given).await;
    let job = app.jobs().wait_finished(&id).await;
    assert_eq!(job["accuracy"]["step_s"], 2e-5);
    assert_eq!(job["accuracy"]["step_source"], "given");

    // Below the rounding floor's reach, or looser than a measurement: 422 at the field,
    // nothing stored.
    let before = app.get("/api/v1/jobs").await.expect(200)["items"]
        .as_array()
        .unwrap()
        .len();
    for tolerance in [1e-9, 0.0, 5.0] {
        let body = json!({ "scenario": { "solver": { "tolerance_hz": tolerance } } });
        let problem = app.jobs().submit(&body).await.expect_problem(422);
        assert_eq!(error_fields(&problem), ["solver.tolerance_hz"], "{problem}");
    }
    let after = app.get("/api/v1/jobs").await.expect(200)["items"]
        .as_array()
        .unwrap()
        .len();
    assert_eq!(before, after);
}

/// The values of channel `name` in a trace answer.
fn column(trace: &Value, name: &str) -> Vec<f64> {
    trace["columns"][name]
        .as_array()
        .unwrap_or_else(|| panic!("no column {name} in {trace}"))
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

#[tokio::test]
async fn trace_queries_select_channels_and_time_and_reduction_keeps_peaks() {
    let app = TestApp::spawn(&[]).await;
    // 40 s with a load step: the frequency dips sharply for a few ms at t = 20 s.
    let scenario = json!({
        "duration_s": 40,
        "load": { "power_kw": [[0, 10], [20, 10], [20, 45]] },
    });
    let id = app.jobs().submit_scenario(scenario).await;
    assert_eq!(app.jobs().wait_finished(&id).await["status"], "succeeded");

    let full = app.jobs().trace(&id, "").await.expect(200);
    assert_eq!(full["points"], 40_001);
    let reduced = app.jobs().trace(&id, "max_points=1000").await.expect(200);
    let points = reduced["points"].as_u64().unwrap();
    assert!((900..=1000).contains(&points), "{points} points");
    for name in CHANNEL_NAMES {
        let (all, few) = (column(&full, name), column(&reduced, name));
        assert_eq!(few.len() as u64, points);
        let max = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max);
        let min = |v: &[f64]| v.iter().copied().fold(f64::MAX, f64::min);
        assert_eq!(max(&few), max(&all), "{name}: the peak is kept");
        assert_eq!(min(&few), min(&all), "{name}: the dip is kept");
    }
    let times = column(&reduced, "time_s");
    assert!(times.windows(2).all(|w| w[0] <= w[1]));

    let window = app
        .jobs()
        .trace(
            &id,
            "channels=pressure_mpa,frequency_hz&from_s=19.9&to_s=20.1",
        )
        .await
        .expect(200);
    assert_eq!(
        window["channels"],
        json!(["time_s", "frequency_hz", "pressure_mpa"])
    );
    let times = column(&window, "time_s");
    assert_eq!(window["points"], times.len());
    assert!(
        times.len() >= 199 && times.len() <= 201,
        "{} samples",
        times.len()
    );
    assert!(times.iter().all(|&t| (19.9..=20.1).contains(&t)));

    let csv = app
        .jobs()
        .trace_csv(&id, "channels=frequency_hz&from_s=39.99")
        .await
        .text();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "time_s,frequency_hz");
    assert!(lines.len() >= 10 && lines.len() <= 12, "{csv}");
    assert_eq!(lines.last().unwrap().split(',').next(), Some("40"));
}

#[tokio::test]
async fn a_characteristic_job_has_curves_and_no_trace() {
    let app = TestApp::spawn(&[]).await;
    let scenario = json!({
        "characteristic": { "input_rpm": [6000], "load_torque_nm": [0, 20, 40], "run_s": 1, "average_s": 0.5 },
    });
    let job = app
        .jobs()
        .submit(&json!({ "scenario": scenario, "analysis": "characteristic" }))
        .await
        .expect(202);
    let id = id_of(&job);
    let job = app.jobs().wait_finished(&id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["analysis"], "characteristic");

    let curves = app.jobs().characteristic(&id).await.expect(200);
    assert_eq!(curves["curves"].as_array().unwrap().len(), 1);
    assert_eq!(curves["curves"][0]["points"].as_array().unwrap().len(), 3);

    let problem = app.jobs().trace(&id, "").await.expect_problem(409);
    assert!(
        problem["detail"].as_str().unwrap().contains("no trace"),
        "{problem}"
    );

    let (cli, _) = csdlab_run(&scenario, &["--analysis", "characteristic"]);
    assert_eq!(
        cli["characteristic"], curves,
        "the CLI computes the same curves"
    );

    let transient = app.jobs().submit_scenario(short_scenario(0.1)).await;
    app.jobs().wait_finished(&transient).await;
    app.jobs()
        .characteristic(&transient)
        .await
        .expect_problem(409);
}

#[tokio::test]
async fn an_idempotency_key_makes_a_retry_return_the_same_job() {
    let app = TestApp::spawn(&[]).await;
    let body = json!({ "scenario": short_scenario(0.1) });
    let jobs = app.jobs();
    let post = || jobs.submit_with_idempotency_key(&body, "retry-me-1");
    let first = post().await.expect(202);
    let second = post().await.expect(202);
    assert_eq!(first["id"], second["id"]);
    let page = app.jobs().list("").await.expect(200);
    assert_eq!(page["items"].as_array().unwrap().len(), 1);
}

#[tokio::test]
async fn the_job_list_pages_newest_first_and_filters_by_status() {
    let app = TestApp::spawn(&[]).await;
    let mut submitted = Vec::new();
    for _ in 0..7 {
        submitted.push(app.jobs().submit_scenario(short_scenario(0.05)).await);
    }
    for id in &submitted {
        app.jobs().wait_finished(id).await;
    }
    // Pages of at most 3, followed by their cursors.
    let seen: Vec<String> = app.jobs().list_all("", 3).await.iter().map(id_of).collect();
    submitted.reverse();
    assert_eq!(seen, submitted, "every job once, newest first");

    let succeeded = app
        .jobs()
        .list("status=succeeded&limit=500")
        .await
        .expect(200);
    assert_eq!(succeeded["items"].as_array().unwrap().len(), 7);
    let queued = app.jobs().list("status=queued").await.expect(200);
    assert!(queued["items"].as_array().unwrap().is_empty());
    assert!(queued["next_cursor"].is_null());

    let problem = app
        .jobs()
        .list("status=done&limit=0")
        .await
        .expect_problem(422);
    let fields: HashSet<String> = error_fields(&problem).into_iter().collect();
    assert_eq!(
        fields,
        HashSet::from(["status".to_string(), "limit".to_string()])
    );
}

#[tokio::test]
async fn a_deleted_job_and_its_trace_are_gone() {
    let app = TestApp::spawn(&[]).await;
    let id = app.jobs().submit_scenario(short_scenario(0.1)).await;
    app.jobs().wait_finished(&id).await;
    assert_eq!(app.jobs().delete(&id).await.status(), 204);
    app.jobs().get(&id).await.expect_problem(404);
    app.jobs().trace_csv(&id, "").await.expect_problem(404);
    app.jobs().delete(&id).await.expect_problem(404);
}

#[tokio::test]
async fn the_event_stream_reports_progress_and_ends_with_the_final_status() {
    let app = TestApp::spawn(&[]).await;
    // A job that runs for seconds: the stream shows it progressing (the worker reports
    // every 250 ms), then, once it is cancelled, its final status and the end.
    let id = app.jobs().submit_scenario(long_scenario()).await;
    let mut reader = app.jobs().events(&id).await;
    let mut progress = Vec::new();
    while progress.len() < 3 {
        let (kind, data) = reader
            .next()
            .await
            .expect("the stream reports progress before it ends");
        assert_eq!(data["id"], id.as_str());
        match kind.as_str() {
            "progress" => progress.push(data["progress"].as_f64().unwrap()),
            "status" => assert!(
                ["queued", "running"].contains(&data["status"].as_str().unwrap()),
                "{data}"
            ),
            other => panic!("unexpected event {other}"),
        }
    }
    assert_eq!(app.jobs().cancel(&id).await.status(), 200);
    let mut last = None;
    while let Some((kind, data)) = reader.next().await {
        if kind == "progress" {
            progress.push(data["progress"].as_f64().unwrap());
        }
        last = Some((kind, data));
    }
    let (last_kind, last) = last.expect("a final event after the cancel");
    assert_eq!(last_kind, "status");
    assert_eq!(last["status"], "cancelled");
    assert_eq!(last["id"], id.as_str());
    // Progress rises, and a job cancelled part way never reports 1.
    assert!(progress.windows(2).all(|w| w[0] <= w[1]), "{progress:?}");
    assert!(
        progress.iter().all(|p| *p > 0.0 && *p < 1.0),
        "{progress:?}"
    );

    // A finished job's stream is its final status, then the end.
    let done = app.jobs().submit_scenario(short_scenario(1.0)).await;
    let events = app.jobs().events(&done).await.collect().await;
    let (kind, data) = events.last().expect("at least one event");
    assert_eq!(kind, "status");
    assert_eq!(data["status"], "succeeded");
    let again = app.jobs().events(&done).await.collect().await;
    assert_eq!(again.len(), 1);
    assert_eq!(again[0].1["status"], "succeeded");
}

/// A scenario whose N2 table makes its body about 1 MB (under the 8 MiB limit).
fn scenario_near_the_body_limit() -> Value {
    // `[t,11000.5]` with whole seconds: about 16 bytes a point.
    let n2_rpm: Vec<[f64; 2]> = (0..58_000).map(|i| [f64::from(i), 11000.5]).collect();
    let body = json!({ "scenario": { "duration_s": 0.05, "engine": { "n2_rpm": n2_rpm } } });
    let bytes = body.to_string().len();
    assert!(
        (900_000..1 << 20).contains(&bytes),
        "the body is about 1 MB: {bytes} bytes"
    );
    body
}

#[tokio::test]
async fn a_list_of_jobs_is_summaries_small_whatever_the_jobs_hold() {
    let app = TestApp::spawn(&["--workers", "1"]).await;
    let body = scenario_near_the_body_limit();
    let mut ids = Vec::new();
    for _ in 0..10 {
        ids.push(id_of(&app.jobs().submit(&body).await.expect(202)));
    }
    let mut whole_bytes = 0;
    for id in &ids {
        assert_eq!(app.jobs().wait_finished(id).await["status"], "succeeded");
        whole_bytes += app.jobs().get(id).await.text().len();
    }
    let answer = app.jobs().list("limit=50").await;
    let list_bytes = answer.text().len();
    eprintln!("ten jobs: whole {whole_bytes} bytes, their list {list_bytes} bytes");
    assert!(list_bytes < 100_000, "the list is {list_bytes} bytes");
    let page = answer.expect(200);
    let items = page["items"].as_array().unwrap();
    assert_eq!(items.len(), 10);
    for item in items {
        for absent in ["scenario", "disturbances", "metrics", "verdicts"] {
            assert!(item.get(absent).is_none(), "no {absent} in a list: {item}");
        }
        for present in [
            "id",
            "owner",
            "status",
            "analysis",
            "created_at",
            "finished_at",
        ] {
            assert!(!item[present].is_null(), "{present} in a list item: {item}");
        }
        assert_eq!(item["simulated_s"], 0.05);
        assert_eq!(item["progress"], 1.0);
        let metrics = &item["headline_metrics"];
        let (min, max) = (&metrics["frequency_min_hz"], &metrics["frequency_max_hz"]);
        assert!(min.as_f64().unwrap() <= max.as_f64().unwrap(), "{metrics}");
        assert!(metrics["frequency_mean_hz"].is_f64() && metrics["max_deviation_pct"].is_f64());
        let outcomes = item["verdict_outcomes"].as_array().unwrap();
        assert!(!outcomes.is_empty());
        for outcome in outcomes {
            assert!(
                outcome["name"].is_string() && outcome["passed"].is_boolean(),
                "{outcome}"
            );
            assert!(outcome.get("description").is_none(), "{outcome}");
        }
    }
    // The whole job is still one GET away, and its headline numbers are the list's.
    let whole = app.jobs().get(&ids[0]).await.expect(200);
    let n2 = whole["scenario"]["engine"]["n2_rpm"].as_array().unwrap();
    assert_eq!(n2.len(), 58_000);
    let listed = items
        .iter()
        .find(|item| item["id"] == ids[0].as_str())
        .unwrap();
    assert_eq!(
        listed["headline_metrics"]["frequency_min_hz"],
        whole["metrics"]["frequency_min_hz"]
    );
    assert_eq!(
        listed["verdict_outcomes"][0]["worst_margin"],
        whole["verdicts"][0]["worst_margin"]
    );
}
