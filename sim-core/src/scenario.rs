//! The scenario document (MODEL.md §2): every field, its unit and its default.
//!
//! A scenario is plain data. It becomes runnable only through
//! [`Scenario::validate`](crate::validate), which returns every problem at once.
//! Deserialising a partial document fills in the defaults; an unknown field is an error.

use serde::{Deserialize, Serialize};

use crate::recording::Source;

/// A breakpoint list `[[t_s, value], ...]`: linear between points, held outside them.
pub type Breakpoints = Vec<[f64; 2]>;

/// A whole simulation scenario. Units are in the field names; defaults are MODEL.md §2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Simulated time, s. Default 20.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 3600.0))]
    pub duration_s: f64,
    pub solver: Solver,
    pub engine: Engine,
    pub load: Load,
    pub drive: Drive,
    pub hydraulics: Hydraulics,
    pub generator: Generator,
    pub actuator: Actuator,
    pub controller: Controller,
    /// Only read by the `characteristic` analysis (MODEL.md §9).
    pub characteristic: CharacteristicSpec,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            duration_s: 20.0,
            solver: Solver::default(),
            engine: Engine::default(),
            load: Load::default(),
            drive: Drive::default(),
            hydraulics: Hydraulics::default(),
            generator: Generator::default(),
            actuator: Actuator::default(),
            controller: Controller::default(),
            characteristic: CharacteristicSpec::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Solver {
    /// Fixed RK4 step h, s. Absent (the default): the step is chosen from `tolerance_hz`,
    /// the largest that divides `controller.sample_s`, `output_interval_s` and the run's
    /// length and whose estimated frequency error is within the tolerance
    /// ([`crate::accuracy`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(minimum = 1e-7, maximum = 1e-3))]
    pub step_s: Option<f64>,
    /// The accuracy asked of the generator frequency, Hz: the step is chosen so that the
    /// run's estimated error (every result reports it) is at most this. Default 0.01,
    /// MODEL.md §6's convergence rule.
    #[cfg_attr(feature = "openapi", schema(minimum = 1e-6, maximum = 1.0))]
    pub tolerance_hz: f64,
    /// Trace sample interval, s; a whole multiple of the step. Default 1e-3.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub output_interval_s: f64,
}

impl Default for Solver {
    fn default() -> Self {
        Solver {
            step_s: None,
            tolerance_hz: crate::accuracy::DEFAULT_TOLERANCE_HZ,
            output_interval_s: 1e-3,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Engine {
    /// CSD input speed per N2 speed (paper eq. 11). Default 0.562.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub gearbox_ratio: f64,
    /// Engine high-pressure rotor speed profile, rpm. Default `[[0, 11000]]`. A document
    /// may give a recording here instead ([`crate::recording`]).
    #[cfg_attr(feature = "openapi", schema(schema_with = crate::schema::n2_profile))]
    pub n2_rpm: Breakpoints,
    /// The 100 % N2 speed a recording in % is read with, rpm. Default 14,460 (CFM56-3).
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub n2_rated_rpm: f64,
    /// The recording `n2_rpm` was read from, if it was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub n2_source: Option<Source>,
}

impl Default for Engine {
    fn default() -> Self {
        Engine {
            gearbox_ratio: 0.562,
            n2_rpm: vec![[0.0, 11000.0]],
            n2_rated_rpm: crate::recording::CFM56_3_RATED_N2_RPM,
            n2_source: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Load {
    /// Electrical load as shaft power at the generator, kW (≥ 0). Default `[[0, 30]]`.
    #[cfg_attr(feature = "openapi", schema(schema_with = crate::schema::load_profile))]
    pub power_kw: Breakpoints,
    /// The recording `power_kw` was read from, if it was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub power_source: Option<Source>,
}

impl Default for Load {
    fn default() -> Self {
        Load {
            power_kw: vec![[0.0, 30.0]],
            power_source: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Drive {
    /// Output speed per input speed at γ = 0, k_c. Default 0.9375; 0 is a direct drive.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub carrier_ratio: f64,
    /// Output speed per motor speed, k_r. Default 1.0.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub ring_ratio: f64,
    /// Pump shaft speed per input speed, k_p. Default 1.0.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub pump_ratio: f64,
}

impl Default for Drive {
    fn default() -> Self {
        Drive {
            carrier_ratio: 0.9375,
            ring_ratio: 1.0,
            pump_ratio: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Hydraulics {
    /// Pistons per unit, N (both units identical). Default 9.
    #[cfg_attr(feature = "openapi", schema(minimum = 3))]
    pub pistons: u32,
    /// Piston area S, m². Default 1.071e-4 (paper Fig. 7).
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub piston_area_m2: f64,
    /// Piston pitch radius R, m. Default 0.058 (MODEL.md §2 note 1).
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub pitch_radius_m: f64,
    /// Fixed swash angle of the motor γ_m, degrees. Default 10.75.
    #[cfg_attr(
        feature = "openapi",
        schema(exclusive_minimum = 0.0, exclusive_maximum = 45.0)
    )]
    pub motor_angle_deg: f64,
    /// Laminar leakage K, m³/(s·Pa) (paper eq. 5). Default 2e-12.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub leakage_coefficient: f64,
    /// Effective bulk modulus β of the oil, Pa. Default 1.2e9.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub bulk_modulus_pa: f64,
    /// Oil volume under compression V, m³. Default 1e-4.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub loop_volume_m3: f64,
    /// Cross-port relief setting, Pa. Default 35e6.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub relief_pressure_pa: f64,
    /// Relief flow per Pa above the setting, m³/(s·Pa). Default 1e-9.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub relief_coefficient: f64,
    /// Pump viscous loss B_p, N·m·s/rad. Default 1e-3.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub pump_viscous_nms: f64,
    /// Motor viscous loss B_m, N·m·s/rad. Default 1e-3.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub motor_viscous_nms: f64,
    /// Model the N-piston flow and torque pulsation (eq. 8). Default true.
    pub ripple: bool,
}

impl Default for Hydraulics {
    fn default() -> Self {
        Hydraulics {
            pistons: 9,
            piston_area_m2: 1.071e-4,
            pitch_radius_m: 0.058,
            motor_angle_deg: 10.75,
            leakage_coefficient: 2e-12,
            bulk_modulus_pa: 1.2e9,
            loop_volume_m3: 1e-4,
            relief_pressure_pa: 35e6,
            relief_coefficient: 1e-9,
            pump_viscous_nms: 1e-3,
            motor_viscous_nms: 1e-3,
            ripple: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Generator {
    /// Pole count P (even, > 0). Default 8.
    #[cfg_attr(feature = "openapi", schema(minimum = 2, multiple_of = 2))]
    pub poles: u32,
    /// Regulated frequency f_ref, Hz. Default 400.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub frequency_hz: f64,
    /// Generator rotor and output gearing J_g, kg·m². Default 0.04.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub inertia_kgm2: f64,
    /// Motor rotor and ring gear J_m, kg·m². Default 0.002.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub motor_inertia_kgm2: f64,
    /// Windage and friction B_g, N·m·s/rad. Default 2e-3.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub windage_nms: f64,
}

impl Default for Generator {
    fn default() -> Self {
        Generator {
            poles: 8,
            frequency_hz: 400.0,
            inertia_kgm2: 0.04,
            motor_inertia_kgm2: 0.002,
            windage_nms: 2e-3,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Actuator {
    /// Lever arm of the swash plate, m; γ = asin(x/arm). Default 0.032.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub arm_m: f64,
    /// Travel limit: x ∈ [−stroke, +stroke], m. Default 0.008.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub stroke_m: f64,
    /// Servo lag τ_a, s. Default 0.02.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub time_constant_s: f64,
    /// Servo rate limit v_a, m/s. Default 0.05.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub max_rate_m_s: f64,
}

impl Default for Actuator {
    fn default() -> Self {
        Actuator {
            arm_m: 0.032,
            stroke_m: 0.008,
            time_constant_s: 0.02,
            max_rate_m_s: 0.05,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Controller {
    /// GCU period T_c, s; a whole multiple of the step. Default 1e-4.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub sample_s: f64,
    pub pid: Pid,
    /// Swash-plate feedforward on input speed. Default `"auto"`.
    #[cfg_attr(feature = "openapi", schema(schema_with = crate::schema::feedforward))]
    pub feedforward: Feedforward,
    /// Windows `[[t0, t1], ...]`, s, in which the PID is cut out (paper Fig. 8). Default none.
    #[cfg_attr(feature = "openapi", schema(schema_with = crate::schema::windows))]
    pub pid_disconnected: Vec<[f64; 2]>,
}

impl Default for Controller {
    fn default() -> Self {
        Controller {
            sample_s: 1e-4,
            pid: Pid::default(),
            feedforward: Feedforward::Auto,
            pid_disconnected: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Pid {
    /// Proportional gain, m/Hz (frequency error in Hz → actuator metres). Default 2e-6.
    pub kp: f64,
    /// Integral gain, m/(Hz·s). Default 1e-4.
    pub ki: f64,
    /// Derivative gain, m·s/Hz. Default 0.
    pub kd: f64,
    /// Derivative filter time constant T_f, s. Default 1e-3.
    #[cfg_attr(feature = "openapi", schema(minimum = 0.0))]
    pub derivative_filter_s: f64,
}

impl Default for Pid {
    fn default() -> Self {
        Pid {
            kp: 2e-6,
            ki: 1e-4,
            kd: 0.0,
            derivative_filter_s: 1e-3,
        }
    }
}

/// Feedforward from input speed to actuator position (MODEL.md §4 step 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Feedforward {
    /// The no-load, leakage-free inverse of the kinematics, tabulated 3000–9000 input rpm.
    Auto,
    /// No feedforward: the PID alone positions the swash plate.
    None,
    /// A user table `[[input_rpm, actuator_m], ...]`, speeds strictly increasing.
    #[serde(untagged)]
    Table(FeedforwardTable),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedforwardTable {
    pub table: Vec<[f64; 2]>,
}

/// Settings of the `characteristic` analysis (MODEL.md §9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct CharacteristicSpec {
    /// CSD input speeds, rpm. Default the Table 1 speeds and the eq. (11) minimum.
    #[cfg_attr(feature = "openapi", schema(schema_with = crate::schema::input_speeds))]
    pub input_rpm: Vec<f64>,
    /// Constant load torques applied at the generator shaft, N·m. Default 0 to 80 step 10.
    #[cfg_attr(feature = "openapi", schema(schema_with = crate::schema::load_torques))]
    pub load_torque_nm: Vec<f64>,
    /// Length of each constant-torque run, s. Default 2.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub run_s: f64,
    /// The output speed is averaged over this last part of each run, s. Default 0.5.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub average_s: f64,
}

impl Default for CharacteristicSpec {
    fn default() -> Self {
        CharacteristicSpec {
            input_rpm: vec![4300.0, 4777.0, 5700.0, 6000.0, 6300.0, 8600.0],
            load_torque_nm: (0..=8).map(|i| f64::from(i) * 10.0).collect(),
            run_s: 2.0,
            average_s: 0.5,
        }
    }
}

/// What a run computes (MODEL.md §9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Analysis {
    /// One run of the scenario: trace, metrics, verdicts.
    #[default]
    Transient,
    /// The paper's Fig. 8 mechanical characteristics: output speed against load torque.
    Characteristic,
}

impl Scenario {
    /// Parses a (possibly partial) JSON scenario; unknown fields are errors.
    pub fn from_json(text: &str) -> Result<Scenario, serde_json::Error> {
        serde_json::from_str(text)
    }
}
