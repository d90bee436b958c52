//! JSON Schemas (OpenAPI 3.1) of the scenario's fields whose shape serde reads from more
//! than the Rust type says: a profile is breakpoints or a recording, the feedforward a word
//! or a table, and lists with a length or bounds on their items. The bounds are
//! `validate.rs`'s; the server's OpenAPI test holds each schema bound to the validator.

use serde_json::{Value, json};
use utoipa::openapi::schema::Schema;

fn schema(value: Value) -> Schema {
    serde_json::from_value(value).expect("a valid schema")
}

/// `[[a, b], ...]`: pairs of numbers, named in `description`.
fn pairs(description: &str, min_items: usize) -> Value {
    json!({
        "type": "array",
        "description": description,
        "minItems": min_items,
        "items": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 2,
            "maxItems": 2,
        },
    })
}

/// A profile: breakpoints `[[t_s, value], ...]` (times non-decreasing), or a recording.
fn profile(unit: &str, steps: &str) -> Schema {
    schema(json!({
        "oneOf": [
            pairs(&format!("Breakpoints [[t_s, {unit}], ...], times non-decreasing ({steps}), linear between points, held outside them"), 1),
            {"$ref": "#/components/schemas/RecordingSpec"},
        ],
    }))
}

pub fn n2_profile() -> Schema {
    profile(
        "rpm",
        "no two at one time: a shaft speed cannot jump; N2 above 0",
    )
}

pub fn load_profile() -> Schema {
    profile("kW", "two at one time are a step; power at least 0")
}

pub fn feedforward() -> Schema {
    schema(json!({
        "oneOf": [
            {"type": "string", "enum": ["auto", "none"]},
            {
                "type": "object",
                "additionalProperties": false,
                "required": ["table"],
                "properties": {
                    "table": pairs("[[input_rpm, actuator_m], ...], speeds strictly increasing, positions within the stroke", 1),
                },
            },
        ],
    }))
}

pub fn windows() -> Schema {
    schema(pairs("[[t0_s, t1_s], ...] with 0 <= t0 < t1", 0))
}

pub fn input_speeds() -> Schema {
    schema(json!({
        "type": "array",
        "minItems": 1,
        "items": {"type": "number", "exclusiveMinimum": 0.0},
    }))
}

pub fn load_torques() -> Schema {
    schema(json!({
        "type": "array",
        "minItems": 2,
        "items": {"type": "number", "minimum": 0.0},
    }))
}
