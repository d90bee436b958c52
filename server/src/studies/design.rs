//! Members from a design: each parameter's domain sampled at points of the unit cube
//! (grid points, independent draws, a Latin hypercube, a Sobol sequence) or listed.
//!
//! A sampled design draws one `u` in (0, 1) per member and parameter and maps it through
//! the parameter's quantile function: a discrete domain (values, or a range with steps) by
//! index, a continuous range linearly or in log, a distribution by its inverse CDF,
//! truncated to its bounds. So a Latin hypercube stratifies distributions too.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use sim_core::FieldError;
use statrs::distribution::{ContinuousCDF, LogNormal, Normal};

use super::definition::{Design, Distribution, Domain, Parameter, Scale, StudyPlan};

/// One member: its index and, for each of the study's columns, the value it sets (`None`:
/// a list member that leaves that path as the base has it).
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    pub index: u32,
    pub values: Vec<Option<Value>>,
}

/// The paths a study sets (its table's parameter columns) and its members.
#[derive(Debug, Clone, PartialEq)]
pub struct Expansion {
    pub columns: Vec<String>,
    pub members: Vec<Member>,
}

/// Every member of a non-boundary design, in order; or why there would be too many.
pub fn expand(plan: &StudyPlan, max_members: u32) -> Result<Expansion, Vec<FieldError>> {
    let columns: Vec<String> = plan.parameters.iter().map(|p| p.path.clone()).collect();
    let too_many = |count: u128| {
        vec![FieldError::new(
            "design",
            format!("{count} members; this server runs at most {max_members} in one study"),
        )]
    };
    let rows: Vec<Vec<Option<Value>>> = match &plan.design {
        Design::Grid => {
            let axes: Vec<Vec<Value>> = plan.parameters.iter().map(grid_axis).collect();
            let count = axes.iter().map(|a| a.len() as u128).product::<u128>();
            if count > max_members as u128 {
                return Err(too_many(count));
            }
            grid(&axes)
        }
        Design::Random { samples, .. }
        | Design::Lhs { samples, .. }
        | Design::Sobol { samples, .. }
            if *samples > max_members =>
        {
            return Err(too_many(*samples as u128));
        }
        Design::Random { samples, seed } => map_points(
            &plan.parameters,
            random(*samples, plan.parameters.len(), *seed),
        ),
        Design::Lhs { samples, seed } => map_points(
            &plan.parameters,
            lhs(*samples, plan.parameters.len(), *seed),
        ),
        Design::Sobol { samples, seed } => map_points(
            &plan.parameters,
            sobol(*samples, plan.parameters.len(), *seed),
        ),
        Design::List(members) => {
            if members.len() > max_members as usize {
                return Err(too_many(members.len() as u128));
            }
            let mut columns: Vec<String> = Vec::new();
            for member in members {
                for path in member.keys() {
                    if !columns.contains(path) {
                        columns.push(path.clone());
                    }
                }
            }
            let members = members
                .iter()
                .enumerate()
                .map(|(index, member)| Member {
                    index: index as u32,
                    values: columns.iter().map(|c| member.get(c).cloned()).collect(),
                })
                .collect();
            return Ok(Expansion { columns, members });
        }
        Design::Boundary(_) => {
            unreachable!("a boundary study's members come from its search, round by round")
        }
    };
    let members = rows
        .into_iter()
        .enumerate()
        .map(|(index, values)| Member {
            index: index as u32,
            values,
        })
        .collect();
    Ok(Expansion { columns, members })
}

/// The points a grid takes along one parameter (a checked plan's grid parameters are
/// discrete).
fn grid_axis(parameter: &Parameter) -> Vec<Value> {
    match &parameter.domain {
        Domain::Values(values) => values.clone(),
        Domain::Range {
            low,
            high,
            steps: Some(steps),
            scale,
        } => (0..*steps)
            .map(|k| Value::from(range_point(*low, *high, *scale, k, *steps)))
            .collect(),
        _ => unreachable!("a checked grid has only discrete parameters"),
    }
}

/// Point `k` of `steps` from `low` to `high`, both ends exact.
fn range_point(low: f64, high: f64, scale: Scale, k: u32, steps: u32) -> f64 {
    if steps == 1 || k == 0 {
        return low;
    }
    if k == steps - 1 {
        return high;
    }
    let fraction = k as f64 / (steps - 1) as f64;
    // Weighted ends rather than low + step × k: the midpoint of 2e-12 and 8e-12 is 5e-12,
    // not 5.0000000000000005e-12.
    match scale {
        Scale::Linear => low * (1.0 - fraction) + high * fraction,
        Scale::Log => (low.ln() * (1.0 - fraction) + high.ln() * fraction).exp(),
    }
}

/// The full factorial, the first parameter varying slowest.
fn grid(axes: &[Vec<Value>]) -> Vec<Vec<Option<Value>>> {
    let mut rows: Vec<Vec<Option<Value>>> = vec![Vec::new()];
    for axis in axes {
        rows = rows
            .into_iter()
            .flat_map(|row| {
                axis.iter().map(move |value| {
                    let mut row = row.clone();
                    row.push(Some(value.clone()));
                    row
                })
            })
            .collect();
    }
    rows
}

/// `x` in [0, 1), a multiple of 2⁻⁵³ as `Rng::random` gives, moved half a step into (0, 1):
/// every quantile function is finite there.
fn open(x: f64) -> f64 {
    x + f64::EPSILON / 4.0
}

/// Independent uniform draws, member after member, parameter after parameter.
fn random(samples: u32, dimensions: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..samples)
        .map(|_| (0..dimensions).map(|_| open(rng.random::<f64>())).collect())
        .collect()
}

/// A Latin hypercube: along each parameter the members take one point in each of
/// `samples` equal strata, in a random order; each point uniform within its stratum.
fn lhs(samples: u32, dimensions: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = samples as usize;
    let strata: Vec<Vec<usize>> = (0..dimensions)
        .map(|_| {
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut rng);
            order
        })
        .collect();
    (0..n)
        .map(|i| {
            (0..dimensions)
                .map(|j| (strata[j][i] as f64 + open(rng.random::<f64>())) / n as f64)
                .collect()
        })
        .collect()
}

/// The first `samples` points of the Owen-scrambled Sobol sequence: a point depends only
/// on its index, so a larger set contains the smaller. The f32 points are multiples of
/// 2⁻²⁴, moved half a step into (0, 1).
fn sobol(samples: u32, dimensions: usize, seed: u32) -> Vec<Vec<f64>> {
    (0..samples)
        .map(|i| {
            (0..dimensions)
                .map(|j| sobol_burley::sample(i, j as u32, seed) as f64 + 2f64.powi(-25))
                .collect()
        })
        .collect()
}

fn map_points(parameters: &[Parameter], points: Vec<Vec<f64>>) -> Vec<Vec<Option<Value>>> {
    points
        .into_iter()
        .map(|u| {
            parameters
                .iter()
                .zip(u)
                .map(|(p, u)| Some(quantile(&p.domain, u)))
                .collect()
        })
        .collect()
}

/// The value at probability `u` in (0, 1) of a domain.
pub fn quantile(domain: &Domain, u: f64) -> Value {
    let pick = |count: usize| ((u * count as f64) as usize).min(count - 1);
    match domain {
        Domain::Values(values) => values[pick(values.len())].clone(),
        Domain::Range {
            low,
            high,
            steps: Some(steps),
            scale,
        } => Value::from(range_point(
            *low,
            *high,
            *scale,
            pick(*steps as usize) as u32,
            *steps,
        )),
        Domain::Range {
            low, high, scale, ..
        } => Value::from(match scale {
            Scale::Linear => low + (high - low) * u,
            Scale::Log => (low.ln() + (high.ln() - low.ln()) * u).exp(),
        }),
        Domain::Distribution(d) => Value::from(distribution_quantile(d, u)),
    }
}

/// The inverse CDF of the distribution truncated to its bounds.
fn distribution_quantile(distribution: &Distribution, u: f64) -> f64 {
    fn truncated(
        d: &impl ContinuousCDF<f64, f64>,
        low: Option<f64>,
        high: Option<f64>,
        u: f64,
    ) -> f64 {
        let p_low = low.map_or(0.0, |l| d.cdf(l));
        let p_high = high.map_or(1.0, |h| d.cdf(h));
        let x = d.inverse_cdf(p_low + (p_high - p_low) * u);
        x.clamp(low.unwrap_or(f64::MIN), high.unwrap_or(f64::MAX))
    }
    match *distribution {
        Distribution::Uniform { low, high } => low + (high - low) * u,
        Distribution::Normal {
            mean,
            std,
            low,
            high,
        } => truncated(
            &Normal::new(mean, std).expect("a checked normal"),
            low,
            high,
            u,
        ),
        Distribution::Lognormal {
            median,
            sigma,
            low,
            high,
        } => truncated(
            &LogNormal::new(median.ln(), sigma).expect("a checked lognormal"),
            low,
            high,
            u,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::studies::definition::StudyDefinition;
    use serde_json::json;

    fn plan(design: Value, parameters: Value) -> StudyPlan {
        serde_json::from_value::<StudyDefinition>(json!({
            "name": "t", "base": {"preset": "test-stand"},
            "parameters": parameters, "design": design,
        }))
        .unwrap()
        .check()
        .unwrap()
    }

    fn two_parameters() -> Value {
        json!([
            {"path": "hydraulics.leakage_coefficient", "range": [2e-12, 8e-12], "steps": 3},
            {"path": "controller.pid.kp", "values": [1e-6, 2e-6, 3e-6, 4e-6]},
        ])
    }

    #[test]
    fn a_grid_is_the_full_factorial_first_parameter_slowest() {
        let e = expand(&plan(json!({"kind": "grid"}), two_parameters()), 10_000).unwrap();
        assert_eq!(
            e.columns,
            ["hydraulics.leakage_coefficient", "controller.pid.kp"]
        );
        assert_eq!(e.members.len(), 12);
        assert_eq!(e.members[0].values, [Some(json!(2e-12)), Some(json!(1e-6))]);
        assert_eq!(e.members[5].values, [Some(json!(5e-12)), Some(json!(2e-6))]);
        assert_eq!(
            e.members[11].values,
            [Some(json!(8e-12)), Some(json!(4e-6))]
        );
        let too_many = expand(&plan(json!({"kind": "grid"}), two_parameters()), 11).unwrap_err();
        assert!(too_many[0].message.contains("12 members"), "{too_many:?}");
    }

    #[test]
    fn log_ranges_end_exactly_at_their_bounds() {
        let axis: Vec<f64> = (0..5)
            .map(|k| range_point(1e-13, 1e-9, Scale::Log, k, 5))
            .collect();
        assert_eq!(axis[0], 1e-13);
        assert_eq!(axis[4], 1e-9);
        for (k, x) in axis.iter().enumerate() {
            let exact = 10f64.powi(-13 + k as i32);
            assert!((x / exact - 1.0).abs() < 1e-12, "{x} against {exact}");
        }
    }

    fn continuous() -> Value {
        json!([
            {"path": "a", "range": [0.0, 1.0]},
            {"path": "b", "distribution": {"kind": "normal", "mean": 10.0, "std": 2.0,
                                           "low": 6.0, "high": 14.0}},
        ])
    }

    fn numbers(e: &Expansion, column: usize) -> Vec<f64> {
        e.members
            .iter()
            .map(|m| m.values[column].as_ref().unwrap().as_f64().unwrap())
            .collect()
    }

    #[test]
    fn seeded_designs_are_the_same_on_every_run_and_differ_by_seed() {
        for kind in ["random", "lhs"] {
            let a = expand(
                &plan(
                    json!({"kind": kind, "samples": 50, "seed": 7}),
                    continuous(),
                ),
                10_000,
            )
            .unwrap();
            let b = expand(
                &plan(
                    json!({"kind": kind, "samples": 50, "seed": 7}),
                    continuous(),
                ),
                10_000,
            )
            .unwrap();
            let c = expand(
                &plan(
                    json!({"kind": kind, "samples": 50, "seed": 8}),
                    continuous(),
                ),
                10_000,
            )
            .unwrap();
            assert_eq!(a, b, "{kind}");
            assert_ne!(a, c, "{kind}");
            let b_values = numbers(&a, 1);
            assert!(
                b_values.iter().all(|x| (6.0..=14.0).contains(x)),
                "{kind}: truncated"
            );
        }
    }

    #[test]
    fn a_latin_hypercube_puts_one_member_in_every_stratum() {
        let n = 40;
        let e = expand(
            &plan(
                json!({"kind": "lhs", "samples": n, "seed": 3}),
                continuous(),
            ),
            10_000,
        )
        .unwrap();
        let mut strata: Vec<usize> = numbers(&e, 0)
            .iter()
            .map(|x| (x * n as f64) as usize)
            .collect();
        strata.sort();
        assert_eq!(strata, (0..n).collect::<Vec<_>>());
        // The normal's strata are its quantiles: one member between consecutive ones.
        let normal = Normal::new(10.0, 2.0).unwrap();
        let (lo, hi) = (normal.cdf(6.0), normal.cdf(14.0));
        let mut strata: Vec<usize> = numbers(&e, 1)
            .iter()
            .map(|x| (((normal.cdf(*x) - lo) / (hi - lo)) * n as f64) as usize)
            .collect();
        strata.sort();
        assert_eq!(strata, (0..n).collect::<Vec<_>>());
    }

    #[test]
    fn a_larger_sobol_set_contains_the_smaller() {
        let small = expand(
            &plan(json!({"kind": "sobol", "samples": 64}), continuous()),
            10_000,
        )
        .unwrap();
        let large = expand(
            &plan(json!({"kind": "sobol", "samples": 128}), continuous()),
            10_000,
        )
        .unwrap();
        assert_eq!(small.members[..], large.members[..64]);
        // Sobol points are stratified: in 64 points each eighth of [0, 1) holds 8.
        let mut counts = [0; 8];
        numbers(&small, 0)
            .iter()
            .for_each(|x| counts[(x * 8.0) as usize] += 1);
        assert_eq!(counts, [8; 8]);
    }

    #[test]
    fn list_members_set_only_what_they_name() {
        let e = expand(
            &plan(
                json!({"kind": "list", "members": [{"a": 1}, {"b": [0, 1], "a": 2}, {}]}),
                json!([]),
            ),
            10_000,
        )
        .unwrap();
        assert_eq!(e.columns, ["a", "b"]);
        assert_eq!(e.members[1].values, [Some(json!(2)), Some(json!([0, 1]))]);
        assert_eq!(e.members[2].values, [None, None]);
    }

    #[test]
    fn quantiles_of_distributions_match_their_closed_forms() {
        let lognormal = Domain::Distribution(Distribution::Lognormal {
            median: 4e-12,
            sigma: 0.5,
            low: None,
            high: None,
        });
        // The median of a lognormal is e^μ; tolerance: statrs' inverse CDF, 1e-9 relative.
        let median = quantile(&lognormal, 0.5).as_f64().unwrap();
        assert!((median / 4e-12 - 1.0).abs() < 1e-9, "{median}");
        // Φ⁻¹(0.975) = 1.959964 σ above the mean.
        let normal = Domain::Distribution(Distribution::Normal {
            mean: 1.0,
            std: 2.0,
            low: None,
            high: None,
        });
        let x = quantile(&normal, 0.975).as_f64().unwrap();
        assert!((x - (1.0 + 2.0 * 1.959_963_985)).abs() < 1e-6, "{x}");
        let values = Domain::Values(vec![json!("a"), json!("b")]);
        assert_eq!(quantile(&values, 0.49), json!("a"));
        assert_eq!(quantile(&values, 0.51), json!("b"));
    }
}
