//! One analysis of one scenario, as the command line and the workers run it.

use sim_core::{
    Analysis, Characteristic, Flow, Observer, Outcome, SimError, TraceRow, ValidScenario,
};

use crate::receipt::TraceHasher;
use crate::traces::{BlockWriter, TraceBlock};

/// What a finished run produced: the one name for a run's result in every layer.
// One per run, moved a few times: its size costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
pub enum Results {
    Transient {
        outcome: Outcome,
        /// The trace in its stored form.
        trace: Vec<TraceBlock>,
        /// The trace's SHA-256 as a receipt has it (`receipt::TraceHasher`).
        trace_sha256: String,
    },
    Characteristic(Characteristic),
}

impl Results {
    /// The receipt of this run of `scenario`.
    pub fn receipt(&self, scenario: &ValidScenario) -> crate::receipt::Receipt {
        let trace_sha256 = match self {
            Results::Transient { trace_sha256, .. } => Some(trace_sha256.clone()),
            Results::Characteristic(_) => None,
        };
        crate::receipt::Receipt::new(scenario, trace_sha256)
    }
}

/// Keeps the trace and hands progress to a callback that may stop the run.
struct Recorder<F> {
    trace: BlockWriter,
    hash: TraceHasher,
    on_progress: F,
}

impl<F: FnMut(f64) -> Flow> Observer for Recorder<F> {
    fn sample(&mut self, row: &TraceRow) {
        self.trace.push(row);
        self.hash.push(row);
    }

    fn restart(&mut self, step_s: f64) {
        self.trace = BlockWriter::with_step(step_s);
        self.hash = TraceHasher::default();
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
) -> Result<Results, SimError> {
    let mut recorder = Recorder {
        trace: BlockWriter::with_step(scenario.step_s()),
        hash: TraceHasher::default(),
        on_progress,
    };
    match analysis {
        Analysis::Transient => {
            let outcome = sim_core::run(scenario, &mut recorder)?;
            Ok(Results::Transient {
                outcome,
                trace: recorder.trace.finish(),
                trace_sha256: recorder.hash.finish(),
            })
        }
        Analysis::Characteristic => {
            sim_core::characteristic(scenario, &mut recorder).map(Results::Characteristic)
        }
    }
}
