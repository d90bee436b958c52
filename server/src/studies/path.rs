//! Dotted paths into a scenario document: `hydraulics.leakage_coefficient`,
//! `controller.pid.kp`, `engine.n2_rpm` (a whole profile), `load.power_kw[3]` (one entry).

use serde_json::Value;

/// One step of a path: an object's field or a list's entry.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Step<'p> {
    Field(&'p str),
    Entry(usize),
}

/// The steps of `path`, or what is wrong with its spelling.
fn steps(path: &str) -> Result<Vec<Step<'_>>, String> {
    if path.is_empty() {
        return Err("empty: give a dotted path such as hydraulics.leakage_coefficient".into());
    }
    let mut steps = Vec::new();
    for part in path.split('.') {
        let (field, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
        if field.is_empty() {
            return Err(format!("{path:?} has an empty field name"));
        }
        steps.push(Step::Field(field));
        while !rest.is_empty() {
            let close = rest
                .find(']')
                .ok_or_else(|| format!("{path:?} opens a [ it does not close"))?;
            let index = rest[1..close]
                .parse::<usize>()
                .map_err(|_| format!("{path:?}: {:?} is not a list index", &rest[1..close]))?;
            steps.push(Step::Entry(index));
            rest = &rest[close + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return Err(format!("{path:?}: expected . or [ after ]"));
            }
        }
    }
    Ok(steps)
}

/// Where `path` leads in `document`, or why it leads nowhere (naming what is there).
fn locate<'d>(document: &'d mut Value, path: &str) -> Result<&'d mut Value, String> {
    let mut here = document;
    let mut walked = String::new();
    for step in steps(path)? {
        here = match (step, here) {
            (Step::Field(name), Value::Object(object)) => {
                if !object.contains_key(name) {
                    let known: Vec<&str> = object.keys().map(String::as_str).collect();
                    let under = if walked.is_empty() {
                        "the scenario".to_string()
                    } else {
                        walked.clone()
                    };
                    return Err(format!(
                        "{under} has no field {name:?}; it has {}",
                        known.join(", ")
                    ));
                }
                object.get_mut(name).expect("checked above")
            }
            (Step::Entry(index), Value::Array(list)) => {
                let len = list.len();
                list.get_mut(index).ok_or_else(|| {
                    format!("{walked} has {len} entries; [{index}] is beyond them")
                })?
            }
            (Step::Field(name), _) => {
                return Err(format!(
                    "{walked} is not an object; it has no field {name:?}"
                ));
            }
            (Step::Entry(index), _) => {
                return Err(format!("{walked} is not a list; it has no entry [{index}]"));
            }
        };
        match step {
            Step::Field(name) if walked.is_empty() => walked.push_str(name),
            Step::Field(name) => {
                walked.push('.');
                walked.push_str(name);
            }
            Step::Entry(index) => walked.push_str(&format!("[{index}]")),
        }
    }
    Ok(here)
}

/// The value at `path` in `document` (a resolved scenario, where every field exists).
pub fn get<'d>(document: &'d Value, path: &str) -> Result<&'d Value, String> {
    // `locate` needs a mutable walk for `set`; reading walks a copy of the same steps.
    let mut here = document;
    for step in steps(path)? {
        here = match (step, here) {
            (Step::Field(name), Value::Object(object)) => object.get(name),
            (Step::Entry(index), Value::Array(list)) => list.get(index),
            _ => None,
        }
        .ok_or_else(|| {
            // The mutable walk words the problem.
            let mut copy = document.clone();
            locate(&mut copy, path).err().unwrap_or_default()
        })?;
    }
    Ok(here)
}

/// Sets the value at `path` in `document`; the path must exist (a resolved scenario has
/// every field, so a path that does not exist is misspelt). A number set where the document
/// holds an integer is rounded to the nearest integer (`hydraulics.pistons` from a range).
pub fn set(document: &mut Value, path: &str, value: &Value) -> Result<(), String> {
    let slot = locate(document, path)?;
    *slot = match (&*slot, value.as_f64()) {
        (Value::Number(old), Some(x)) if (old.is_i64() || old.is_u64()) && x.is_finite() => {
            let rounded = x.round();
            if rounded >= 0.0 && rounded <= u64::MAX as f64 {
                Value::from(rounded as u64)
            } else if rounded >= i64::MIN as f64 && rounded <= i64::MAX as f64 {
                Value::from(rounded as i64)
            } else {
                value.clone()
            }
        }
        _ => value.clone(),
    };
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn document() -> Value {
        json!({
            "hydraulics": {"leakage_coefficient": 2e-12, "pistons": 9},
            "load": {"power_kw": [[0.0, 10.0], [5.0, 40.0]]},
        })
    }

    #[test]
    fn paths_read_and_write_fields_and_entries() {
        let mut d = document();
        set(&mut d, "hydraulics.leakage_coefficient", &json!(4e-12)).unwrap();
        set(&mut d, "load.power_kw[1][1]", &json!(60.0)).unwrap();
        set(&mut d, "hydraulics.pistons", &json!(7.2)).unwrap();
        assert_eq!(
            get(&d, "hydraulics.leakage_coefficient").unwrap(),
            &json!(4e-12)
        );
        assert_eq!(d["load"]["power_kw"], json!([[0.0, 10.0], [5.0, 60.0]]));
        assert_eq!(d["hydraulics"]["pistons"], json!(7));
        set(&mut d, "load.power_kw", &json!([[0.0, 1.0]])).unwrap();
        assert_eq!(get(&d, "load.power_kw[0]").unwrap(), &json!([0.0, 1.0]));
    }

    #[test]
    fn a_path_that_leads_nowhere_says_what_is_there() {
        let mut d = document();
        let e = set(&mut d, "hydraulics.leakge", &json!(1)).unwrap_err();
        assert!(e.contains("hydraulics has no field \"leakge\""), "{e}");
        assert!(e.contains("leakage_coefficient, pistons"), "{e}");
        let e = get(&d, "load.power_kw[7]").unwrap_err();
        assert!(e.contains("2 entries"), "{e}");
        let e = get(&d, "hydraulics.pistons.x").unwrap_err();
        assert!(e.contains("hydraulics.pistons is not an object"), "{e}");
        for bad in ["", ".a", "a..b", "a.[0]", "a[", "a[x]", "a[1]b"] {
            assert!(steps(bad).is_err(), "{bad:?} should not parse");
        }
        assert_eq!(d, document(), "a failed set changes nothing");
    }
}
