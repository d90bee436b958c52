//! Reading a scenario document: serde errors and validation errors alike become
//! [`FieldError`]s with the dotted path of the field, relative to the scenario.

use std::collections::HashSet;
use std::fmt;

use serde::de::{self, DeserializeOwned, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use sim_core::recording::{self, Quantity, RecordingSpec};
use sim_core::validate::under;
use sim_core::{FieldError, Scenario, ValidScenario};
use utoipa::ToSchema;

/// JSON text as a value, refusing a key that appears twice in one object (at any depth):
/// `serde_json::Value` would silently keep the last, so `{"kp": 1, "kp": 9}` would mean
/// something the author may not have seen. The error names the dotted path of the key.
pub fn parse_json(text: &[u8]) -> Result<Value, serde_json::Error> {
    let mut deserializer = serde_json::Deserializer::from_slice(text);
    let value = Unique {
        path: String::new(),
    }
    .deserialize(&mut deserializer)?;
    deserializer.end()?;
    Ok(value)
}

/// A JSON value at `path` (dotted, as [`FieldError`] names fields) whose objects have
/// distinct keys.
struct Unique {
    path: String,
}

impl Unique {
    fn child(&self, step: &str) -> Unique {
        let path = match (self.path.is_empty(), step.starts_with('[')) {
            (true, _) | (false, true) => format!("{}{step}", self.path),
            (false, false) => format!("{}.{step}", self.path),
        };
        Unique { path }
    }
}

impl<'de> DeserializeSeed<'de> for Unique {
    type Value = Value;

    fn deserialize<D: de::Deserializer<'de>>(self, deserializer: D) -> Result<Value, D::Error> {
        deserializer.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Unique {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::from(v))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::from(v))
    }

    fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
        Ok(Value::from(v))
    }

    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }

    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }

    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut items = Vec::new();
        while let Some(item) = seq.next_element_seed(self.child(&format!("[{}]", items.len())))? {
            items.push(item);
        }
        Ok(Value::Array(items))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut object = Map::new();
        let mut seen = HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            let child = self.child(&key);
            if !seen.insert(key.clone()) {
                return Err(de::Error::custom(format_args!(
                    "duplicate key {key:?} at {}",
                    child.path
                )));
            }
            object.insert(key, map.next_value_seed(child)?);
        }
        Ok(Value::Object(object))
    }
}

/// Deserialises `value`, naming the path of the first field serde rejects.
pub fn from_value<T: DeserializeOwned>(mut value: serde_json::Value) -> Result<T, FieldError> {
    integral_as_integer(&mut value);
    serde_path_to_error::deserialize(value).map_err(|error| {
        let path = error.path().to_string();
        FieldError {
            // serde_path_to_error writes the document root as ".".
            field: if path == "." { String::new() } else { path },
            message: error.into_inner().to_string(),
        }
    })
}

/// Largest integer an f64 holds exactly, 2^53.
const EXACT_INTEGER_F64: f64 = 9_007_199_254_740_992.0;

/// A JSON number is one value however it is written: `774.0` is the integer 774, as JSON
/// Schema's `integer` has it, so that an integer field takes it (a float field takes
/// either). `-0.0` stays as written.
fn integral_as_integer(value: &mut Value) {
    match value {
        Value::Number(number) if number.is_f64() => {
            if let Some(float) = number.as_f64()
                && float.fract() == 0.0
                && float.abs() < EXACT_INTEGER_F64
                && !(float == 0.0 && float.is_sign_negative())
            {
                *value = Value::from(float as i64);
            }
        }
        Value::Array(items) => items.iter_mut().for_each(integral_as_integer),
        Value::Object(fields) => fields.values_mut().for_each(integral_as_integer),
        _ => {}
    }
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

/// A partial scenario document, defaults filled in, recordings read, and validated.
pub fn scenario(mut value: serde_json::Value) -> Result<ValidScenario, Vec<FieldError>> {
    read_recordings(&mut value)?;
    let mut positional = Vec::new();
    arrays_for_objects(&value, default_shape(), "", &mut positional);
    if !positional.is_empty() {
        return Err(positional);
    }
    let scenario: Scenario = from_value(value).map_err(|error| vec![error])?;
    scenario.validate()
}

/// The profiles a document may give as a recording: the section, the profile's field, what
/// it is, and the field that keeps where it came from.
const RECORDED_PROFILES: [(&str, &str, Quantity, &str); 2] = [
    ("engine", "n2_rpm", Quantity::N2, "n2_source"),
    ("load", "power_kw", Quantity::Load, "power_source"),
];

/// Every recording a document gives in place of a profile, read into its breakpoints, its
/// [`recording::Source`] beside them: the scenario as the simulator and the archive see
/// it. A recording with any problem is every problem, at its dotted path.
pub fn read_recordings(document: &mut Value) -> Result<(), Vec<FieldError>> {
    let rated = document
        .pointer("/engine/n2_rated_rpm")
        .and_then(Value::as_f64)
        .unwrap_or(recording::CFM56_3_RATED_N2_RPM);
    let mut errors = Vec::new();
    for (section, field, quantity, source) in RECORDED_PROFILES {
        let Some(section_fields) = document.get_mut(section).and_then(Value::as_object_mut) else {
            continue;
        };
        if !section_fields.get(field).is_some_and(Value::is_object) {
            continue;
        }
        let spec = section_fields.remove(field).expect("present");
        match read_recording(spec, quantity, rated) {
            Ok(recorded) => {
                section_fields.insert(field.into(), serde_json::json!(recorded.breakpoints));
                section_fields.insert(
                    source.into(),
                    serde_json::to_value(&recorded.source).expect("a source serialises"),
                );
            }
            Err(found) => errors.extend(under(&format!("{section}.{field}"), found)),
        }
    }
    if errors.is_empty() {
        Ok(())
    } else {
        Err(errors)
    }
}

/// A recording spec as JSON, read as the profile of `quantity`; problems relative to it.
fn read_recording(
    spec: Value,
    quantity: Quantity,
    rated_rpm: f64,
) -> Result<recording::Recorded, Vec<FieldError>> {
    let spec: RecordingSpec = from_value(spec).map_err(|error| vec![error])?;
    recording::read(&spec, quantity, rated_rpm)
}

/// A recording previewed: its breakpoints, where they came from, and its samples thinned
/// for a plot (at most [`PREVIEW_SAMPLES`]).
#[derive(Debug, Serialize, ToSchema)]
pub struct RecordingPreview {
    /// `[[t_s, value], ...]` in rpm (N2) or kW (load).
    pub breakpoints: Vec<[f64; 2]>,
    /// What the scenario keeps as `engine.n2_source` / `load.power_source`.
    #[schema(value_type = recording::Source)]
    pub source: recording::Source,
    /// The cleaned recording in the profile's unit, each bucket's lowest and highest.
    pub samples: Vec<[f64; 2]>,
}

/// The most samples a preview plots.
pub const PREVIEW_SAMPLES: usize = 4000;

/// `POST /api/v1/recordings/preview`, as sent.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PreviewRecording {
    /// Which profile the recording is for.
    #[schema(value_type = String, example = "n2")]
    pub quantity: Quantity,
    /// The recording spec, as a scenario document gives it at `engine.n2_rpm` or
    /// `load.power_kw`.
    #[schema(value_type = RecordingSpec)]
    pub recording: Value,
    /// The 100 % N2 speed for a recording in %, rpm; the scenario's default if absent.
    pub n2_rated_rpm: Option<f64>,
}

/// A recording read as a scenario would read it, for a preview; problems at `recording.…`.
pub fn preview_recording(request: PreviewRecording) -> Result<RecordingPreview, Vec<FieldError>> {
    let rated = request
        .n2_rated_rpm
        .unwrap_or(recording::CFM56_3_RATED_N2_RPM);
    let recorded = read_recording(request.recording, request.quantity, rated)
        .map_err(|errors| under("recording", errors))?;
    Ok(RecordingPreview {
        samples: recording::thin(&recorded.samples, PREVIEW_SAMPLES),
        breakpoints: recorded.breakpoints,
        source: recorded.source,
    })
}

/// The default scenario as JSON: where it has an object, a document must too.
fn default_shape() -> &'static Value {
    static SHAPE: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    SHAPE.get_or_init(|| serde_json::to_value(Scenario::default()).expect("a scenario serialises"))
}

/// Every place where `document` has an array and `shape` an object. serde reads an array
/// as the struct's fields in order (`[10]` as `{"duration_s": 10}`), a meaning no author
/// of a JSON document means, so it is refused, as a duplicate key is.
fn arrays_for_objects(document: &Value, shape: &Value, path: &str, errors: &mut Vec<FieldError>) {
    match (document, shape) {
        (Value::Array(_), Value::Object(_)) => errors.push(FieldError::new(
            path,
            "must be an object of named fields, not an array",
        )),
        (Value::Object(fields), Value::Object(shape)) => {
            for (key, value) in fields {
                if let Some(shape) = shape.get(key) {
                    let path = if path.is_empty() {
                        key.clone()
                    } else {
                        format!("{path}.{key}")
                    };
                    arrays_for_objects(value, shape, &path, errors);
                }
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_duplicate_key_is_refused_at_any_depth_with_its_path() {
        let error = parse_json(br#"{"kp": 1, "kp": 2}"#).unwrap_err();
        assert!(
            error.to_string().starts_with(r#"duplicate key "kp" at kp"#),
            "{error}"
        );
        let nested = br#"{"a": [{"b": {"c": 1}}, {"b": {"c": 1, "c": 2}}]}"#;
        let error = parse_json(nested).unwrap_err();
        assert!(
            error
                .to_string()
                .starts_with(r#"duplicate key "c" at a[1].b.c"#),
            "{error}"
        );
    }

    #[test]
    fn an_array_where_the_scenario_has_an_object_is_refused_with_its_path() {
        // serde alone reads these positionally: `[10]` as a 10 s run.
        let positional = |document: Value| -> Vec<String> {
            scenario(document)
                .unwrap_err()
                .into_iter()
                .map(|e| e.field)
                .collect()
        };
        assert_eq!(positional(serde_json::json!([10])), [""]);
        assert_eq!(
            positional(serde_json::json!({ "duration_s": 1, "solver": [1e-5, 1e-3] })),
            ["solver"]
        );
        assert_eq!(
            positional(serde_json::json!({ "controller": { "pid": [1, 2, 3] } })),
            ["controller.pid"]
        );
        // Arrays where arrays belong, and objects, still read.
        let fine = serde_json::json!({ "duration_s": 1, "solver": { "step_s": 1e-5 },
            "engine": { "n2_rpm": [[0, 11000], [1, 11500]] } });
        assert!(scenario(fine).is_ok());
    }

    #[test]
    fn distinct_keys_parse_as_serde_json_parses_them() {
        let text = br#"{"a": [1, -2, 2.5, "x", null, true], "b": {"a": {}}, "c": []}"#;
        let expected: Value = serde_json::from_slice(text).unwrap();
        assert_eq!(parse_json(text).unwrap(), expected);
        // The same key in sibling objects is no duplicate.
        assert!(parse_json(br#"[{"a": 1}, {"a": 1}]"#).is_ok());
        assert!(parse_json(br#"{"a": 1} x"#).is_err());
    }

    #[test]
    fn an_integral_number_is_an_integer_however_it_is_written() {
        let value = parse_json(br#"{"days": 774.0, "nested": [3.0, -2.0]}"#).unwrap();
        let parsed: std::collections::BTreeMap<String, Value> = from_value(value).unwrap();
        assert_eq!(from_value::<u32>(parsed["days"].clone()), Ok(774));
        assert_eq!(
            from_value::<Vec<i64>>(parsed["nested"].clone()),
            Ok(vec![3, -2])
        );
        assert!(from_value::<u32>(serde_json::json!(774.5)).is_err());
        assert!(from_value::<u32>(serde_json::json!(1e300)).is_err());
        // A float field takes either, and -0.0 keeps its sign.
        assert_eq!(from_value::<f64>(serde_json::json!(2.0)), Ok(2.0));
        let negative_zero = from_value::<f64>(serde_json::json!(-0.0)).unwrap();
        assert!(negative_zero == 0.0 && negative_zero.is_sign_negative());
    }
}

#[cfg(test)]
pub(crate) mod mutations;
#[cfg(test)]
mod proptests;
