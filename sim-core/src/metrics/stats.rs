//! The statistics every step adds to whatever the phase, and the energies.

use crate::drive::PowerPairs;
use crate::numerics::compare::larger;
use crate::numerics::lanes::{f64x2, pair};

/// The statistics every step adds to, whatever the phase, and the energies: the run
/// loop keeps them apart from the [`Monitor`], as a local the compiler can hold in
/// registers, and hands them to [`Monitor::finish`].
#[derive(Debug, Clone, Copy)]
pub struct Stats {
    /// (max f, max −f): the largest frequency and the smallest, negated.
    pub(super) extremes: f64x2,
    /// (Σ f, Σ (f − f_ref)²).
    pub(super) sums: f64x2,
    /// (max |f − f_ref|, max |p|).
    pub(super) peaks: f64x2,
    pub(super) max_abs_x: f64,
    /// The energies, J.
    pub(super) energy: PowerPairs,
    /// h/6, the weight of the power flows' RK4 sums.
    sixth_step_s: f64,
}

impl Stats {
    pub fn new(step_s: f64) -> Stats {
        Stats {
            extremes: f64x2::splat(f64::NEG_INFINITY),
            sums: f64x2::ZERO,
            peaks: f64x2::ZERO,
            max_abs_x: 0.0,
            energy: PowerPairs::default(),
            sixth_step_s: step_s / 6.0,
        }
    }

    /// Adds one step's frequency f, its error f − f_ref, the pressure and the actuator
    /// position.
    #[inline(always)]
    pub fn observe(&mut self, frequency: f64, error: f64, pressure: f64, x: f64) {
        // `fast_max` is `larger` lane by lane: the same compare, so the same result.
        self.extremes = self.extremes.fast_max(pair(frequency, -frequency));
        self.sums += pair(frequency, error * error);
        self.peaks = self.peaks.fast_max(pair(error, pressure).abs());
        self.max_abs_x = larger(self.max_abs_x, x.abs());
    }

    /// Adds one step's energies, from the power flows' RK4 sums P1 + 2·P2 + 2·P3 + P4.
    #[inline(always)]
    pub fn add_energy(&mut self, rk4_sums: &PowerPairs) {
        let weight = f64x2::splat(self.sixth_step_s);
        for (energy, sum) in self.energy.0.iter_mut().zip(rk4_sums.0) {
            *energy += weight * sum;
        }
    }
}
