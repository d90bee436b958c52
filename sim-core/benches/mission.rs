//! `cargo bench -p sim-core`: the step loop on `b737-mission` (40 s at step 1e-5) with
//! ripple on and off, ripple on again on the portable kernel, and the cost per step
//! against the number of profile breakpoints and the run's length. Results and machine
//! are recorded in BENCHMARKS.md.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use sim_core::sim::{Kernel, run_on};
use sim_core::{NullObserver, Scenario, ValidScenario, preset};

fn mission(ripple: bool) -> ValidScenario {
    let mut s = preset("b737-mission").expect("preset exists").scenario;
    s.hydraulics.ripple = ripple;
    s.validate().expect("valid")
}

fn steps(s: &ValidScenario) -> u64 {
    (s.scenario().duration_s / s.scenario().solver.step_s).round() as u64
}

fn b737_mission(c: &mut Criterion) {
    let mut group = c.benchmark_group("b737-mission");
    group.sample_size(10);
    for ripple in [true, false] {
        let s = mission(ripple);
        group.throughput(Throughput::Elements(steps(&s)));
        let name = if ripple { "ripple-on" } else { "ripple-off" };
        group.bench_function(name, |b| {
            b.iter(|| sim_core::run(&s, &mut NullObserver).expect("runs"))
        });
    }
    // The portable kernel, which CPUs without FMA take (`run` takes the fused one here
    // if this CPU has FMA).
    let s = mission(true);
    group.throughput(Throughput::Elements(steps(&s)));
    group.bench_function("ripple-on-portable", |b| {
        b.iter(|| run_on(Kernel::Separate, &s, &mut NullObserver).expect("runs"))
    });
    group.finish();
}

/// A 4 s run whose engine profile has `points` breakpoints (a staircase of gentle ramps).
fn with_breakpoints(points: usize) -> ValidScenario {
    let mut s = Scenario {
        duration_s: 4.0,
        ..Scenario::default()
    };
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
            b.iter(|| sim_core::run(s, &mut NullObserver).expect("runs"))
        });
    }
    for duration_s in [2.0, 20.0] {
        let s = Scenario {
            duration_s,
            ..Scenario::default()
        }
        .validate()
        .expect("valid");
        group.throughput(Throughput::Elements(steps(&s)));
        group.bench_with_input(BenchmarkId::new("duration_s", duration_s), &s, |b, s| {
            b.iter(|| sim_core::run(s, &mut NullObserver).expect("runs"))
        });
    }
    group.finish();
}

criterion_group!(benches, b737_mission, step_cost_scaling);
criterion_main!(benches);
