//! How the frequency trace's error depends on the step, preset by preset: each transient
//! preset at a reference step and at coarser ones, the largest |Δf| against the reference
//! at the common trace samples (each a fixed-step run, `sim::run_fixed_on`), and what step
//! doubling (Richardson) would estimate.
//! `cargo run --release -p sim-core --example accuracy -- [REFERENCE_STEP] [--ripple-off]`
//! (default 1e-6).
//! The study of issue 19 (a tolerance-chosen step) starts from these numbers.

use sim_core::sim::{Kernel, run_fixed_on};
use sim_core::trace::channel_index;
use sim_core::{Analysis, TraceRecorder, presets};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // `--ripple-off`: every preset without the piston ripple.
    let ripple_off = args.iter().any(|a| a == "--ripple-off");
    let reference: f64 = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map_or(1e-6, |a| a.parse().expect("REFERENCE_STEP"));
    let steps = [1e-5, 2e-5, 2.5e-5, 5e-5, 1e-4];
    let f = channel_index("frequency_hz").expect("channel");
    for p in presets()
        .into_iter()
        .filter(|p| p.analysis == Analysis::Transient)
    {
        let run = |h: f64| -> Vec<(f64, f64)> {
            let mut s = p.scenario.clone();
            s.solver.step_s = Some(h);
            s.solver.output_interval_s = 1e-3;
            if ripple_off {
                s.hydraulics.ripple = false;
            }
            let s = s.validate().expect("valid");
            let mut trace = TraceRecorder::default();
            run_fixed_on(Kernel::detect(), &s, &mut trace).expect("runs");
            trace.rows.iter().map(|r| (r[0], r[f])).collect()
        };
        let fine = run(reference);
        let traces: Vec<Vec<(f64, f64)>> = steps.iter().map(|&h| run(h)).collect();
        let max_diff = |a: &[(f64, f64)], b: &[(f64, f64)]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x.1 - y.1).abs())
                .fold(0.0f64, f64::max)
        };
        for (k, &h) in steps.iter().enumerate() {
            let err = max_diff(&traces[k], &fine);
            // Richardson against the doubled step, where it is in the table.
            let doubled = steps.iter().position(|&d| (d - 2.0 * h).abs() < 1e-12);
            let rich = doubled.map(|j| max_diff(&traces[k], &traces[j]));
            println!(
                "{:16} h={h:.1e} err={err:.3e} Hz  |f_h - f_2h|={}",
                p.name,
                rich.map_or("-".to_owned(), |d| format!(
                    "{d:.3e} (ratio {:.2})",
                    d / err
                ))
            );
        }
    }
}
