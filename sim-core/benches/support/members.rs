//! The members the ensemble benchmark and `examples/ensemble_ratio.rs` run.

use sim_core::{ValidScenario, preset};

/// `count` members of `b737-mission` (ripple on) cut to `seconds`, leakage ×0.8 to ×1.6
/// and kp ×0.7 to ×1.3 on a grid, as a study varies them.
pub fn b737_members(seconds: f64, count: usize) -> Vec<ValidScenario> {
    let base = preset("b737-mission").expect("preset exists").scenario;
    let side = (count as f64).sqrt().ceil() as usize;
    (0..count)
        .map(|k| {
            let mut s = base.clone();
            s.duration_s = seconds;
            let frac = |v: usize| v as f64 / (side - 1).max(1) as f64;
            s.hydraulics.leakage_coefficient *= 0.8 + 0.8 * frac(k % side);
            s.controller.pid.kp *= 0.7 + 0.6 * frac(k / side);
            s.validate().expect("valid")
        })
        .collect()
}
