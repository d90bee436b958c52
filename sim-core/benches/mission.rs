//! `cargo bench -p sim-core`: the step loop on `b737-mission` (40 s at step 1e-5, one
//! fixed-step run, no accuracy companion: what every run was before issue 19) with ripple
//! on and off, ripple on again on the portable kernel, and the mission as `run` runs it
//! now, at its default tolerance (the chosen step and its companion); the cost per step
//! against the number of profile breakpoints and the run's length; and a batch of 64
//! members of the mission through `run_many`'s ensemble lanes against the same members
//! one after another, on each kernel. Results and machine are recorded in BENCHMARKS.md.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use sim_core::sim::{Kernel, lanes_for, run_fixed_on, run_many_on, run_on};
use sim_core::{NullObserver, Scenario, ValidScenario, preset};

#[path = "support/members.rs"]
mod members;
use members::b737_members;

fn mission(ripple: bool) -> ValidScenario {
    let mut s = preset("b737-mission").expect("preset exists").scenario;
    s.hydraulics.ripple = ripple;
    s.solver.step_s = Some(1e-5);
    s.validate().expect("valid")
}

/// The steps one fixed-step run takes.
fn steps(s: &ValidScenario) -> u64 {
    (s.scenario().duration_s / s.step_s()).round() as u64
}

/// The steps `run` takes: its own and its accuracy companion's at half its step.
fn steps_with_companion(s: &ValidScenario) -> u64 {
    s.steps(sim_core::Analysis::Transient)
}

fn b737_mission(c: &mut Criterion) {
    let mut group = c.benchmark_group("b737-mission");
    group.sample_size(10);
    for ripple in [true, false] {
        let s = mission(ripple);
        group.throughput(Throughput::Elements(steps(&s)));
        let name = if ripple { "ripple-on" } else { "ripple-off" };
        group.bench_function(name, |b| {
            b.iter(|| run_fixed_on(Kernel::detect(), &s, &mut NullObserver).expect("runs"))
        });
    }
    // The portable kernel, which CPUs without FMA take (`run` takes the fused one here
    // if this CPU has FMA).
    let s = mission(true);
    group.throughput(Throughput::Elements(steps(&s)));
    group.bench_function("ripple-on-portable", |b| {
        b.iter(|| run_fixed_on(Kernel::Separate, &s, &mut NullObserver).expect("runs"))
    });
    // As `run` runs it now: the step chosen for the default tolerance (1e-4 s) and the
    // accuracy's companion at 5e-5 s.
    let default = preset("b737-mission")
        .expect("preset exists")
        .scenario
        .validate()
        .expect("valid");
    group.throughput(Throughput::Elements(steps_with_companion(&default)));
    group.bench_function("default-tolerance", |b| {
        b.iter(|| sim_core::run(&default, &mut NullObserver).expect("runs"))
    });
    group.finish();
}

/// A 4 s run whose engine profile has `points` breakpoints (a staircase of gentle ramps).
fn with_breakpoints(points: usize) -> ValidScenario {
    let mut s = Scenario {
        duration_s: 4.0,
        ..Scenario::default()
    };
    s.solver.step_s = Some(1e-5);
    s.engine.n2_rpm = (0..points)
        .map(|i| {
            let t = 4.0 * i as f64 / points as f64;
            [t, 11000.0 + if i % 2 == 0 { 0.0 } else { 20.0 }]
        })
        .collect();
    s.validate().expect("valid")
}

fn step_cost_scaling(c: &mut Criterion) {
    let mut group = c.benchmark_group("per-step");
    group.sample_size(10);
    for points in [2usize, 100, 10_000] {
        let s = with_breakpoints(points);
        group.throughput(Throughput::Elements(steps(&s)));
        group.bench_with_input(BenchmarkId::new("breakpoints", points), &s, |b, s| {
            b.iter(|| run_fixed_on(Kernel::detect(), s, &mut NullObserver).expect("runs"))
        });
    }
    for duration_s in [2.0, 20.0] {
        let mut s = Scenario {
            duration_s,
            ..Scenario::default()
        };
        s.solver.step_s = Some(1e-5);
        let s = s.validate().expect("valid");
        group.throughput(Throughput::Elements(steps(&s)));
        group.bench_with_input(BenchmarkId::new("duration_s", duration_s), &s, |b, s| {
            b.iter(|| run_fixed_on(Kernel::detect(), s, &mut NullObserver).expect("runs"))
        });
    }
    group.finish();
}

/// 64 members of the mission's first 10 s (a fourth of it, to keep the benchmark's length
/// reasonable; the step's cost does not depend on the run's length), one after another
/// (`run_on`) and in the ensemble's lanes (`run_many_on`), on each kernel this CPU has.
fn ensemble(c: &mut Criterion) {
    let members = b737_members(10.0, 64);
    let refs: Vec<&ValidScenario> = members.iter().collect();
    let mut group = c.benchmark_group("ensemble-64-b737");
    group.sample_size(10);
    group.throughput(Throughput::Elements(
        refs.iter().map(|s| steps_with_companion(s)).sum(),
    ));
    let mut kernels = vec![Kernel::Separate];
    if let Kernel::Fused(fused) = Kernel::detect() {
        kernels.push(Kernel::Fused(fused));
    }
    for kernel in kernels {
        let name = kernel.name();
        group.bench_function(format!("{name}/one-by-one"), |b| {
            b.iter(|| {
                for s in &refs {
                    run_on(kernel, s, &mut NullObserver).expect("runs");
                }
            })
        });
        group.bench_function(format!("{name}/lanes-{}", lanes_for(kernel)), |b| {
            b.iter(|| {
                let mut observers: Vec<NullObserver> = refs.iter().map(|_| NullObserver).collect();
                for outcome in run_many_on(kernel, &refs, &mut observers) {
                    outcome.expect("runs");
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, b737_mission, step_cost_scaling, ensemble);
criterion_main!(benches);
