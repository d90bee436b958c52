//! A study as it is sent (`POST /api/v1/studies`, `csdlab study FILE`) and as it is
//! checked: the base scenario, the parameters that vary, the design, what to keep.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use sim_core::validate::under;
use sim_core::{Checker, FieldError};
use utoipa::ToSchema;

/// Longest study name, characters.
pub const MAX_NAME_CHARS: usize = 200;
/// Most parameters one study varies (the Sobol sequence has 256 dimensions).
pub const MAX_PARAMETERS: usize = 64;
/// Most explicit values one parameter lists.
pub const MAX_VALUES: usize = 10_000;

/// A study definition, as sent.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({
    "name": "leakage × gain",
    "base": {"scenario": {"duration_s": 0.5}},
    "parameters": [
        {"path": "hydraulics.leakage_coefficient", "range": [2e-12, 8e-12], "steps": 2},
        {"path": "controller.pid.kp", "values": [1e-6, 2e-6]}
    ],
    "design": {"kind": "grid"}
}))]
pub struct StudyDefinition {
    /// A name for lists, up to 200 characters.
    pub name: String,
    pub base: BaseSpec,
    /// Only `transient`: a study judges its members' verdicts.
    #[serde(default)]
    #[schema(value_type = Option<String>, example = "transient")]
    pub analysis: sim_core::Analysis,
    #[serde(default)]
    pub parameters: Vec<ParameterSpec>,
    pub design: DesignSpec,
    #[serde(default)]
    pub keep_traces: KeepTraces,
}

/// The scenario every member starts from: exactly one of the three.
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BaseSpec {
    /// A scenario document (partial: defaults fill the rest).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<sim_core::Scenario>)]
    pub scenario: Option<Value>,
    /// An archived scenario.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scenario_id: Option<String>,
    /// Its version; the latest if absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub version: Option<i64>,
    /// A preset by name (`GET /api/v1/presets`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
}

/// One parameter, as sent: a path and exactly one of `values`, `range` or `distribution`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ParameterSpec {
    /// A dotted path into the scenario: `hydraulics.leakage_coefficient`,
    /// `controller.pid.kp`, `engine.n2_rpm` (a whole profile), `load.power_kw[2]`.
    pub path: String,
    /// Explicit values: any JSON the path accepts.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Vec<Object>>)]
    pub values: Option<Vec<Value>>,
    /// `[low, high]`: `steps` points for a grid, the interval sampled by the other designs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub range: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale: Option<Scale>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distribution: Option<Distribution>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    #[default]
    Linear,
    Log,
}

/// A probability distribution for sampled designs, truncated to `[low, high]` when given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Distribution {
    Uniform {
        low: f64,
        high: f64,
    },
    Normal {
        mean: f64,
        std: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        low: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        high: Option<f64>,
    },
    /// ln X is normal: `median` = e^μ, `sigma` = σ of ln X.
    Lognormal {
        median: f64,
        sigma: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        low: Option<f64>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        high: Option<f64>,
    },
}

/// How the members are chosen.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum DesignSpec {
    /// Every combination of the parameters' values (full factorial).
    Grid,
    /// Independent draws.
    Random { samples: u32, seed: u64 },
    /// Latin hypercube: each parameter's range cut into `samples` strata, one draw each.
    Lhs { samples: u32, seed: u64 },
    /// An Owen-scrambled Sobol sequence; a larger set contains the smaller.
    Sobol {
        samples: u32,
        #[serde(default)]
        seed: u32,
    },
    /// Explicit members, each an object of path → value.
    List {
        #[schema(value_type = Vec<Object>)]
        members: Vec<Map<String, Value>>,
    },
    /// Where `verdict` flips along `parameter` in `range`, to `tolerance`.
    Boundary {
        parameter: String,
        range: [f64; 2],
        verdict: String,
        tolerance: Tolerance,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        across: Option<Across>,
        /// Probes per round; by default the number of workers that run the study.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        probes: Option<u32>,
    },
}

/// How narrow a boundary's bracket must become: exactly one of the two.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    /// Bracket width over the larger of its ends' magnitudes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative: Option<f64>,
    /// Bracket width in the parameter's unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub absolute: Option<f64>,
}

/// A second parameter: one boundary for each of its values.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Across {
    pub path: String,
    #[schema(value_type = Vec<Object>)]
    pub values: Vec<Value>,
}

/// Which members keep their trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum KeepTraces {
    None,
    /// Members that failed to run or failed a verdict.
    #[default]
    Failed,
    All,
}

/// Where a study's base comes from, checked.
#[derive(Debug, Clone, PartialEq)]
pub enum Base {
    Document(Value),
    Archived {
        scenario_id: String,
        version: Option<i64>,
    },
    Preset(String),
}

/// What one parameter may take, checked.
#[derive(Debug, Clone, PartialEq)]
pub enum Domain {
    Values(Vec<Value>),
    Range {
        low: f64,
        high: f64,
        steps: Option<u32>,
        scale: Scale,
    },
    Distribution(Distribution),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    pub path: String,
    pub domain: Domain,
}

/// The design, checked.
#[derive(Debug, Clone, PartialEq)]
pub enum Design {
    Grid,
    Random { samples: u32, seed: u64 },
    Lhs { samples: u32, seed: u64 },
    Sobol { samples: u32, seed: u32 },
    List(Vec<Map<String, Value>>),
    Boundary(BoundarySpec),
}

#[derive(Debug, Clone, PartialEq)]
pub struct BoundarySpec {
    pub parameter: String,
    pub low: f64,
    pub high: f64,
    pub verdict: String,
    pub tolerance: Bound,
    pub across: Option<(String, Vec<Value>)>,
    pub probes: Option<u32>,
}

/// A bracket narrow enough: relative to its ends, or absolute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    Relative(f64),
    Absolute(f64),
}

/// A study definition, checked in shape (paths and members are checked against the base
/// when the members are expanded).
#[derive(Debug, Clone, PartialEq)]
pub struct StudyPlan {
    pub name: String,
    pub base: Base,
    pub parameters: Vec<Parameter>,
    pub design: Design,
    pub keep_traces: KeepTraces,
}

impl StudyDefinition {
    /// The plan, or every problem with the definition, each at its path.
    pub fn check(self) -> Result<StudyPlan, Vec<FieldError>> {
        let mut c = Checker::new();
        crate::text::check_line(&mut c, "name", &self.name, MAX_NAME_CHARS);
        if self.name.trim().is_empty() {
            c.push("name", "required: a name for the study");
        }
        if self.analysis != sim_core::Analysis::Transient {
            c.push(
                "analysis",
                "a study judges its members' verdicts, which transient runs have; use transient",
            );
        }
        let base = check_base(&mut c, self.base);
        if self.parameters.len() > MAX_PARAMETERS {
            c.push(
                "parameters",
                format!(
                    "{} parameters; at most {MAX_PARAMETERS}",
                    self.parameters.len()
                ),
            );
        }
        if let Some(Base::Document(document)) = &base {
            check_against_recordings(&mut c, document, &self.parameters);
        }
        let parameters: Vec<Parameter> = self
            .parameters
            .into_iter()
            .enumerate()
            .filter_map(|(i, spec)| check_parameter(&mut c, &format!("parameters[{i}]"), spec))
            .collect();
        let design = check_design(&mut c, self.design, &parameters);
        let plan = base.zip(design).map(|(base, design)| StudyPlan {
            name: self.name,
            base,
            parameters,
            design,
            keep_traces: self.keep_traces,
        });
        c.into_result(plan)
            .map(|plan| plan.expect("a plan when nothing was reported"))
    }
}

/// A parameter the base's recordings make meaningless: the base's N2 recording in % was
/// read at the rated speed it had when the study was defined, so varying
/// `engine.n2_rated_rpm` would change nothing; and a recording's source is a record of
/// where its breakpoints came from, not an input.
fn check_against_recordings(c: &mut Checker, base: &Value, parameters: &[ParameterSpec]) {
    let n2_in_percent = base.pointer("/engine/n2_source/unit") == Some(&Value::from("%"));
    for (i, spec) in parameters.iter().enumerate() {
        let field = format!("parameters[{i}].path");
        if n2_in_percent && spec.path == "engine.n2_rated_rpm" {
            c.push(
                &field,
                "the base's N2 recording in % was read into rpm once, when the study was \
                 defined: a different engine.n2_rated_rpm would not change it; vary \
                 engine.n2_rpm over recordings read at each speed instead",
            );
        }
        if ["engine.n2_source", "load.power_source"]
            .iter()
            .any(|source| spec.path == *source || spec.path.starts_with(&format!("{source}.")))
        {
            c.push(
                &field,
                "a recording's source records where a profile came from; it is not an input",
            );
        }
    }
}

/// A definition's base document with its recordings read into breakpoints and their
/// sources, so that what is stored holds no recording's text (a no-op without one).
pub fn read_base_recordings(definition: &mut Value) -> Result<(), Vec<FieldError>> {
    let Some(base) = definition
        .pointer_mut("/base/scenario")
        .filter(|base| base.is_object())
    else {
        return Ok(());
    };
    crate::input::read_recordings(base).map_err(|errors| under("base.scenario", errors))
}

fn check_base(c: &mut Checker, base: BaseSpec) -> Option<Base> {
    let given = [
        base.scenario.is_some(),
        base.scenario_id.is_some(),
        base.preset.is_some(),
    ];
    if given.iter().filter(|&&g| g).count() != 1 {
        c.push(
            "base",
            "give exactly one of scenario, scenario_id (with an optional version) or preset",
        );
        return None;
    }
    if base.version.is_some() && base.scenario_id.is_none() {
        c.push("base.version", "only with scenario_id");
        return None;
    }
    if let Some(mut document) = base.scenario {
        if !document.is_object() {
            c.push("base.scenario", "must be a scenario object");
            return None;
        }
        // A recording in the base is read once, not once per member: the members (and
        // the stored study) start from its breakpoints and their source.
        if let Err(errors) = crate::input::read_recordings(&mut document) {
            c.at("base.scenario").extend(errors);
            return None;
        }
        return Some(Base::Document(document));
    }
    if let Some(scenario_id) = base.scenario_id {
        return Some(Base::Archived {
            scenario_id,
            version: base.version,
        });
    }
    let name = base.preset.expect("one of the three");
    if sim_core::preset(&name).is_none() {
        let known: Vec<&str> = sim_core::presets().iter().map(|p| p.name).collect();
        c.push(
            "base.preset",
            format!("unknown preset {name:?}; known: {}", known.join(", ")),
        );
        return None;
    }
    Some(Base::Preset(name))
}

fn check_parameter(c: &mut Checker, at: &str, spec: ParameterSpec) -> Option<Parameter> {
    let mut s = c.at(at);
    let given = [
        spec.values.is_some(),
        spec.range.is_some(),
        spec.distribution.is_some(),
    ];
    if given.iter().filter(|&&g| g).count() != 1 {
        s.push("", "give exactly one of values, range or distribution");
        return None;
    }
    if spec.range.is_none() && (spec.steps.is_some() || spec.scale.is_some()) {
        s.push("steps", "steps and scale go with a range");
        return None;
    }
    let domain = if let Some(values) = spec.values {
        if values.is_empty() || values.len() > MAX_VALUES {
            s.push("values", format!("give 1 to {MAX_VALUES} values"));
            return None;
        }
        Domain::Values(values)
    } else if let Some([low, high]) = spec.range {
        let scale = spec.scale.unwrap_or_default();
        check_interval(&mut s, "range", low, high)?;
        if scale == Scale::Log && low <= 0.0 {
            s.push("range", "a log scale needs a positive range");
            return None;
        }
        if let Some(steps) = spec.steps
            && !(1..=MAX_VALUES as u32).contains(&steps)
        {
            s.push("steps", format!("1 to {MAX_VALUES}"));
            return None;
        }
        Domain::Range {
            low,
            high,
            steps: spec.steps,
            scale,
        }
    } else {
        let distribution = spec.distribution.expect("one of the three");
        check_distribution(&mut s, distribution)?;
        Domain::Distribution(distribution)
    };
    Some(Parameter {
        path: spec.path,
        domain,
    })
}

/// `low < high`, both finite (a one-point range is a value, not a range).
fn check_interval(s: &mut Checker, field: &str, low: f64, high: f64) -> Option<()> {
    if !(low.is_finite() && high.is_finite() && low < high) {
        s.push(field, "[low, high] with finite low < high");
        return None;
    }
    Some(())
}

fn check_distribution(s: &mut Checker, distribution: Distribution) -> Option<()> {
    let mut s = s.at("distribution");
    let (low, high) = match distribution {
        Distribution::Uniform { low, high } => {
            check_interval(&mut s, "", low, high)?;
            return Some(());
        }
        Distribution::Normal {
            mean,
            std,
            low,
            high,
        } => {
            if !mean.is_finite() {
                s.push("mean", "must be finite");
                return None;
            }
            if !(std.is_finite() && std > 0.0) {
                s.push("std", "must be positive");
                return None;
            }
            (low, high)
        }
        Distribution::Lognormal {
            median,
            sigma,
            low,
            high,
        } => {
            if !(median.is_finite() && median > 0.0) {
                s.push("median", "must be positive");
                return None;
            }
            if !(sigma.is_finite() && sigma > 0.0) {
                s.push("sigma", "must be positive");
                return None;
            }
            (low, high)
        }
    };
    let low_at = low.unwrap_or(f64::MIN);
    let high_at = high.unwrap_or(f64::MAX);
    if low_at >= high_at
        || low.is_some_and(|l| !l.is_finite())
        || high.is_some_and(|h| !h.is_finite())
    {
        s.push("low", "finite bounds with low < high");
        return None;
    }
    Some(())
}

fn check_design(c: &mut Checker, design: DesignSpec, parameters: &[Parameter]) -> Option<Design> {
    let mut s = c.at("design");
    let discrete = |s: &mut Checker| {
        let mut fine = true;
        for (i, p) in parameters.iter().enumerate() {
            let ok = match &p.domain {
                Domain::Values(_) => true,
                Domain::Range { steps, .. } => steps.is_some(),
                Domain::Distribution(_) => false,
            };
            if !ok {
                s.push(
                    &format!("parameters[{i}]"),
                    "a grid takes values, or a range with steps; a distribution is sampled by \
                     the random, lhs and sobol designs",
                );
                fine = false;
            }
        }
        fine
    };
    let samples_ok = |s: &mut Checker, samples: u32, max: u32| {
        if !(1..=max).contains(&samples) {
            s.push("samples", format!("1 to {max}"));
            return false;
        }
        true
    };
    let need_parameters = |s: &mut Checker| {
        if parameters.is_empty() {
            s.push(
                "kind",
                "this design varies the parameters; give at least one",
            );
            return false;
        }
        true
    };
    match design {
        DesignSpec::Grid => (need_parameters(&mut s) && discrete(&mut s)).then_some(Design::Grid),
        DesignSpec::Random { samples, seed } => (need_parameters(&mut s)
            && samples_ok(&mut s, samples, u32::MAX))
        .then_some(Design::Random { samples, seed }),
        DesignSpec::Lhs { samples, seed } => (need_parameters(&mut s)
            && samples_ok(&mut s, samples, u32::MAX))
        .then_some(Design::Lhs { samples, seed }),
        DesignSpec::Sobol { samples, seed } => (need_parameters(&mut s)
            && samples_ok(&mut s, samples, 1 << 16))
        .then_some(Design::Sobol { samples, seed }),
        DesignSpec::List { members } => {
            if !parameters.is_empty() {
                s.push(
                    "members",
                    "a list design gives each member's values itself; leave parameters empty",
                );
                return None;
            }
            if members.is_empty() {
                s.push("members", "give at least one member");
                return None;
            }
            Some(Design::List(members))
        }
        DesignSpec::Boundary {
            parameter,
            range: [low, high],
            verdict,
            tolerance,
            across,
            probes,
        } => {
            if !parameters.is_empty() {
                s.push(
                    "parameter",
                    "a boundary search varies design.parameter (and design.across); leave \
                     parameters empty",
                );
                return None;
            }
            check_interval(&mut s, "range", low, high)?;
            if !sim_core::VERDICT_NAMES.contains(&verdict.as_str()) {
                s.push(
                    "verdict",
                    format!(
                        "unknown verdict {verdict:?}; known: {}",
                        sim_core::VERDICT_NAMES.join(", ")
                    ),
                );
                return None;
            }
            let tolerance = match tolerance {
                Tolerance {
                    relative: Some(r),
                    absolute: None,
                } if r.is_finite() && r > 0.0 && r < 1.0 => Bound::Relative(r),
                Tolerance {
                    relative: None,
                    absolute: Some(a),
                } if a.is_finite() && a > 0.0 => Bound::Absolute(a),
                _ => {
                    s.push(
                        "tolerance",
                        "exactly one of relative (between 0 and 1) or absolute (positive)",
                    );
                    return None;
                }
            };
            if let Some(probes) = probes
                && !(1..=64).contains(&probes)
            {
                s.push("probes", "1 to 64 probes a round");
                return None;
            }
            let across = match across {
                Some(Across { path, values }) if values.is_empty() => {
                    s.push(
                        "across.values",
                        format!("give 1 to {MAX_VALUES} values for {path}"),
                    );
                    return None;
                }
                Some(Across { path, .. }) if path == parameter => {
                    s.push("across.path", "must differ from the parameter searched");
                    return None;
                }
                Some(Across { path, values }) => Some((path, values)),
                None => None,
            };
            Some(Design::Boundary(BoundarySpec {
                parameter,
                low,
                high,
                verdict,
                tolerance,
                across,
                probes,
            }))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn definition(value: Value) -> Result<StudyPlan, Vec<FieldError>> {
        serde_json::from_value::<StudyDefinition>(value)
            .expect("the shape parses")
            .check()
    }

    #[test]
    fn a_grid_over_two_parameters_checks() {
        let plan = definition(json!({
            "name": "wear",
            "base": {"preset": "test-stand"},
            "parameters": [
                {"path": "hydraulics.leakage_coefficient", "range": [2e-12, 8e-12], "steps": 3},
                {"path": "controller.pid.kp", "values": [1e-6, 2e-6, 3e-6, 4e-6]},
            ],
            "design": {"kind": "grid"},
        }))
        .unwrap();
        assert_eq!(plan.base, Base::Preset("test-stand".into()));
        assert_eq!(plan.keep_traces, KeepTraces::Failed);
        assert_eq!(plan.parameters.len(), 2);
    }

    #[test]
    fn every_problem_is_named_at_its_path() {
        let errors = definition(json!({
            "name": "",
            "base": {"preset": "nope"},
            "analysis": "characteristic",
            "parameters": [
                {"path": "a", "range": [2.0, 1.0]},
                {"path": "b", "distribution": {"kind": "normal", "mean": 0.0, "std": -1.0}},
                {"path": "c", "values": [1], "range": [0.0, 1.0]},
            ],
            "design": {"kind": "grid"},
        }))
        .unwrap_err();
        let fields: Vec<&str> = errors.iter().map(|e| e.field.as_str()).collect();
        for field in [
            "name",
            "analysis",
            "base.preset",
            "parameters[0].range",
            "parameters[1].distribution.std",
            "parameters[2]",
        ] {
            assert!(fields.contains(&field), "{field} not in {fields:?}");
        }
    }

    #[test]
    fn a_grid_refuses_a_distribution_and_a_boundary_checks_its_verdict() {
        let errors = definition(json!({
            "name": "x", "base": {"preset": "test-stand"},
            "parameters": [{"path": "a", "distribution": {"kind": "uniform", "low": 0, "high": 1}}],
            "design": {"kind": "grid"},
        }))
        .unwrap_err();
        assert_eq!(errors[0].field, "design.parameters[0]");
        let errors = definition(json!({
            "name": "x", "base": {"preset": "test-stand"},
            "design": {"kind": "boundary", "parameter": "hydraulics.leakage_coefficient",
                       "range": [1e-12, 1e-10], "verdict": "csd_acceptanc",
                       "tolerance": {"relative": 0.01}},
        }))
        .unwrap_err();
        assert_eq!(errors[0].field, "design.verdict");
        assert!(errors[0].message.contains("csd_acceptance"));
    }
}
