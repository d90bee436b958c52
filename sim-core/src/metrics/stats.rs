//! The statistics every step adds to whatever the phase, and the energies.

use crate::drive::PowerPairs;
use crate::drive::ensemble::FlowLanes;
use crate::numerics::compare::larger;
use crate::numerics::f64s::{F64s, Mask};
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

    /// [`Stats::add_energy`] for part of a step, of length `part_s`: its RK4 sums
    /// weighted by part_s/6.
    pub fn add_part_energy(&mut self, rk4_sums: &PowerPairs, part_s: f64) {
        let weight = f64x2::splat(part_s / 6.0);
        for (energy, sum) in self.energy.0.iter_mut().zip(rk4_sums.0) {
            *energy += weight * sum;
        }
    }
}

/// [`Stats`] of the L scenarios of an ensemble, lane by lane: the same compares and sums
/// in the same order, so that each lane's [`StatsLanes::lane`] is, to the bit, the
/// `Stats` of its scenario run alone (the test `stats_lanes_are_stats_lane_by_lane`).
#[derive(Debug, Clone, Copy)]
pub struct StatsLanes<const L: usize> {
    max_frequency: F64s<L>,
    max_neg_frequency: F64s<L>,
    sum_frequency: F64s<L>,
    sum_error2: F64s<L>,
    max_abs_error: F64s<L>,
    max_abs_pressure: F64s<L>,
    max_abs_x: F64s<L>,
    energy: FlowLanes<L>,
    sixth_step_s: F64s<L>,
}

impl<const L: usize> StatsLanes<L> {
    pub fn new() -> StatsLanes<L> {
        let mut lanes = StatsLanes {
            max_frequency: F64s::ZERO,
            max_neg_frequency: F64s::ZERO,
            sum_frequency: F64s::ZERO,
            sum_error2: F64s::ZERO,
            max_abs_error: F64s::ZERO,
            max_abs_pressure: F64s::ZERO,
            max_abs_x: F64s::ZERO,
            energy: FlowLanes::splat(0.0),
            sixth_step_s: F64s::ZERO,
        };
        for i in 0..L {
            lanes.reset(i, 1e-5);
        }
        lanes
    }

    /// Lane i as [`Stats::new`] leaves it, for a run of step `step_s`.
    pub fn reset(&mut self, i: usize, step_s: f64) {
        let fresh = Stats::new(step_s);
        let [max_f, max_neg_f] = fresh.extremes.to_array();
        let [sum_f, sum_e2] = fresh.sums.to_array();
        let [max_e, max_p] = fresh.peaks.to_array();
        for (lanes, value) in [
            (&mut self.max_frequency, max_f),
            (&mut self.max_neg_frequency, max_neg_f),
            (&mut self.sum_frequency, sum_f),
            (&mut self.sum_error2, sum_e2),
            (&mut self.max_abs_error, max_e),
            (&mut self.max_abs_pressure, max_p),
            (&mut self.max_abs_x, fresh.max_abs_x),
            (&mut self.sixth_step_s, fresh.sixth_step_s),
        ] {
            lanes.0[i] = value;
        }
        self.energy.set(i, &PowerPairs::default().to_flows());
    }

    /// [`Stats::observe`] in every lane.
    #[inline(always)]
    pub fn observe(&mut self, frequency: F64s<L>, error: F64s<L>, pressure: F64s<L>, x: F64s<L>) {
        self.max_frequency = self.max_frequency.larger(frequency);
        self.max_neg_frequency = self.max_neg_frequency.larger(-frequency);
        self.sum_frequency = self.sum_frequency + frequency;
        self.sum_error2 = self.sum_error2 + error * error;
        self.max_abs_error = self.max_abs_error.larger(error.abs());
        self.max_abs_pressure = self.max_abs_pressure.larger(pressure.abs());
        self.max_abs_x = self.max_abs_x.larger(x.abs());
    }

    /// [`Stats::add_energy`] in every lane: h/6 times the power flows' RK4 sums, each a
    /// multiply and an add as there.
    #[inline(always)]
    pub fn add_energy(&mut self, rk4_sums: &FlowLanes<L>) {
        let w = self.sixth_step_s;
        let e = &mut self.energy;
        e.input = e.input + w * rk4_sums.input;
        e.output = e.output + w * rk4_sums.output;
        e.leakage = e.leakage + w * rk4_sums.leakage;
        e.relief = e.relief + w * rk4_sums.relief;
        e.viscous = e.viscous + w * rk4_sums.viscous;
        e.windage = e.windage + w * rk4_sums.windage;
    }

    /// [`Stats::add_part_energy`] in the lanes `to` holds: `sixths` (each lane's part_s/6)
    /// times the power flows' RK4 sums, a multiply and an add each as there; the other
    /// lanes keep theirs. A whole step is a part whose sixth is h/6.
    #[inline(always)]
    pub fn add_part_energy(&mut self, rk4_sums: &FlowLanes<L>, sixths: F64s<L>, to: Mask<L>) {
        let add = |energy: &mut F64s<L>, sum: F64s<L>| {
            *energy = to.select(*energy + sixths * sum, *energy);
        };
        let e = &mut self.energy;
        add(&mut e.input, rk4_sums.input);
        add(&mut e.output, rk4_sums.output);
        add(&mut e.leakage, rk4_sums.leakage);
        add(&mut e.relief, rk4_sums.relief);
        add(&mut e.viscous, rk4_sums.viscous);
        add(&mut e.windage, rk4_sums.windage);
    }

    /// Lane i's statistics.
    pub fn lane(&self, i: usize) -> Stats {
        Stats {
            extremes: pair(self.max_frequency.0[i], self.max_neg_frequency.0[i]),
            sums: pair(self.sum_frequency.0[i], self.sum_error2.0[i]),
            peaks: pair(self.max_abs_error.0[i], self.max_abs_pressure.0[i]),
            max_abs_x: self.max_abs_x.0[i],
            energy: self.energy.get(i).into(),
            sixth_step_s: self.sixth_step_s.0[i],
        }
    }
}

impl<const L: usize> Default for StatsLanes<L> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Each lane of `StatsLanes` is, to the bit, the `Stats` fed that lane's values:
        /// a whole step's energy, or a split step's parts', as the ensemble adds them
        /// (the first part in every lane, a whole step in those that do not split).
        #[test]
        fn stats_lanes_are_stats_lane_by_lane(
            rows in proptest::collection::vec(
                (proptest::array::uniform4(380.0f64..420.0),
                 proptest::array::uniform4(-4e7f64..4e7),
                 proptest::array::uniform4(-0.01f64..0.01),
                 proptest::array::uniform4(-1e5f64..1e5),
                 (proptest::array::uniform4(any::<bool>()), 0.01f64..0.99)),
                1..50),
        ) {
            let steps = [1e-5, 2e-5, 5e-6, 1e-4];
            let mut lanes = StatsLanes::<4>::new();
            let mut each: Vec<Stats> = steps.iter().map(|&h| Stats::new(h)).collect();
            for (i, &h) in steps.iter().enumerate() {
                lanes.reset(i, h);
            }
            for (f, p, x, power, (split, at)) in &rows {
                let e = F64s(*f) - 400.0;
                lanes.observe(F64s(*f), e, F64s(*p), F64s(*x));
                let flows = FlowLanes {
                    input: F64s(*power),
                    output: F64s(*p) * 1e-3,
                    ..FlowLanes::splat(0.0)
                };
                // A split lane's second part: half the first's sums.
                let second = FlowLanes {
                    input: flows.input * 0.5,
                    output: flows.output * 0.5,
                    ..FlowLanes::splat(0.0)
                };
                // Split lanes' parts end at `at` of their step; the others' first part is
                // the whole step.
                let part_s = |i: usize| if split[i] { steps[i] * at } else { steps[i] };
                let sixths = F64s(std::array::from_fn(|i| part_s(i) / 6.0));
                let second_sixths = F64s(std::array::from_fn(|i| (steps[i] - part_s(i)) / 6.0));
                if split.iter().any(|&s| s) {
                    lanes.add_part_energy(&flows, sixths, Mask([true; 4]));
                    lanes.add_part_energy(&second, second_sixths, Mask(*split));
                } else {
                    lanes.add_energy(&flows);
                }
                for (i, stats) in each.iter_mut().enumerate() {
                    stats.observe(f[i], e.0[i], p[i], x[i]);
                    if split[i] {
                        stats.add_part_energy(&flows.get(i).into(), part_s(i));
                        stats.add_part_energy(&second.get(i).into(), steps[i] - part_s(i));
                    } else {
                        stats.add_energy(&flows.get(i).into());
                    }
                }
            }
            for (i, stats) in each.iter().enumerate() {
                let lane = lanes.lane(i);
                let bits = |s: &Stats| {
                    let mut v: Vec<u64> = [s.extremes, s.sums, s.peaks]
                        .iter()
                        .flat_map(|p| p.to_array())
                        .chain([s.max_abs_x, s.sixth_step_s])
                        .chain(s.energy.to_flows().to_array())
                        .map(f64::to_bits)
                        .collect();
                    v.shrink_to_fit();
                    v
                };
                prop_assert_eq!(bits(&lane), bits(stats), "lane {}", i);
            }
        }
    }
}
