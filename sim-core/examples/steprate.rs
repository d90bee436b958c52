//! Times the step loop on `b737-mission` with ripple on and off, best of five: one
//! fixed-step run at 1e-5 s (`sim::run_fixed_on`, without the accuracy's companion, so
//! that the time a step takes is the step loop's):
//! `cargo run --release -p sim-core --example steprate` (`STEP=1e-4` before it: at that
//! step instead).

use std::time::Instant;

use sim_core::sim::{Kernel, run_fixed_on};
use sim_core::{NullObserver, preset};

fn main() {
    for ripple in [true, false] {
        let mut scenario = preset("b737-mission").expect("preset exists").scenario;
        scenario.hydraulics.ripple = ripple;
        let h = std::env::var("STEP").map_or(1e-5, |h| h.parse().expect("STEP is a number"));
        scenario.solver.step_s = Some(h);
        let scenario = scenario.validate().expect("valid");
        let best = (0..5)
            .map(|_| {
                let started = Instant::now();
                run_fixed_on(Kernel::detect(), &scenario, &mut NullObserver).expect("runs");
                started.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min);
        let steps = scenario.scenario().duration_s / scenario.step_s();
        println!(
            "ripple {ripple:<5}  best {best:.3} s  {:.0}x real time  {:.1} ns/step",
            scenario.scenario().duration_s / best,
            best / steps * 1e9
        );
    }
}
