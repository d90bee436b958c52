//! Prints every preset's full outcome and a bit-exact digest of its trace, for checking
//! that an optimisation leaves the results bit-identical:
//! `cargo run --release -p sim-core --example dump > before.txt`. Transient runs take
//! the CPU's fastest kernel; `--separate` makes them take the portable one (the two
//! differ by rounding). A further argument names the one run to dump.

use sim_core::sim::{Kernel, run_on};
use sim_core::{Analysis, Flow, Observer, Scenario, TraceRow, presets};

/// Keeps every trace row and every progress fraction.
#[derive(Default)]
struct Recorder {
    rows: Vec<TraceRow>,
    progress: Vec<f64>,
}

impl Observer for Recorder {
    fn sample(&mut self, row: &TraceRow) {
        self.rows.push(*row);
    }
    fn progress(&mut self, fraction_done: f64) -> Flow {
        self.progress.push(fraction_done);
        Flow::Continue
    }
}

/// Scenarios beyond the presets that reach other paths of the run loop.
fn extras() -> Vec<(&'static str, Scenario)> {
    let mission = || sim_core::preset("b737-mission").unwrap().scenario;
    let mut ripple_off = mission();
    ripple_off.hydraulics.ripple = false;
    let mut short = sim_core::preset("pid-disconnect").unwrap().scenario;
    short.duration_s = 12.55;
    let mut hz380 = mission();
    hz380.generator.frequency_hz = 380.0;
    hz380.duration_s = 15.0;
    let mut unstable = mission();
    unstable.controller.pid.kp *= 1e4;
    unstable.solver.step_s = Some(1e-4);
    unstable.hydraulics.loop_volume_m3 = 1e-8;
    unstable.solver.output_interval_s = 1e-2;
    unstable.duration_s = 5.0;
    let mut coarse = mission();
    coarse.solver.step_s = Some(2e-5);
    coarse.duration_s = 10.0;
    vec![
        ("ripple-off", ripple_off),
        ("short-cutouts", short),
        ("hz380", hz380),
        ("unstable", unstable),
        ("coarse", coarse),
    ]
}

/// FNV-1a over the bit patterns of every trace value.
fn digest<'a>(values: impl IntoIterator<Item = &'a f64>) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    {
        for v in values {
            for byte in v.to_bits().to_le_bytes() {
                hash ^= u64::from(byte);
                hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    hash
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let kernel = match args.iter().position(|a| a == "--separate") {
        Some(i) => {
            args.remove(i);
            Kernel::Separate
        }
        None => Kernel::detect(),
    };
    let only = args.first().cloned();
    let runs = presets()
        .into_iter()
        .map(|p| (p.name, p.analysis, p.scenario))
        .chain(
            extras()
                .into_iter()
                .map(|(name, s)| (name, Analysis::Transient, s)),
        );
    for (name, analysis, scenario) in runs {
        if only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        let scenario = scenario.validate().expect("valid scenario");
        let mut recorder = Recorder::default();
        match analysis {
            Analysis::Transient => match run_on(kernel, &scenario, &mut recorder) {
                Ok(outcome) => println!("{name} {}", serde_json::to_string(&outcome).unwrap()),
                Err(e) => println!("{name} error {e:?}"),
            },
            Analysis::Characteristic => match sim_core::characteristic(&scenario, &mut recorder) {
                Ok(c) => println!("{name} {}", serde_json::to_string(&c).unwrap()),
                Err(e) => println!("{name} error {e:?}"),
            },
        }
        println!(
            "{name} rows {} digest {:016x} progress {} digest {:016x}",
            recorder.rows.len(),
            digest(recorder.rows.iter().flatten()),
            recorder.progress.len(),
            digest(&recorder.progress)
        );
    }
}
