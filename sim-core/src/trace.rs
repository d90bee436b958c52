//! The trace channels of MODEL.md §7: one row per sample, in this order.

use serde::Serialize;

/// One trace channel: its CSV/JSON name and its unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Channel {
    pub name: &'static str,
    pub unit: &'static str,
}

const fn ch(name: &'static str, unit: &'static str) -> Channel {
    Channel { name, unit }
}

/// Every channel, in the order of MODEL.md §7 (the CSV header).
pub const CHANNELS: [Channel; 19] = [
    ch("time_s", "s"),
    ch("engine_n2_rpm", "rpm"),
    ch("input_rpm", "rpm"),
    ch("output_rpm", "rpm"),
    ch("frequency_hz", "Hz"),
    ch("swashplate_deg", "deg"),
    ch("actuator_mm", "mm"),
    ch("actuator_cmd_mm", "mm"),
    ch("pressure_mpa", "MPa"),
    ch("pump_flow_lpm", "L/min"),
    ch("motor_flow_lpm", "L/min"),
    ch("leakage_lpm", "L/min"),
    ch("motor_rpm", "rpm"),
    ch("load_kw", "kW"),
    ch("load_torque_nm", "N·m"),
    ch("motor_torque_nm", "N·m"),
    ch("input_power_kw", "kW"),
    ch("pid_output_mm", "mm"),
    ch("pid_active", "1"),
];

pub const CHANNEL_COUNT: usize = CHANNELS.len();

/// One sample: a value per channel, in [`CHANNELS`] order.
pub type TraceRow = [f64; CHANNEL_COUNT];

/// The index of a channel by name.
pub fn channel_index(name: &str) -> Option<usize> {
    CHANNELS.iter().position(|c| c.name == name)
}

/// Index constants, so the simulator writes rows without string look-ups.
pub(crate) mod idx {
    pub const TIME: usize = 0;
    pub const N2: usize = 1;
    pub const INPUT_RPM: usize = 2;
    pub const OUTPUT_RPM: usize = 3;
    pub const FREQUENCY: usize = 4;
    pub const SWASHPLATE_DEG: usize = 5;
    pub const ACTUATOR_MM: usize = 6;
    pub const ACTUATOR_CMD_MM: usize = 7;
    pub const PRESSURE_MPA: usize = 8;
    pub const PUMP_FLOW: usize = 9;
    pub const MOTOR_FLOW: usize = 10;
    pub const LEAKAGE: usize = 11;
    pub const MOTOR_RPM: usize = 12;
    pub const LOAD_KW: usize = 13;
    pub const LOAD_TORQUE: usize = 14;
    pub const MOTOR_TORQUE: usize = 15;
    pub const INPUT_POWER_KW: usize = 16;
    pub const PID_OUTPUT_MM: usize = 17;
    pub const PID_ACTIVE: usize = 18;
}
