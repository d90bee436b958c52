//! Runs the first SECONDS (default 0.5) of `b737-mission` once at a fixed 1e-5 s (one
//! run, without the accuracy's companion: `sim::run_fixed_on`), for instruction counts:
//! `valgrind --tool=callgrind target/release/examples/mission_once 0.5 --separate`
//! (`cargo build --release -p sim-core --example mission_once` first). `--separate`
//! takes the portable kernel; without it the run takes the CPU's fastest, and valgrind
//! 3.19 stops on one of the fused kernel's AVX instructions (a register-to-register
//! `vmovq` it does not decode), though the CPU runs it.

use sim_core::sim::{Kernel, run_fixed_on};
use sim_core::{NullObserver, preset};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seconds: f64 = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map_or(0.5, |a| a.parse().expect("SECONDS is a number"));
    let kernel = if args.iter().any(|a| a == "--separate") {
        Kernel::Separate
    } else {
        Kernel::detect()
    };
    let mut scenario = preset("b737-mission").expect("preset exists").scenario;
    scenario.duration_s = seconds;
    scenario.solver.step_s = Some(1e-5);
    let scenario = scenario.validate().expect("valid");
    run_fixed_on(kernel, &scenario, &mut NullObserver).expect("runs");
}
