//! A member's scenario: the study's resolved base with the member's values set at their
//! paths, validated as any scenario is.

use serde_json::Value;
use sim_core::{Analysis, Checker, FieldError, ValidScenario};

use super::definition::{Base, Design, StudyPlan};
use super::design::{Expansion, Member};
use crate::jobs::admission::Limits;

/// Most member problems one answer lists; the rest are counted.
pub const MAX_REPORTED: usize = 200;

/// The base as a resolved document, every default filled in, so that every path a member
/// may set exists in it. An archived base is resolved by the archive first (the server's
/// to do); here it is refused.
pub fn base_document(base: &Base) -> Result<Value, Vec<FieldError>> {
    let valid = match base {
        Base::Document(document) => crate::input::scenario(document.clone()).map_err(|errors| {
            let mut c = Checker::new();
            c.at("base.scenario").extend(errors);
            c.into_result(()).unwrap_err()
        })?,
        Base::Preset(name) => sim_core::preset(name)
            .expect("a checked preset")
            .scenario
            .validate()?,
        Base::Archived { .. } => {
            return Err(vec![FieldError::new(
                "base.scenario_id",
                "an archived base is read from a server's archive; give the scenario itself",
            )]);
        }
    };
    Ok(resolved(&valid))
}

/// A validated scenario as a document.
pub fn resolved(valid: &ValidScenario) -> Value {
    serde_json::to_value(valid.scenario()).expect("a scenario serialises")
}

/// The scenario of one member: `values[i]` set at `columns[i]` (a `None` leaves the base's).
/// Errors are relative to the scenario (`hydraulics.leakage_coefficient`).
pub fn scenario(
    base: &Value,
    columns: &[String],
    values: &[Option<Value>],
) -> Result<ValidScenario, Vec<FieldError>> {
    let mut document = base.clone();
    let mut c = Checker::new();
    for (path, value) in columns.iter().zip(values) {
        if let Some(value) = value
            && let Err(message) = super::path::set(&mut document, path, value)
        {
            c.push(path, message);
        }
    }
    c.into_result(())?;
    crate::input::scenario(document)
}

/// [`scenario`], or why it does not validate, in words (a probe or member that fails).
pub fn runnable(
    base: &Value,
    columns: &[String],
    values: &[Option<Value>],
) -> Result<ValidScenario, String> {
    scenario(base, columns, values).map_err(|errors| {
        let problems: Vec<String> = errors.iter().map(ToString::to_string).collect();
        format!("invalid scenario: {}", problems.join("; "))
    })
}

/// Whether every path of the plan leads somewhere in the base: reported once, at the
/// parameter, rather than at every member.
pub fn check_paths(plan: &StudyPlan, base: &Value) -> Result<(), Vec<FieldError>> {
    let mut c = Checker::new();
    for (i, parameter) in plan.parameters.iter().enumerate() {
        if let Err(message) = super::path::get(base, &parameter.path) {
            c.push(&format!("parameters[{i}].path"), message);
        }
    }
    match &plan.design {
        Design::Boundary(spec) => {
            if let Err(message) = super::path::get(base, &spec.parameter) {
                c.push("design.parameter", message);
            }
            if let Some((path, _)) = &spec.across
                && let Err(message) = super::path::get(base, path)
            {
                c.push("design.across.path", message);
            }
        }
        Design::List(members) => {
            for (i, member) in members.iter().enumerate() {
                for path in member.keys() {
                    if let Err(message) = super::path::get(base, path) {
                        c.push(
                            &format!("design.members[{i}]"),
                            format!("{path}: {message}"),
                        );
                    }
                }
            }
        }
        _ => {}
    }
    c.into_result(())
}

/// Every member's scenario, validated and within the per-run limits; problems at
/// `members[i].<field>`, the first [`MAX_REPORTED`] of them listed.
pub fn check_members(
    base: &Value,
    expansion: &Expansion,
    limits: Option<&Limits>,
) -> Result<Vec<ValidScenario>, Vec<FieldError>> {
    let mut c = Checker::new();
    let mut failing = 0usize;
    let mut scenarios = Vec::with_capacity(expansion.members.len());
    for member in &expansion.members {
        match member_scenario(base, &expansion.columns, member, limits) {
            Ok(valid) => scenarios.push(valid),
            Err(errors) => {
                failing += 1;
                if c.error_count() < MAX_REPORTED {
                    c.at(&format!("members[{}]", member.index)).extend(errors);
                }
            }
        }
    }
    let listed = c.error_count();
    if failing > 0 && listed >= MAX_REPORTED {
        c.push(
            "members",
            format!("{failing} members fail in all; the first {listed} problems are listed"),
        );
    }
    c.into_result(scenarios)
}

fn member_scenario(
    base: &Value,
    columns: &[String],
    member: &Member,
    limits: Option<&Limits>,
) -> Result<ValidScenario, Vec<FieldError>> {
    let valid = scenario(base, columns, &member.values)?;
    if let Some(limits) = limits {
        limits.admit(&valid, Analysis::Transient)?;
    }
    Ok(valid)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::studies::definition::StudyDefinition;
    use crate::studies::design::expand;
    use serde_json::json;

    fn plan(parameters: Value, design: Value) -> StudyPlan {
        serde_json::from_value::<StudyDefinition>(json!({
            "name": "t", "base": {"preset": "test-stand"},
            "parameters": parameters, "design": design,
        }))
        .unwrap()
        .check()
        .unwrap()
    }

    #[test]
    fn members_that_fail_validation_are_named_with_their_field() {
        let plan = plan(
            json!([{"path": "hydraulics.leakage_coefficient", "values": [2e-12, -1.0, "x"]}]),
            json!({"kind": "grid"}),
        );
        let base = base_document(&plan.base).unwrap();
        check_paths(&plan, &base).unwrap();
        let errors = check_members(&base, &expand(&plan, 100).unwrap(), None).unwrap_err();
        let fields: Vec<&str> = errors.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(
            fields,
            [
                "members[1].hydraulics.leakage_coefficient",
                "members[2].hydraulics.leakage_coefficient"
            ]
        );
    }

    #[test]
    fn an_unknown_path_is_reported_once_at_its_parameter() {
        let plan = plan(
            json!([{"path": "hydraulics.leakage", "values": [1, 2]}]),
            json!({"kind": "grid"}),
        );
        let base = base_document(&plan.base).unwrap();
        let errors = check_paths(&plan, &base).unwrap_err();
        assert_eq!(errors.len(), 1);
        assert_eq!(errors[0].field, "parameters[0].path");
        assert!(
            errors[0].message.contains("leakage_coefficient"),
            "{errors:?}"
        );
    }

    #[test]
    fn a_member_sets_its_values_and_keeps_the_rest_of_the_base() {
        let plan = plan(
            json!([{"path": "controller.pid.kp", "values": [3e-6]}]),
            json!({"kind": "grid"}),
        );
        let base = base_document(&plan.base).unwrap();
        let scenarios = check_members(&base, &expand(&plan, 100).unwrap(), None).unwrap();
        let s = scenarios[0].scenario();
        let preset = sim_core::preset("test-stand").unwrap().scenario;
        assert_eq!(s.controller.pid.kp, 3e-6);
        assert_eq!(
            s.hydraulics.leakage_coefficient,
            preset.hydraulics.leakage_coefficient
        );
        assert_eq!(s.duration_s, preset.duration_s);
    }
}
