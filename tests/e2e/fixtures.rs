//! Test data shared by the suites, and readers of the API's JSON.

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

/// The id of a job or scenario resource.
pub fn id_of(resource: &Value) -> String {
    resource["id"]
        .as_str()
        .expect("a resource has an id")
        .to_string()
}

/// The `name`s of listed scenarios, in order.
pub fn names(items: &[Value]) -> Vec<String> {
    items
        .iter()
        .map(|s| {
            s["name"]
                .as_str()
                .expect("a scenario has a name")
                .to_string()
        })
        .collect()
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
