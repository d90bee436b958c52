//! Where a run's disturbances and PID cut-outs lie, in whole steps, worked out once
//! before the run.

use super::DisturbanceKind;
use crate::profile::STEP_SLACK;

/// Where the run's disturbances and PID cut-outs lie, in whole steps.
#[derive(Debug, Clone)]
pub struct Schedule {
    pub step_s: f64,
    pub total_steps: u64,
    /// Sorted, merged disturbances: (step index, time, causes).
    pub disturbances: Vec<(u64, f64, Vec<DisturbanceKind>)>,
    /// PID cut-out windows as disjoint, sorted step ranges [start, end).
    pub cutouts: Vec<(u64, u64)>,
}

impl Schedule {
    /// Builds the schedule from raw events (time, cause); events closer than `merge_s`
    /// merge into the first of them.
    pub fn new(
        step_s: f64,
        total_steps: u64,
        mut events: Vec<(f64, DisturbanceKind)>,
        cutouts: &[[f64; 2]],
        merge_s: f64,
    ) -> Schedule {
        let step_of = |t: f64| (t / step_s).round() as u64;
        // A disturbance applies from the first step at or after it (MODEL.md §8 judges
        // each instant against the most recent disturbance before it), with a millionth
        // of a step of slack for times that are on the grid but do not divide exactly.
        let first_step_at = |t: f64| ((t / step_s) - STEP_SLACK).ceil().max(0.0) as u64;
        events.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut disturbances: Vec<(u64, f64, Vec<DisturbanceKind>)> = Vec::new();
        for (t, kind) in events {
            match disturbances.last_mut() {
                Some(last) if t - last.1 < merge_s => {
                    if !last.2.contains(&kind) {
                        last.2.push(kind);
                    }
                }
                _ => disturbances.push((first_step_at(t), t, vec![kind])),
            }
        }
        // Overlapping windows merge, so the cut-outs are disjoint and sorted.
        let mut ranges: Vec<(u64, u64)> = cutouts
            .iter()
            .map(|[t0, t1]| (step_of(*t0), step_of(*t1)))
            .filter(|(a, b)| b > a)
            .collect();
        ranges.sort_unstable();
        let mut cutouts: Vec<(u64, u64)> = Vec::with_capacity(ranges.len());
        for (a, b) in ranges {
            match cutouts.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => cutouts.push((a, b)),
            }
        }
        Schedule {
            step_s,
            total_steps,
            disturbances,
            cutouts,
        }
    }
}
