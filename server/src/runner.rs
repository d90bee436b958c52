//! One analysis of one scenario, as the CLI and the workers run it.

use sim_core::{
    Analysis, Characteristic, Flow, Observer, Outcome, SimError, TraceRow, ValidScenario,
};

use crate::trace::{EncodedChunk, TraceBlocks};

/// What a finished run produced.
pub enum Report {
    Transient {
        outcome: Outcome,
        /// The trace in its stored form.
        trace: Vec<EncodedChunk>,
    },
    Characteristic(Characteristic),
}

/// Keeps the trace and hands progress to a callback that may stop the run.
struct Recorder<F> {
    trace: TraceBlocks,
    on_progress: F,
}

impl<F: FnMut(f64) -> Flow> Observer for Recorder<F> {
    fn sample(&mut self, row: &TraceRow) {
        self.trace.push(row);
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
    let mut recorder = Recorder {
        trace: TraceBlocks::default(),
        on_progress,
    };
    match analysis {
        Analysis::Transient => {
            let outcome = sim_core::run(scenario, &mut recorder)?;
            Ok(Report::Transient {
                outcome,
                trace: recorder.trace.finish(),
            })
        }
        Analysis::Characteristic => {
            sim_core::characteristic(scenario, &mut recorder).map(Report::Characteristic)
        }
    }
}
