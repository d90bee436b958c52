//! The times the actuator rested on a stop and the GCU's command lay beyond the stroke
//! (MODEL.md §8, the metrics).

use crate::actuator::Servo;

/// Times the actuator at a stop (|x| ≥ stroke − 1 µm): each step but the run's last
/// point stands for its interval [t_n, t_n + h).
#[derive(Debug, Clone, Copy)]
pub(super) struct AtStop {
    servo: Servo,
    /// Whether this phase's steps count (all but the last point).
    counting: bool,
    steps: u64,
}

impl AtStop {
    pub(super) fn new(servo: Servo) -> AtStop {
        AtStop {
            servo,
            // The phase is worked out at the first step.
            counting: false,
            steps: 0,
        }
    }

    /// Step n's actuator position x.
    #[inline(always)]
    pub(super) fn observe(&mut self, x: f64) {
        if self.counting {
            self.steps += u64::from(self.servo.at_stop(x));
        }
    }

    /// Starts the phase at step n of a run of `total_steps`; gives the step at which this
    /// phase ends.
    pub(super) fn start_phase(&mut self, n: u64, total_steps: u64) -> Option<u64> {
        self.counting = n < total_steps;
        self.counting.then_some(total_steps)
    }

    /// The time at a stop, s.
    pub(super) fn finish(&self, step_s: f64) -> f64 {
        self.steps as f64 * step_s
    }
}

/// Times the GCU's command beyond the stroke: a command holds from its tick to the next.
#[derive(Debug, Clone, Copy)]
pub(super) struct CommandSaturated {
    steps: u64,
    /// The step since which the command has been beyond the stroke, if it is.
    since: Option<u64>,
}

impl CommandSaturated {
    pub(super) fn new() -> CommandSaturated {
        CommandSaturated {
            steps: 0,
            since: None,
        }
    }

    /// The GCU's tick at step n: whether its command lies beyond the stroke.
    #[inline]
    pub(super) fn observe(&mut self, n: u64, saturated: bool) {
        if let Some(since) = self.since.take() {
            self.steps += n - since;
        }
        if saturated {
            self.since = Some(n);
        }
    }

    /// The time saturated, s, in a run of `total_steps`.
    pub(super) fn finish(mut self, total_steps: u64, step_s: f64) -> f64 {
        self.observe(total_steps, false);
        self.steps as f64 * step_s
    }
}
