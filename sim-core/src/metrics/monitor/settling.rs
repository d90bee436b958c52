//! The settling time of each disturbance (MODEL.md §8, "Disturbances").

use crate::metrics::{Disturbance, DisturbanceKind};

/// Times each disturbance's recovery: the settling time is the last instant before the
/// next disturbance (or the end) at which |ω_out − ω_ref| > 2 % of ω_ref, less the
/// disturbance's time, 0 if there is none; not settled when the band is still violated
/// at the instant before the next disturbance (or the end).
#[derive(Debug, Clone)]
pub(super) struct Settling {
    step_s: f64,
    /// The current disturbance's time, if one has happened.
    disturbance_s: Option<f64>,
    last_violation_step: Option<u64>,
    /// Whether the band was violated at the latest step observed.
    violated_now: bool,
    /// (settling time, settled) per closed disturbance; preallocated, so the step loop
    /// does not allocate.
    recoveries: Vec<(f64, bool)>,
}

impl Settling {
    pub(super) fn new(step_s: f64, disturbance_count: usize) -> Settling {
        Settling {
            step_s,
            disturbance_s: None,
            last_violation_step: None,
            violated_now: false,
            recoveries: Vec::with_capacity(disturbance_count),
        }
    }

    /// Step n, at which the speed error is beyond the 2 % band or not.
    #[inline(always)]
    pub(super) fn observe(&mut self, n: u64, violated: bool) {
        self.violated_now = violated;
        if violated && self.disturbance_s.is_some() {
            self.last_violation_step = Some(n);
        }
    }

    /// A disturbance at `time_s` starts (at a phase change): the current one closes.
    pub(super) fn disturbance(&mut self, time_s: f64) {
        self.close();
        self.disturbance_s = Some(time_s);
    }

    fn close(&mut self) {
        if let Some(t_d) = self.disturbance_s {
            let settling = self
                .last_violation_step
                .map_or(0.0, |m| (m as f64 * self.step_s - t_d).max(0.0));
            self.recoveries.push((settling, !self.violated_now));
        }
        self.last_violation_step = None;
    }

    /// The schedule's disturbances with their recoveries, once the last step is observed.
    pub(super) fn finish(
        mut self,
        disturbances: &[(u64, f64, Vec<DisturbanceKind>)],
    ) -> Vec<Disturbance> {
        self.close();
        disturbances
            .iter()
            .zip(&self.recoveries)
            .map(|((_, time_s, causes), &(settling, settled))| Disturbance {
                time_s: *time_s,
                causes: causes.clone(),
                settling_time_s: settled.then_some(settling),
                settled,
            })
            .collect()
    }
}
