//! The worst margin and the first violation of one verdict, shared by the judges that
//! give a [`Verdict`].

use crate::metrics::Verdict;

/// Tracks the worst margin and the first violation of one verdict.
#[derive(Debug, Clone, Copy)]
pub(super) struct Margins {
    pub(super) worst: f64,
    /// The step of the first violation (its time is computed once, at the end).
    pub(super) first_violation: Option<u64>,
    pub(super) checked: u64,
}

impl Margins {
    pub(super) fn new() -> Margins {
        Margins {
            worst: f64::INFINITY,
            first_violation: None,
            checked: 0,
        }
    }

    /// Judges one margin at step n (or at the window starting at step n) without
    /// counting it: the step loop counts its checked steps by phase.
    #[inline(always)]
    pub(super) fn check(&mut self, margin: f64, n: u64) {
        if margin < self.worst {
            self.worst = margin;
        }
        if margin < 0.0 && self.first_violation.is_none() {
            self.first_violation = Some(n);
        }
    }

    /// The verdict `name`, which judged `checked_s` of the run.
    pub(super) fn verdict(
        &self,
        step_s: f64,
        name: &str,
        unit: &str,
        checked_s: f64,
        description: &str,
    ) -> Verdict {
        Verdict {
            name: name.to_owned(),
            passed: self.first_violation.is_none(),
            first_violation_s: self.first_violation.map(|n| n as f64 * step_s),
            worst_margin: (self.checked > 0).then_some(self.worst),
            margin_unit: unit.to_owned(),
            checked_s,
            description: description.to_owned(),
        }
    }
}
