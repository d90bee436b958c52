//! The happy paths: submit, poll, trace (JSON and CSV), characteristic, list, delete, SSE.

use std::collections::HashSet;

use crate::harness::{TestServer, csdlab_bin};
use futures_util::StreamExt;
use serde_json::{Value, json};

use crate::{
    CHANNEL_NAMES, cancel, delete_job, id_of, long_scenario, short_scenario, submit_scenario,
};

/// Runs `csdlab run` on `scenario`, writing the CSV; returns (stdout JSON, CSV text).
fn csdlab_run(scenario: &Value, extra: &[&str]) -> (Value, String) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("scenario.json");
    let csv = dir.path().join("trace.csv");
    std::fs::write(&input, scenario.to_string()).unwrap();
    let output = std::process::Command::new(csdlab_bin())
        .arg("run")
        .arg(&input)
        .arg("--csv")
        .arg(&csv)
        .args(extra)
        .output()
        .expect("run csdlab run");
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
    let server = TestServer::start().await;
    let scenario = json!({
        "duration_s": 0.4,
        "load": { "power_kw": [[0, 20], [0.1, 20], [0.1, 40]] },
    });
    let response = server
        .client()
        .post(server.url("/api/v1/jobs"))
        .json(&json!({ "scenario": scenario, "label": "agree" }))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 202);
    let location = response.headers()["location"].to_str().unwrap().to_string();
    let accepted: Value = response.json().await.unwrap();
    let id = id_of(&accepted);
    assert_eq!(location, format!("/api/v1/jobs/{id}"));
    assert_eq!(accepted["status"], "queued");
    assert_eq!(accepted["label"], "agree");
    assert_eq!(accepted["analysis"], "transient");
    assert_eq!(
        accepted["scenario"]["solver"]["step_s"], 1e-5,
        "defaults are filled in"
    );

    let job = server.wait_finished(&id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"], 1.0);
    assert_eq!(job["attempts"], 1);
    assert!(job["duration_s"].as_f64().unwrap() > 0.0);
    assert!(job["started_at"].is_string() && job["finished_at"].is_string());

    let (cli, cli_csv) = csdlab_run(&scenario, &[]);
    assert_eq!(cli["scenario"], job["scenario"]);
    assert_eq!(cli["analysis"], "transient");
    for key in ["metrics", "verdicts", "disturbances"] {
        assert_eq!(cli[key], job[key], "{key} differ");
    }
    assert!(!job["disturbances"].as_array().unwrap().is_empty());

    let http_csv = server.get(&format!("/api/v1/jobs/{id}/trace.csv")).await;
    assert!(
        http_csv.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let http_csv = http_csv.text().await.unwrap();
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

    let trace = server.get_json(&format!("/api/v1/jobs/{id}/trace")).await;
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
    let server = TestServer::start().await;
    // 40 s with a load step: the frequency dips sharply for a few ms at t = 20 s.
    let scenario = json!({
        "duration_s": 40,
        "load": { "power_kw": [[0, 10], [20, 10], [20, 45]] },
    });
    let id = submit_scenario(&server, scenario).await;
    assert_eq!(server.wait_finished(&id).await["status"], "succeeded");

    let full = server.get_json(&format!("/api/v1/jobs/{id}/trace")).await;
    assert_eq!(full["points"], 40_001);
    let reduced = server
        .get_json(&format!("/api/v1/jobs/{id}/trace?max_points=1000"))
        .await;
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

    let window = server
        .get_json(&format!(
            "/api/v1/jobs/{id}/trace?channels=pressure_mpa,frequency_hz&from_s=19.9&to_s=20.1"
        ))
        .await;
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

    let csv = server
        .get(&format!(
            "/api/v1/jobs/{id}/trace.csv?channels=frequency_hz&from_s=39.99"
        ))
        .await
        .text()
        .await
        .unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "time_s,frequency_hz");
    assert!(lines.len() >= 10 && lines.len() <= 12, "{csv}");
    assert_eq!(lines.last().unwrap().split(',').next(), Some("40"));
}

#[tokio::test]
async fn a_characteristic_job_has_curves_and_no_trace() {
    let server = TestServer::start().await;
    let scenario = json!({
        "characteristic": { "input_rpm": [6000], "load_torque_nm": [0, 20, 40], "run_s": 1, "average_s": 0.5 },
    });
    let job = server
        .submit(&json!({ "scenario": scenario, "analysis": "characteristic" }))
        .await;
    let id = id_of(&job);
    let job = server.wait_finished(&id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["analysis"], "characteristic");

    let curves = server
        .get_json(&format!("/api/v1/jobs/{id}/characteristic"))
        .await;
    assert_eq!(curves["curves"].as_array().unwrap().len(), 1);
    assert_eq!(curves["curves"][0]["points"].as_array().unwrap().len(), 3);

    let trace = server.get(&format!("/api/v1/jobs/{id}/trace")).await;
    let problem = crate::expect_problem(trace, 409).await;
    assert!(
        problem["detail"].as_str().unwrap().contains("no trace"),
        "{problem}"
    );

    let (cli, _) = csdlab_run(&scenario, &["--analysis", "characteristic"]);
    assert_eq!(
        cli["characteristic"], curves,
        "the CLI computes the same curves"
    );

    let transient = submit_scenario(&server, short_scenario(0.1)).await;
    server.wait_finished(&transient).await;
    let response = server
        .get(&format!("/api/v1/jobs/{transient}/characteristic"))
        .await;
    crate::expect_problem(response, 409).await;
}

#[tokio::test]
async fn an_idempotency_key_makes_a_retry_return_the_same_job() {
    let server = TestServer::start().await;
    let post = || {
        server
            .client()
            .post(server.url("/api/v1/jobs"))
            .header("Idempotency-Key", "retry-me-1")
            .json(&json!({ "scenario": short_scenario(0.1) }))
            .send()
    };
    let first: Value = post().await.unwrap().json().await.unwrap();
    let second = post().await.unwrap();
    assert_eq!(second.status(), 202);
    let second: Value = second.json().await.unwrap();
    assert_eq!(first["id"], second["id"]);
    let page = server.get_json("/api/v1/jobs").await;
    assert_eq!(page["items"].as_array().unwrap().len(), 1);
}

#[tokio::test]
async fn the_job_list_pages_newest_first_and_filters_by_status() {
    let server = TestServer::start().await;
    let mut submitted = Vec::new();
    for _ in 0..7 {
        submitted.push(submit_scenario(&server, short_scenario(0.05)).await);
    }
    for id in &submitted {
        server.wait_finished(id).await;
    }
    let mut seen = Vec::new();
    let mut cursor: Option<String> = None;
    loop {
        let path = match &cursor {
            Some(c) => format!("/api/v1/jobs?limit=3&cursor={c}"),
            None => "/api/v1/jobs?limit=3".to_string(),
        };
        let page = server.get_json(&path).await;
        let items = page["items"].as_array().unwrap();
        assert!(items.len() <= 3);
        seen.extend(items.iter().map(id_of));
        match page["next_cursor"].as_str() {
            Some(next) => cursor = Some(next.to_string()),
            None => break,
        }
    }
    submitted.reverse();
    assert_eq!(seen, submitted, "every job once, newest first");

    let succeeded = server
        .get_json("/api/v1/jobs?status=succeeded&limit=500")
        .await;
    assert_eq!(succeeded["items"].as_array().unwrap().len(), 7);
    let queued = server.get_json("/api/v1/jobs?status=queued").await;
    assert!(queued["items"].as_array().unwrap().is_empty());
    assert!(queued["next_cursor"].is_null());

    let bad = server.get("/api/v1/jobs?status=done&limit=0").await;
    let problem = crate::expect_problem(bad, 422).await;
    let fields: HashSet<String> = crate::error_fields(&problem).into_iter().collect();
    assert_eq!(
        fields,
        HashSet::from(["status".to_string(), "limit".to_string()])
    );
}

#[tokio::test]
async fn a_deleted_job_and_its_trace_are_gone() {
    let server = TestServer::start().await;
    let id = submit_scenario(&server, short_scenario(0.1)).await;
    server.wait_finished(&id).await;
    assert_eq!(delete_job(&server, &id).await.status(), 204);
    for path in [
        format!("/api/v1/jobs/{id}"),
        format!("/api/v1/jobs/{id}/trace.csv"),
    ] {
        crate::expect_problem(server.get(&path).await, 404).await;
    }
    crate::expect_problem(delete_job(&server, &id).await, 404).await;
}

/// The (event, data) pairs of a job's whole SSE stream.
pub async fn read_events(server: &TestServer, id: &str) -> Vec<(String, Value)> {
    collect_events(open_events(server, id).await).await
}

/// Opens a job's SSE stream (its headers have arrived).
pub async fn open_events(server: &TestServer, id: &str) -> reqwest::Response {
    let response = server.get(&format!("/api/v1/jobs/{id}/events")).await;
    assert_eq!(response.status(), 200);
    assert!(
        response.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    response
}

/// Reads an SSE stream to its end into (event, data) pairs.
pub async fn collect_events(response: reqwest::Response) -> Vec<(String, Value)> {
    let mut events = Vec::new();
    let mut reader = EventReader::new(response.bytes_stream());
    while let Some(event) = reader.next().await {
        events.push(event);
    }
    events
}

/// Reads an SSE stream (a response's `bytes_stream()`) event by event, as they arrive.
pub struct EventReader<S> {
    body: std::pin::Pin<Box<S>>,
    text: String,
}

impl<S, B> EventReader<S>
where
    S: futures_util::Stream<Item = reqwest::Result<B>>,
    B: AsRef<[u8]>,
{
    pub fn new(body: S) -> EventReader<S> {
        EventReader {
            body: Box::pin(body),
            text: String::new(),
        }
    }

    /// The next (event, data) pair, or `None` once the stream has ended.
    pub async fn next(&mut self) -> Option<(String, Value)> {
        loop {
            while let Some(end) = self.text.find("\n\n") {
                let block: String = self.text.drain(..end + 2).collect();
                let mut event = None;
                let mut data = None;
                for line in block.lines() {
                    if let Some(name) = line.strip_prefix("event: ") {
                        event = Some(name.to_string());
                    } else if let Some(json) = line.strip_prefix("data: ") {
                        data = Some(serde_json::from_str(json).unwrap());
                    }
                }
                if let (Some(event), Some(data)) = (event, data) {
                    return Some((event, data));
                }
            }
            let piece = self.body.next().await?.unwrap();
            self.text.push_str(&String::from_utf8_lossy(piece.as_ref()));
        }
    }
}

#[tokio::test]
async fn the_event_stream_reports_progress_and_ends_with_the_final_status() {
    let server = TestServer::start().await;
    // A job that runs for seconds: the stream shows it progressing (the worker reports
    // every 250 ms), then, once it is cancelled, its final status and the end.
    let id = submit_scenario(&server, long_scenario()).await;
    let mut reader = EventReader::new(open_events(&server, &id).await.bytes_stream());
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
    assert_eq!(cancel(&server, &id).await.status(), 200);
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
    let done = submit_scenario(&server, short_scenario(1.0)).await;
    let events = read_events(&server, &done).await;
    let (kind, data) = events.last().expect("at least one event");
    assert_eq!(kind, "status");
    assert_eq!(data["status"], "succeeded");
    let again = read_events(&server, &done).await;
    assert_eq!(again.len(), 1);
    assert_eq!(again[0].1["status"], "succeeded");
}
