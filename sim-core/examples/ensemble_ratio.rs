//! The ensemble kernel's throughput against one run after another, as a ratio measured in
//! one process: `cargo run --release -p sim-core --example ensemble_ratio -- [SECONDS]
//! [MEMBERS]` (defaults: the whole 40-s `b737-mission`, 64 members varying leakage and kp,
//! ripple on; `STEP=1e-4` before it: at that `solver.step_s` instead of the preset's). The
//! criterion benchmark `ensemble` measures the same; this is the quick look, kernel by
//! kernel, with the time a lane-step takes (a scenario's step, in lanes or alone; the
//! accuracy's companion runs' steps, at half the step, counted too).

use std::time::Instant;

use sim_core::sim::{Kernel, lanes_for, run_many_on, run_on};
use sim_core::{Analysis, NullObserver, ValidScenario};

#[path = "../benches/support/members.rs"]
mod members;
use members::b737_members;

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    // `--ensemble-only`: skip the runs one by one (for a profiler).
    let ensemble_only = args.iter().any(|a| a == "--ensemble-only");
    // `--portable`: the portable kernel alone (valgrind decodes it).
    let portable_only = args.iter().any(|a| a == "--portable");
    // `--fused`: the fused kernel alone.
    let fused_only = args.iter().any(|a| a == "--fused");
    args.retain(|a| !a.starts_with("--"));
    let seconds: f64 = args.first().map_or(40.0, |a| a.parse().expect("SECONDS"));
    let count: usize = args.get(1).map_or(64, |a| a.parse().expect("MEMBERS"));
    let mut members = b737_members(seconds, count);
    let mut step_s = members[0].step_s();
    if let Ok(step) = std::env::var("STEP") {
        step_s = step.parse().expect("STEP, s");
        members = members
            .iter()
            .map(|member| {
                let mut s = member.scenario().clone();
                s.solver.step_s = Some(step_s);
                s.validate().expect("valid at STEP")
            })
            .collect();
    }
    let refs: Vec<&ValidScenario> = members.iter().collect();
    let mut kernels = if fused_only {
        vec![]
    } else {
        vec![Kernel::Separate]
    };
    if let Kernel::Fused(fused) = Kernel::detect()
        && !portable_only
    {
        kernels.push(Kernel::Fused(fused));
    }
    for kernel in kernels {
        // The fastest of five rounds of each, interleaved, so that what else the machine
        // does costs both alike.
        let (mut one_by_one, mut ensemble) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..if ensemble_only { 1 } else { 5 } {
            let begin = Instant::now();
            for s in refs.iter().filter(|_| !ensemble_only) {
                run_on(kernel, s, &mut NullObserver).expect("runs");
            }
            one_by_one = one_by_one.min(begin.elapsed().as_secs_f64());
            let begin = Instant::now();
            let mut observers: Vec<NullObserver> = refs.iter().map(|_| NullObserver).collect();
            for outcome in run_many_on(kernel, &refs, &mut observers) {
                outcome.expect("runs");
            }
            ensemble = ensemble.min(begin.elapsed().as_secs_f64());
        }
        let simulated = seconds * count as f64;
        // Every member's steps and its companion's (`ValidScenario::steps`).
        let steps: u64 = refs.iter().map(|s| s.steps(Analysis::Transient)).sum();
        let ns_per_step = |s: f64| s * 1e9 / steps as f64;
        println!(
            "{} ×{}, step {step_s:e} s: one by one {one_by_one:.3} s ({:.0}× real time, {:.1} ns \
             a step), ensemble {ensemble:.3} s ({:.0}× real time, {:.1} ns a lane-step): {:.2}×",
            kernel.name(),
            lanes_for(kernel),
            simulated / one_by_one,
            ns_per_step(one_by_one),
            simulated / ensemble,
            ns_per_step(ensemble),
            one_by_one / ensemble
        );
    }
}
