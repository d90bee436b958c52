//! Issue 19's figures, all in one run: each transient preset at its default tolerance
//! (the chosen step, with the accuracy's companion run), against the same preset at the
//! fixed step of 1e-5 s the runs took before (one run, no companion); the error of the
//! default run measured against a run at 1e-6 s; and a study of 64 members of
//! b737-mission (10 s each) through `run_many` at the default tolerance against the same
//! members one after another at 1e-5 s.
//! `cargo run --release -p sim-core --example tolerance` (best of five wall times).

#[path = "../benches/support/members.rs"]
mod members;

use std::time::Instant;

use sim_core::sim::{Kernel, run_fixed_on};
use sim_core::trace::channel_index;
use sim_core::{Analysis, NullObserver, Scenario, TraceRecorder, ValidScenario, presets};

fn best_of_five(mut run: impl FnMut()) -> f64 {
    (0..5)
        .map(|_| {
            let started = Instant::now();
            run();
            started.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn at_step(s: &Scenario, h: f64) -> ValidScenario {
    let mut s = s.clone();
    s.solver.step_s = Some(h);
    s.validate().expect("valid")
}

fn frequencies(s: &ValidScenario, fixed: bool) -> Vec<f64> {
    let f = channel_index("frequency_hz").expect("channel");
    let mut trace = TraceRecorder::default();
    if fixed {
        run_fixed_on(Kernel::detect(), s, &mut trace).expect("runs");
    } else {
        sim_core::run(s, &mut trace).expect("runs");
    }
    trace.rows.iter().map(|r| r[f]).collect()
}

fn main() {
    let kernel = Kernel::detect();
    println!(
        "| preset | chosen step | estimated error | error against 1e-6 s | default run | \
         1e-5 s run | real time, default | real time, 1e-5 s | ratio |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for p in presets()
        .into_iter()
        .filter(|p| p.analysis == Analysis::Transient)
    {
        let default = p.scenario.clone().validate().expect("valid");
        let before = at_step(&p.scenario, 1e-5);
        let outcome = sim_core::run(&default, &mut NullObserver).expect("runs");
        let accuracy = outcome.accuracy.expect("accuracy");
        let reference = frequencies(&at_step(&p.scenario, 1e-6), true);
        let error = frequencies(&default, false)
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let wall = best_of_five(|| {
            sim_core::run(&default, &mut NullObserver).expect("runs");
        });
        let wall_before = best_of_five(|| {
            run_fixed_on(kernel, &before, &mut NullObserver).expect("runs");
        });
        let simulated = p.scenario.duration_s;
        println!(
            "| {} | {:e} s | {:.2e} Hz | {:.2e} Hz | {:.1} ms | {:.1} ms | {:.0}× | {:.0}× | {:.2} |",
            p.name,
            accuracy.step_s,
            accuracy.estimated_error_hz,
            error,
            wall * 1e3,
            wall_before * 1e3,
            simulated / wall,
            simulated / wall_before,
            wall_before / wall
        );
    }

    let members = members::b737_members(10.0, 64);
    let refs: Vec<&ValidScenario> = members.iter().collect();
    let before: Vec<ValidScenario> = members
        .iter()
        .map(|m| at_step(m.scenario(), 1e-5))
        .collect();
    let wall = best_of_five(|| {
        let mut observers: Vec<NullObserver> = refs.iter().map(|_| NullObserver).collect();
        for outcome in sim_core::run_many(&refs, &mut observers) {
            outcome.expect("runs");
        }
    });
    let wall_before = best_of_five(|| {
        for s in &before {
            run_fixed_on(kernel, s, &mut NullObserver).expect("runs");
        }
    });
    let simulated = 64.0 * 10.0;
    println!(
        "\n64 members of b737-mission, 10 s each: run_many at the default tolerance {:.0} ms \
         ({:.0}× real time), one by one at 1e-5 s {:.0} ms ({:.0}×), ratio {:.2}",
        wall * 1e3,
        simulated / wall,
        wall_before * 1e3,
        simulated / wall_before,
        wall_before / wall
    );
}
