//! Admission by cost: what one run may take, so that no accepted job holds a worker for
//! the time cap, and what the queue may hold.

use sim_core::accuracy::{COST_FACTOR, LARGEST_CHOSEN_STEP_S};
use sim_core::{Analysis, Checker, FieldError, StepSource, ValidScenario};

use super::store::QueueCaps;

/// The limits a submission is admitted under (the `csdlab serve` flags).
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub queue: QueueCaps,
    /// Integration steps of one run.
    pub max_steps_per_run: u64,
    /// Trace samples of one transient run.
    pub max_trace_samples: u64,
    /// Simulated seconds of one characteristic analysis.
    pub max_characteristic_s: f64,
}

impl Limits {
    /// The job's cost in steps, or every per-run limit it passes, each at the field to
    /// change and with the limit and the value.
    pub fn admit(
        &self,
        scenario: &ValidScenario,
        analysis: Analysis,
    ) -> Result<u64, Vec<FieldError>> {
        let s = scenario.scenario();
        let h = scenario.step_s();
        let steps = scenario.steps(analysis);
        let mut c = Checker::new();
        let mut steps_field = "duration_s";
        let mut simulated_s = s.duration_s;
        if analysis == Analysis::Characteristic {
            steps_field = "characteristic.run_s";
            simulated_s = scenario.characteristic_s();
            if simulated_s > self.max_characteristic_s {
                let spec = &s.characteristic;
                c.push(
                    "characteristic.run_s",
                    format!(
                        "{} input speeds × {} load torques × {} s is {simulated_s} s of \
                         simulation; this server runs at most {} s per characteristic, so use \
                         a run_s of at most {} s",
                        spec.input_rpm.len(),
                        spec.load_torque_nm.len(),
                        spec.run_s,
                        self.max_characteristic_s,
                        self.max_characteristic_s / scenario.characteristic_runs() as f64
                    ),
                );
            }
        }
        // A step finer than the coarsest the tolerance allows is the likelier cause:
        // given, or chosen for a fine tolerance; else the run is too long.
        let (steps_field, ask) = match scenario.step().source {
            StepSource::Given if h < LARGEST_CHOSEN_STEP_S => {
                ("solver.step_s", "a step of at least")
            }
            StepSource::Chosen if h < LARGEST_CHOSEN_STEP_S => (
                "solver.tolerance_hz",
                "a looser tolerance, for a step of at least",
            ),
            _ => (steps_field, "a step of at least"),
        };
        if steps > self.max_steps_per_run && c.is_clean() {
            // A transient run's steps are its own and its accuracy companion's at h/2.
            let (companion, factor) = if analysis == Analysis::Transient {
                (
                    " (the run and its accuracy companion at half the step)",
                    COST_FACTOR as f64,
                )
            } else {
                ("", 1.0)
            };
            c.push(
                steps_field,
                format!(
                    "{simulated_s} s at a step of {h} s is {steps} steps{companion}; this \
                     server runs at most {} steps per run, so use {ask} {} s or at most {} s \
                     of simulation",
                    self.max_steps_per_run,
                    simulated_s * factor / self.max_steps_per_run as f64,
                    self.max_steps_per_run as f64 * h / factor
                ),
            );
        }
        let samples = scenario.trace_samples(analysis);
        if samples > self.max_trace_samples {
            c.push(
                "solver.output_interval_s",
                format!(
                    "gives {samples} trace samples over {} s; this server keeps at most {} per \
                     run, so use an interval of at least {} s",
                    s.duration_s,
                    self.max_trace_samples,
                    s.duration_s / (self.max_trace_samples - 1) as f64
                ),
            );
        }
        c.into_result(steps)
    }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    const LIMITS: Limits = Limits {
        queue: QueueCaps {
            jobs: 10,
            steps: 1_000_000_000,
        },
        max_steps_per_run: 360_000_000,
        max_trace_samples: 2_000_000,
        max_characteristic_s: 3600.0,
    };

    fn scenario(document: serde_json::Value) -> ValidScenario {
        crate::input::scenario(document).unwrap()
    }

    /// The fields of the problems `admit` finds, each with its message.
    fn refused(document: serde_json::Value, analysis: Analysis) -> Vec<FieldError> {
        LIMITS.admit(&scenario(document), analysis).unwrap_err()
    }

    #[test]
    fn every_preset_and_a_one_hour_mission_are_admitted_at_their_cost() {
        for preset in sim_core::presets() {
            let valid = preset.scenario.clone().validate().unwrap();
            assert_eq!(
                LIMITS.admit(&valid, preset.analysis),
                Ok(valid.steps(preset.analysis)),
                "{}",
                preset.name
            );
        }
        let hour = json!({ "duration_s": 3600, "solver": { "output_interval_s": 0.01 } });
        assert_eq!(
            LIMITS.admit(&scenario(hour), Analysis::Transient),
            // 3.6e7 steps at the chosen 0.1 ms, and 7.2e7 of its companion at 0.05 ms.
            Ok(108_000_000)
        );
    }

    #[test]
    fn each_limit_names_its_field_the_limit_and_the_value() {
        let fine_step = json!({ "duration_s": 3600, "solver": {
            "step_s": 1e-7, "output_interval_s": 0.01 } });
        let errors = refused(fine_step, Analysis::Transient);
        assert_eq!(errors.len(), 1, "{errors:?}");
        assert_eq!(errors[0].field, "solver.step_s");
        assert!(
            errors[0].message.contains("108000000000 steps"),
            "{errors:?}"
        );
        assert!(
            errors[0].message.contains("at most 360000000"),
            "{errors:?}"
        );

        let few = Limits {
            max_steps_per_run: 100_000,
            max_trace_samples: 1001,
            ..LIMITS
        };
        let errors = few
            .admit(&scenario(json!({ "duration_s": 20 })), Analysis::Transient)
            .unwrap_err();
        let fields: Vec<&str> = errors.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(fields, ["duration_s", "solver.output_interval_s"]);
        assert!(errors[0].message.contains("600000 steps"), "{errors:?}");
        assert!(
            errors[0].message.contains("accuracy companion"),
            "{errors:?}"
        );
        // A fine tolerance, not the run's length, is what to change.
        let fine = json!({ "duration_s": 20, "solver": { "tolerance_hz": 1e-6 } });
        let errors = few.admit(&scenario(fine), Analysis::Transient).unwrap_err();
        assert_eq!(errors[0].field, "solver.tolerance_hz", "{errors:?}");
        assert!(
            errors[1].message.contains("20001 trace samples"),
            "{errors:?}"
        );
        assert!(errors[1].message.contains("at most 1001"), "{errors:?}");

        let long_runs = json!({ "characteristic": { "run_s": 1e6 } });
        let errors = refused(long_runs.clone(), Analysis::Characteristic);
        assert_eq!(errors.len(), 1, "one problem, said once: {errors:?}");
        assert_eq!(errors[0].field, "characteristic.run_s");
        assert!(errors[0].message.contains("54000000 s"), "{errors:?}");
        assert!(errors[0].message.contains("at most 3600 s"), "{errors:?}");
        // A transient run does not run the characteristic.
        assert!(
            LIMITS
                .admit(&scenario(long_runs), Analysis::Transient)
                .is_ok()
        );
    }
}
