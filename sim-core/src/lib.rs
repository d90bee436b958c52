//! sim-core: the physics of an aircraft constant speed drive (CSD), as specified in
//! `shared/model/MODEL.md`: engine N2 profile → accessory gearbox → hydromechanical
//! differential drive → 400 Hz generator, with the GCU closing the loop.
//!
//! Pure and synchronous: no I/O, no async. The way in is a validated scenario:
//!
//! ```
//! use sim_core::{Scenario, NullObserver};
//! let scenario = Scenario { duration_s: 0.1, ..Scenario::default() }.validate().unwrap();
//! let outcome = sim_core::run(&scenario, &mut NullObserver).unwrap();
//! assert!((outcome.metrics.frequency_mean_hz - 400.0).abs() < 0.5);
//! ```

pub mod accuracy;
pub(crate) mod actuator;
pub mod characteristic;
pub(crate) mod drive;
pub(crate) mod gcu;
pub(crate) mod hydraulics;
pub(crate) mod limits;
pub(crate) mod metrics;
pub(crate) mod numerics;
pub mod presets;
pub mod profile;
pub mod recording;
pub mod scenario;
#[cfg(feature = "openapi")]
pub mod schema;
pub mod sim;
pub mod trace;
pub mod validate;

pub use characteristic::{Characteristic, Curve, characteristic};
pub use metrics::{
    Disturbance, DisturbanceKind, Energy, METRIC_NAMES, Metrics, VERDICT_MARGIN_UNITS,
    VERDICT_NAMES, Verdict, VerdictInfo, verdicts,
};
pub use presets::{Preset, preset, presets};
pub use scenario::{Analysis, Feedforward, FeedforwardTable, Scenario};
pub use sim::{Outcome, SimError, kernel_name, run, run_many};

/// The version of the specification this crate implements: `shared/model/MODEL.md` is
/// "sim-core specification, version 1"; version 2 is it with issue 19's numerics (a step
/// is split at the ripple's cusps and the profiles' breakpoints within it, and the step
/// is chosen from `solver.tolerance_hz` when not given), which change every trace's
/// bits. Raise it with the model; receipts carry it.
pub const MODEL_VERSION: u32 = 2;
pub use accuracy::Accuracy;
pub use trace::{CHANNEL_COUNT, CHANNELS, Channel, TraceRow};
pub use validate::{Checker, FieldError, Scope, Step, StepSource, ValidScenario};

/// What an [`Observer`] tells the run after a progress report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// Stop the run: it returns [`SimError::Cancelled`].
    Stop,
}

/// Receives a run's trace samples and progress, and can stop it.
///
/// `progress` is called at least every 0.1 % of the run and at most every few
/// thousand steps, so a `Stop` takes effect within milliseconds.
pub trait Observer {
    /// One trace row, channels in [`CHANNELS`] order.
    fn sample(&mut self, _row: &TraceRow) {}
    /// The fraction of the run done, in [0, 1].
    fn progress(&mut self, _fraction_done: f64) -> Flow {
        Flow::Continue
    }
    /// The run starts again at step `step_s` ([`run`]: a chosen step whose estimated
    /// error exceeded the tolerance, halved): forget every row seen so far. An observer
    /// that keeps rows must clear them here.
    fn restart(&mut self, _step_s: f64) {}
}

/// An observer that keeps nothing and never stops the run.
pub struct NullObserver;

impl Observer for NullObserver {}

/// An observer that keeps every trace row in memory.
#[derive(Debug, Default, Clone)]
pub struct TraceRecorder {
    pub rows: Vec<TraceRow>,
}

impl Observer for TraceRecorder {
    fn sample(&mut self, row: &TraceRow) {
        self.rows.push(*row);
    }

    fn restart(&mut self, _step_s: f64) {
        self.rows.clear();
    }
}
