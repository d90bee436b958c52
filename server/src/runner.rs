//! One analysis of one scenario, as the CLI and the workers run it.

use sim_core::{
    Analysis, Characteristic, Flow, Observer, Outcome, SimError, TraceRow, ValidScenario,
};

/// What a finished run produced.
pub enum Report {
    Transient {
        outcome: Outcome,
        rows: Vec<TraceRow>,
    },
    Characteristic(Characteristic),
}

/// Keeps every trace row and hands progress to a callback that may stop the run.
struct Recorder<F> {
    rows: Vec<TraceRow>,
    on_progress: F,
}

impl<F: FnMut(f64) -> Flow> Observer for Recorder<F> {
    fn sample(&mut self, row: &TraceRow) {
        self.rows.push(*row);
    }

    fn progress(&mut self, fraction_done: f64) -> Flow {
        (self.on_progress)(fraction_done)
    }
}

/// Runs `analysis` on `scenario`; `on_progress` gets the fraction done and may stop it.
pub fn execute(
    scenario: &ValidScenario,
    analysis: Analysis,
    on_progress: impl FnMut(f64) -> Flow,
) -> Result<Report, SimError> {
    match analysis {
        Analysis::Transient => {
            let mut recorder = Recorder {
                rows: Vec::with_capacity(sim_core::sim::sample_count(scenario)),
                on_progress,
            };
            let outcome = sim_core::run(scenario, &mut recorder)?;
            Ok(Report::Transient {
                outcome,
                rows: recorder.rows,
            })
        }
        Analysis::Characteristic => {
            let mut recorder = Recorder {
                rows: Vec::new(),
                on_progress,
            };
            sim_core::characteristic(scenario, &mut recorder).map(Report::Characteristic)
        }
    }
}
