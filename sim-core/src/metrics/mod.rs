//! Metrics, disturbances and verdicts (MODEL.md §8), computed at every step of the run,
//! not from the decimated trace.

use serde::Serialize;

use crate::limits::limits;

mod monitor;
mod schedule;
mod stats;

pub use monitor::Monitor;
pub use schedule::Schedule;
pub use stats::{Stats, StatsLanes};

/// What caused a disturbance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum DisturbanceKind {
    /// The engine N2 profile bends (a ramp starts or ends).
    Engine,
    /// The load profile steps or bends.
    Load,
    /// A `pid_disconnected` window starts.
    PidDisconnect,
    /// A `pid_disconnected` window ends.
    PidReconnect,
}

/// One disturbance and how the output speed recovered from it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Disturbance {
    pub time_s: f64,
    /// Every cause merged into this event (events closer than the GCU period merge).
    pub causes: Vec<DisturbanceKind>,
    /// Time from the disturbance to the last instant outside ±2 % of the reference speed
    /// before the next disturbance (0 if it never left the band); `None` when not settled.
    pub settling_time_s: Option<f64>,
    /// False when the band is still violated just before the next disturbance (or the end).
    pub settled: bool,
}

/// Energy bookkeeping over the run, kJ (integrated with the RK4 stage weights).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Energy {
    /// ∫ T_in·ω_in dt, signed.
    pub input_kj: f64,
    /// ∫ T_L·ω_out dt, delivered to the electrical load.
    pub output_kj: f64,
    pub leakage_kj: f64,
    pub relief_kj: f64,
    /// Pump and motor viscous losses.
    pub viscous_kj: f64,
    pub windage_kj: f64,
    pub losses_kj: f64,
    /// Stored energy (rotating masses, compressed oil) at the end minus at the start.
    pub stored_change_kj: f64,
    /// input − output − losses − stored change: the integration error.
    pub residual_kj: f64,
    /// output / input.
    pub efficiency: f64,
}

/// Every metric's path in the serialised metrics, in the order [`Metrics::values`] gives.
pub const METRIC_NAMES: [&str; 19] = [
    "frequency_min_hz",
    "frequency_max_hz",
    "frequency_mean_hz",
    "frequency_rms_error_hz",
    "max_deviation_pct",
    "peak_pressure_mpa",
    "max_swashplate_deg",
    "actuator_at_stop_s",
    "command_saturated_s",
    "energy.input_kj",
    "energy.output_kj",
    "energy.leakage_kj",
    "energy.relief_kj",
    "energy.viscous_kj",
    "energy.windage_kj",
    "energy.losses_kj",
    "energy.stored_change_kj",
    "energy.residual_kj",
    "energy.efficiency",
];

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    pub frequency_min_hz: f64,
    pub frequency_max_hz: f64,
    pub frequency_mean_hz: f64,
    pub frequency_rms_error_hz: f64,
    /// Largest |f − f_ref| as a percentage of f_ref.
    pub max_deviation_pct: f64,
    pub peak_pressure_mpa: f64,
    pub max_swashplate_deg: f64,
    /// Time the actuator rested on a stop (|x| ≥ stroke − 1 µm), s.
    pub actuator_at_stop_s: f64,
    /// Time the GCU's command lay beyond the stroke, s.
    pub command_saturated_s: f64,
    pub energy: Energy,
}

impl Metrics {
    /// Every metric with its path in the serialised metrics (`energy.input_kj`), in
    /// [`METRIC_NAMES`] order.
    pub fn values(&self) -> [(&'static str, f64); 19] {
        let e = &self.energy;
        let values = [
            self.frequency_min_hz,
            self.frequency_max_hz,
            self.frequency_mean_hz,
            self.frequency_rms_error_hz,
            self.max_deviation_pct,
            self.peak_pressure_mpa,
            self.max_swashplate_deg,
            self.actuator_at_stop_s,
            self.command_saturated_s,
            e.input_kj,
            e.output_kj,
            e.leakage_kj,
            e.relief_kj,
            e.viscous_kj,
            e.windage_kj,
            e.losses_kj,
            e.stored_change_kj,
            e.residual_kj,
            e.efficiency,
        ];
        std::array::from_fn(|i| (METRIC_NAMES[i], values[i]))
    }
}

/// The verdicts every transient run gives, in the order it gives them.
pub const VERDICT_NAMES: [&str; 3] = [
    "csd_acceptance",
    "mil_std_704f_steady_state",
    "mil_std_704_transient",
];

/// What each verdict's worst margin is measured in, in [`VERDICT_NAMES`] order.
pub const VERDICT_MARGIN_UNITS: [&str; 3] = ["% of reference speed", "Hz", "Hz"];

/// A verdict a run gives, before any run: its name, its margin's unit and the limit it
/// cites.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VerdictInfo {
    pub name: &'static str,
    pub margin_unit: &'static str,
    pub description: &'static str,
}

/// Every verdict a transient run gives, in the order it gives them.
pub fn verdicts() -> [VerdictInfo; 3] {
    let l = limits();
    let descriptions = [
        l.csd_acceptance.description.as_str(),
        l.mil_std_704f_steady_state.description.as_str(),
        l.mil_std_704_transient.description.as_str(),
    ];
    std::array::from_fn(|i| VerdictInfo {
        name: VERDICT_NAMES[i],
        margin_unit: VERDICT_MARGIN_UNITS[i],
        description: descriptions[i],
    })
}

/// A pass/fail judgement against a cited limit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    pub name: String,
    pub passed: bool,
    /// The first instant (or window start) that broke the limit.
    pub first_violation_s: Option<f64>,
    /// The smallest distance to the limit over everything checked (negative: violated);
    /// `None` when nothing could be checked.
    pub worst_margin: Option<f64>,
    pub margin_unit: String,
    /// How much of the run the verdict actually judged, s.
    pub checked_s: f64,
    pub description: String,
}

#[cfg(test)]
pub(crate) mod judges;
