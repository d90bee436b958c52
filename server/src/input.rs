//! Reading a scenario document: serde errors and validation errors alike become
//! [`FieldError`]s with the dotted path of the field, relative to the scenario.

use serde::de::DeserializeOwned;
use sim_core::{FieldError, Scenario, ValidScenario};

/// Deserialises `value`, naming the path of the first field serde rejects.
pub fn from_value<T: DeserializeOwned>(value: serde_json::Value) -> Result<T, FieldError> {
    serde_path_to_error::deserialize(value).map_err(|error| {
        let path = error.path().to_string();
        FieldError {
            // serde_path_to_error writes the document root as ".".
            field: if path == "." { String::new() } else { path },
            message: error.into_inner().to_string(),
        }
    })
}

/// A validated scenario as it is stored: its resolved document, JSON text.
pub fn stored(valid: &ValidScenario) -> String {
    serde_json::to_string(valid.scenario()).expect("a scenario serialises")
}

/// JSON text the server stored (a scenario, a job's metrics or verdicts) as a value;
/// `null` if the text is not JSON, which only a database edited by hand would hold.
pub fn stored_json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or(serde_json::Value::Null)
}

/// A partial scenario document, defaults filled in and validated.
pub fn scenario(value: serde_json::Value) -> Result<ValidScenario, Vec<FieldError>> {
    let scenario: Scenario = from_value(value).map_err(|error| vec![error])?;
    scenario.validate()
}
