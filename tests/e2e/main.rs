//! End-to-end tests: the real `csdlab` binary, a temp SQLite file, a real HTTP client.
//! Timeouts in here are hang guards, never speed requirements.

mod browser;
mod cli;
mod durability;
mod errors;
mod harness;
mod jobs;
mod lifecycle;
mod ops;
mod scenarios;

use serde_json::{Value, json};

/// A scenario that runs in well under a second.
pub fn short_scenario(duration_s: f64) -> Value {
    json!({ "duration_s": duration_s })
}

/// A scenario that runs for many seconds (1000 simulated seconds, a sparse trace), so
/// that it is still running when a test acts on it.
pub fn long_scenario() -> Value {
    json!({ "duration_s": 1000, "solver": { "output_interval_s": 0.01 } })
}

/// The MODEL.md §7 channel names, in order: the CSV header.
pub const CHANNEL_NAMES: [&str; 19] = [
    "time_s",
    "engine_n2_rpm",
    "input_rpm",
    "output_rpm",
    "frequency_hz",
    "swashplate_deg",
    "actuator_mm",
    "actuator_cmd_mm",
    "pressure_mpa",
    "pump_flow_lpm",
    "motor_flow_lpm",
    "leakage_lpm",
    "motor_rpm",
    "load_kw",
    "load_torque_nm",
    "motor_torque_nm",
    "input_power_kw",
    "pid_output_mm",
    "pid_active",
];

/// The id of a job resource.
pub fn id_of(job: &Value) -> String {
    job["id"].as_str().expect("a job has an id").to_string()
}

/// Submits a job that runs `scenario` (no label, the default analysis); returns its id.
pub async fn submit_scenario(server: &crate::harness::TestServer, scenario: Value) -> String {
    id_of(&server.submit(&json!({ "scenario": scenario })).await)
}

/// POST /api/v1/jobs/{id}/cancel, whatever it answers.
pub async fn cancel(server: &crate::harness::TestServer, id: &str) -> reqwest::Response {
    server
        .client()
        .post(server.url(&format!("/api/v1/jobs/{id}/cancel")))
        .send()
        .await
        .expect("POST .../cancel")
}

/// DELETE /api/v1/jobs/{id}, whatever it answers.
pub async fn delete_job(server: &crate::harness::TestServer, id: &str) -> reqwest::Response {
    server
        .client()
        .delete(server.url(&format!("/api/v1/jobs/{id}")))
        .send()
        .await
        .expect("DELETE /api/v1/jobs/{id}")
}

/// Asserts that `response` is problem+json with `status`, and returns its body.
pub async fn expect_problem(response: reqwest::Response, status: u16) -> Value {
    assert_eq!(response.status().as_u16(), status, "unexpected status");
    let content_type = response.headers()["content-type"]
        .to_str()
        .unwrap()
        .to_string();
    assert_eq!(content_type, "application/problem+json");
    let body: Value = response.json().await.expect("a JSON problem");
    assert_eq!(body["status"], status, "{body}");
    assert!(body["title"].is_string() && body["type"].is_string() && body["detail"].is_string());
    body
}

/// The `field`s of a problem's `errors`.
pub fn error_fields(problem: &Value) -> Vec<String> {
    problem["errors"]
        .as_array()
        .map(|errors| {
            errors
                .iter()
                .map(|e| e["field"].as_str().unwrap_or_default().to_string())
                .collect()
        })
        .unwrap_or_default()
}
