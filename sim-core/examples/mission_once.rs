//! Runs the first SECONDS (default 0.5) of `b737-mission` once, for instruction counts:
//! `valgrind --tool=callgrind target/release/examples/mission_once 0.5`
//! (`cargo build --release -p sim-core --example mission_once` first).

use sim_core::{NullObserver, preset};

fn main() {
    let seconds: f64 = std::env::args()
        .nth(1)
        .map_or(0.5, |a| a.parse().expect("SECONDS is a number"));
    let mut scenario = preset("b737-mission").expect("preset exists").scenario;
    scenario.duration_s = seconds;
    let scenario = scenario.validate().expect("valid");
    sim_core::run(&scenario, &mut NullObserver).expect("runs");
}
