//! Runs every preset and prints its headline metrics and verdicts:
//! `cargo run --release -p sim-core --example presets`.

use std::time::Instant;

use sim_core::{Analysis, NullObserver, presets};

fn main() {
    for preset in presets() {
        let scenario = preset
            .scenario
            .clone()
            .validate()
            .expect("presets are valid");
        let started = Instant::now();
        match preset.analysis {
            Analysis::Transient => {
                let outcome = sim_core::run(&scenario, &mut NullObserver).expect("presets run");
                let m = &outcome.metrics;
                println!(
                    "{:<16} {:>7.3} s wall  f {:.2}..{:.2} Hz (mean {:.3}, rms err {:.3})  \
                     p_max {:.1} MPa  γ_max {:.2}°  eff {:.2} %  E_in {:.1} kJ  residual {:.2e} kJ",
                    preset.name,
                    started.elapsed().as_secs_f64(),
                    m.frequency_min_hz,
                    m.frequency_max_hz,
                    m.frequency_mean_hz,
                    m.frequency_rms_error_hz,
                    m.peak_pressure_mpa,
                    m.max_swashplate_deg,
                    m.energy.efficiency * 100.0,
                    m.energy.input_kj,
                    m.energy.residual_kj,
                );
                for v in &outcome.verdicts {
                    println!(
                        "    {:<28} {}  first violation {:?}  worst margin {:?} {}",
                        v.name,
                        if v.passed { "pass" } else { "FAIL" },
                        v.first_violation_s,
                        v.worst_margin,
                        v.margin_unit
                    );
                }
            }
            Analysis::Characteristic => {
                let c = sim_core::characteristic(&scenario, &mut NullObserver).expect("runs");
                println!(
                    "{:<16} {:>7.3} s wall",
                    preset.name,
                    started.elapsed().as_secs_f64()
                );
                for curve in &c.curves {
                    println!(
                        "    {:>6.0} rpm  slope {:.5} rpm/N·m (closed form {:.5})  R² {:.6}  γ {:.2}°",
                        curve.input_rpm,
                        curve.slope_rpm_per_nm,
                        curve.closed_form_slope_rpm_per_nm,
                        curve.r_squared,
                        curve.swashplate_deg
                    );
                }
            }
        }
    }
}
