//! The differential drive: planetary kinematics, the rotating masses, the loop pressure,
//! and the state equations of MODEL.md §3 that tie them together.

use std::f64::consts::PI;

use nalgebra::SVector;

use crate::actuator::{FreeLag, Servo};
use crate::hydraulics::{Loop, Ripple};
use crate::numerics::compare::larger;
use crate::numerics::lanes::{MulAdd, f64x2, pair};
use crate::scenario::Scenario;

pub mod ensemble;
mod power;
mod rk4;

pub use power::{PowerFlows, PowerPairs};

/// The integrated state: loop pressure p (Pa), motor speed ω_m (rad/s), pump, motor and
/// output shaft angles θ_p, θ_m, θ_out (rad) and actuator position x (m).
pub type State = SVector<f64, 6>;

pub const P: usize = 0;
pub const OMEGA_M: usize = 1;
pub const THETA_P: usize = 2;
pub const THETA_M: usize = 3;
pub const THETA_OUT: usize = 4;
pub const X: usize = 5;

pub const RPM_PER_RAD_S: f64 = 60.0 / (2.0 * PI);

/// What loads the generator shaft.
#[derive(Debug, Clone, Copy)]
pub enum Load {
    /// Constant electrical power P_L, W: T_L = P_L / max(ω_out, ω_ref/4).
    Power(f64),
    /// Constant torque T_L, N·m (the `characteristic` analysis).
    Torque(f64),
}

/// The time-dependent inputs at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Inputs {
    /// CSD input speed ω_in, rad/s.
    pub omega_in: f64,
    /// Its slope α_in, rad/s².
    pub alpha_in: f64,
    pub load: Load,
    /// The GCU's held actuator command, m.
    pub x_cmd: f64,
}

/// Every derived signal at one instant (MODEL.md §3 "Derived signals").
#[derive(Debug, Clone, Copy)]
pub struct Signals {
    pub omega_out: f64,
    pub pump_flow: f64,
    pub motor_flow: f64,
    pub leakage_flow: f64,
    pub load_torque: f64,
    /// T_m = D_m·p·r(θ_m), hydraulic, before B_m.
    pub motor_torque: f64,
    /// T_in = k_c·T_out + k_p·T_p.
    pub input_torque: f64,
}

/// A step length h and what the step derives from it, computed once per run.
#[derive(Debug, Clone, Copy)]
pub struct StepSize {
    pub h: f64,
    half: f64,
    sixth: f64,
    lag: FreeLag,
}

/// The on-speed steady state of MODEL.md §5.
#[derive(Debug, Clone, Copy)]
pub struct OnSpeed {
    pub omega_m: f64,
    pub pressure_pa: f64,
    pub actuator_m: f64,
}

/// The drive's constants, derived once from a scenario.
#[derive(Debug, Clone, Copy)]
pub struct Plant {
    pub gearbox_ratio: f64,
    pub carrier_ratio: f64,
    pub ring_ratio: f64,
    pub pump_ratio: f64,
    pub hydraulics: Loop,
    pub servo: Servo,
    /// The pulsation of either unit (both have the same pistons).
    pub ripple: Ripple,
    /// ω_ref = 2π·f_ref/(P/2), rad/s.
    pub omega_ref: f64,
    pub pole_pairs: f64,
    pub generator_inertia: f64,
    pub motor_inertia: f64,
    pub windage: f64,
    inv_capacitance: f64,
    /// 1/(J_m + k_r²·J_g).
    inv_reflected_inertia: f64,
    /// (B_m + k_r²·B_g)/J: how ω_m's own friction and the windage slow it.
    omega_m_damping: f64,
    min_load_speed: f64,
}

impl Plant {
    pub fn new(s: &Scenario) -> Plant {
        let g = &s.generator;
        let pole_pairs = f64::from(g.poles) / 2.0;
        let omega_ref = 2.0 * PI * g.frequency_hz / pole_pairs;
        let hydraulics = Loop::new(&s.hydraulics);
        let k_r = s.drive.ring_ratio;
        Plant {
            gearbox_ratio: s.engine.gearbox_ratio,
            carrier_ratio: s.drive.carrier_ratio,
            ring_ratio: k_r,
            pump_ratio: s.drive.pump_ratio,
            hydraulics,
            servo: Servo::new(&s.actuator),
            ripple: Ripple::new(s.hydraulics.pistons, s.hydraulics.ripple),
            omega_ref,
            pole_pairs,
            generator_inertia: g.inertia_kgm2,
            motor_inertia: g.motor_inertia_kgm2,
            windage: g.windage_nms,
            inv_capacitance: 1.0 / hydraulics.capacitance,
            inv_reflected_inertia: 1.0 / (g.motor_inertia_kgm2 + k_r * k_r * g.inertia_kgm2),
            omega_m_damping: (s.hydraulics.motor_viscous_nms + k_r * k_r * g.windage_nms)
                / (g.motor_inertia_kgm2 + k_r * k_r * g.inertia_kgm2),
            min_load_speed: 0.25 * omega_ref,
        }
    }

    /// The step of length h for [`Plant::rk4_step`]. Inline: a split step makes one a
    /// part.
    #[inline(always)]
    pub fn step_size(&self, h: f64) -> StepSize {
        StepSize {
            h,
            half: 0.5 * h,
            sixth: h / 6.0,
            lag: self.servo.free_lag(h),
        }
    }

    /// The times from a step's start at which the pump's and the motor's angles reach a
    /// cusp of the ripple within the step of length h, ascending, h where there is none
    /// ([`Ripple::cusp_within`]); the inputs are the step's start's.
    #[inline(always)]
    pub fn cusps_within(&self, y: &State, omega_in: f64, alpha_in: f64, h: f64) -> [f64; 2] {
        let pump = self.ripple.cusp_within(
            y[THETA_P],
            self.pump_ratio * omega_in,
            self.pump_ratio * alpha_in,
            h,
        );
        let motor = self.ripple.cusp_within(y[THETA_M], y[OMEGA_M], 0.0, h);
        if motor < pump {
            [motor, pump]
        } else {
            [pump, motor]
        }
    }

    /// CSD input speed for an engine N2, rpm (paper eq. (11)).
    pub fn input_rpm(&self, n2_rpm: f64) -> f64 {
        self.gearbox_ratio * n2_rpm
    }

    /// CSD input speed for an engine N2, rad/s.
    #[inline]
    pub fn input_omega(&self, n2_rpm: f64) -> f64 {
        self.gearbox_ratio * n2_rpm / RPM_PER_RAD_S
    }

    /// Output speed ω_out = k_c·ω_in + k_r·ω_m.
    #[inline]
    pub fn output_omega(&self, omega_in: f64, omega_m: f64) -> f64 {
        self.carrier_ratio * omega_in + self.ring_ratio * omega_m
    }

    /// Generator frequency for an output speed, Hz.
    #[inline]
    pub fn frequency_hz(&self, omega_out: f64) -> f64 {
        self.pole_pairs * omega_out / (2.0 * PI)
    }

    /// The on-speed steady state at input speed ω_in carrying electrical load `load`
    /// (MODEL.md §5; α_in = 0 and r = 1 assumed).
    pub fn on_speed(&self, omega_in: f64, load: Load) -> OnSpeed {
        let h = &self.hydraulics;
        let omega_m = (self.omega_ref - self.carrier_ratio * omega_in) / self.ring_ratio;
        let load_torque = self.load_torque(load, self.omega_ref);
        let pressure_pa = (self.ring_ratio * (load_torque + self.windage * self.omega_ref)
            + h.motor_viscous * omega_m)
            / h.motor_displacement;
        let tan_gamma = (h.motor_displacement * omega_m + h.leakage_coefficient * pressure_pa)
            / (h.displacement_coefficient * self.pump_ratio * omega_in);
        OnSpeed {
            omega_m,
            pressure_pa,
            actuator_m: self.servo.position_for_tan(tan_gamma),
        }
    }

    /// The initial state vector for an on-speed start (angles 0).
    pub fn initial_state(&self, on_speed: &OnSpeed) -> State {
        State::from([
            on_speed.pressure_pa,
            on_speed.omega_m,
            0.0,
            0.0,
            0.0,
            on_speed.actuator_m,
        ])
    }

    #[inline]
    fn load_torque(&self, load: Load, omega_out: f64) -> f64 {
        match load {
            Load::Power(watts) => watts / larger(omega_out, self.min_load_speed),
            Load::Torque(torque) => torque,
        }
    }

    /// The state derivative of MODEL.md §3, with the signals and power flows it implies:
    /// the definition the RK4 step is tested against, and the trace rows' signals.
    pub fn derivative(&self, y: &State, u: &Inputs) -> (State, Signals, PowerFlows) {
        let h = &self.hydraulics;
        let p = y[P];
        let omega_m = y[OMEGA_M];
        let omega_out = self.output_omega(u.omega_in, omega_m);
        let omega_p = self.pump_ratio * u.omega_in;
        let tan_gamma = self.servo.tan_angle(y[X]);
        let pump_displacement = h.displacement_coefficient * tan_gamma;
        let (r_p, r_m) = (
            self.ripple.factor(y[THETA_P]),
            self.ripple.factor(y[THETA_M]),
        );

        // Flows: eq. (3) for the pump, eq. (4) for the motor, eq. (5) for the leakage.
        let pump_flow = pump_displacement * omega_p * r_p;
        let motor_flow = h.motor_displacement * omega_m * r_m;
        let leakage_flow = h.leakage_coefficient * p;
        let relief_flow = h.relief_flow(p);
        let dp = (pump_flow - motor_flow - leakage_flow - relief_flow) * self.inv_capacitance;

        // Torques: eq. (8) with the mean of eq. (9) corrected to D_m·p.
        let load_torque = self.load_torque(u.load, omega_out);
        let motor_torque = h.motor_displacement * p * r_m;
        let k_r = self.ring_ratio;
        let k_c = self.carrier_ratio;
        let output_drag =
            load_torque + self.windage * omega_out + self.generator_inertia * k_c * u.alpha_in;
        let d_omega_m = (motor_torque - h.motor_viscous * omega_m - k_r * output_drag)
            * self.inv_reflected_inertia;

        let d_omega_out = k_c * u.alpha_in + k_r * d_omega_m;
        let output_torque =
            load_torque + self.windage * omega_out + self.generator_inertia * d_omega_out;
        let pump_torque = pump_displacement * p * r_p + h.pump_viscous * omega_p;
        let input_torque = k_c * output_torque + self.pump_ratio * pump_torque;

        let dy = State::from([
            dp,
            d_omega_m,
            omega_p,
            omega_m,
            omega_out,
            self.servo.rate(y[X], u.x_cmd),
        ]);
        let signals = Signals {
            omega_out,
            pump_flow,
            motor_flow,
            leakage_flow,
            load_torque,
            motor_torque,
            input_torque,
        };
        let powers = PowerFlows {
            input: input_torque * u.omega_in,
            output: load_torque * omega_out,
            leakage: leakage_flow * p,
            relief: relief_flow * p,
            viscous: h.pump_viscous * omega_p * omega_p + h.motor_viscous * omega_m * omega_m,
            windage: self.windage * omega_out * omega_out,
        };
        (dy, signals, powers)
    }

    /// Energy stored in the rotating masses and the oil, J.
    pub fn stored_energy(&self, y: &State, omega_in: f64) -> f64 {
        let omega_out = self.output_omega(omega_in, y[OMEGA_M]);
        0.5 * self.generator_inertia * omega_out * omega_out
            + 0.5 * self.motor_inertia * y[OMEGA_M] * y[OMEGA_M]
            + 0.5 * self.hydraulics.capacitance * y[P] * y[P]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numerics::lanes::{Fused, Separate};
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    #[test]
    fn default_droop_slope_is_the_published_one() {
        // MODEL.md §3: −k_r²·K/D_m² = −0.1752 rad/s per N·m at the defaults.
        let plant = Plant::new(&Scenario::default());
        let d_m = plant.hydraulics.motor_displacement;
        let slope = -plant.ring_ratio.powi(2) * plant.hydraulics.leakage_coefficient / (d_m * d_m);
        assert_relative_eq!(slope, -0.1752, max_relative = 1e-3);
    }

    /// The textbook RK4 step on `derivative`, angles unwrapped.
    fn reference_step(plant: &Plant, y: &State, h: f64, u: [&Inputs; 3]) -> (State, PowerFlows) {
        let (k1, _, p1) = plant.derivative(y, u[0]);
        let (k2, _, p2) = plant.derivative(&(y + k1 * (0.5 * h)), u[1]);
        let (k3, _, p3) = plant.derivative(&(y + k2 * (0.5 * h)), u[1]);
        let (k4, _, p4) = plant.derivative(&(y + k3 * h), u[2]);
        let mut next = y + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        next[X] = next[X].clamp(-plant.servo.stroke, plant.servo.stroke);
        (next, (p1 + (p2 + p3) * 2.0 + p4) * (1.0 / 6.0))
    }

    #[test]
    fn fast_step_is_rk4_on_the_derivative() {
        fast_step_matches(Separate);
        // The fused kernel too, where this CPU has it (its results differ by rounding).
        if let Some(fused) = Fused::detect() {
            fast_step_matches(fused);
        }
    }

    fn fast_step_matches(m: impl MulAdd) {
        // Ordinary operation, and every rare branch of the fast step: relief open, the
        // output below a quarter of its speed, the actuator rate-limited and at a stop,
        // a torque load, ripple off.
        let cases: [(&str, f64, f64, f64, f64, Load, bool); 7] = [
            ("ordinary", 1.0, 1.0, 1.0, 0.0, Load::Power(30e3), true),
            ("relief", 1.6, 1.0, 1.0, 0.0, Load::Power(30e3), true),
            ("slow output", 1.0, 0.2, 1.0, 0.0, Load::Power(30e3), true),
            ("rate limit", 1.0, 1.0, 3.0, 0.0, Load::Power(30e3), true),
            ("at stop", 1.0, 1.0, 1.0, 1.0, Load::Power(30e3), true),
            ("torque load", 1.0, 1.0, 1.0, 0.0, Load::Torque(40.0), true),
            ("ripple off", 1.0, 1.0, 1.0, 0.0, Load::Power(30e3), false),
        ];
        for (name, p_scale, w_out_scale, cmd_scale, stop, load, ripple) in cases {
            let mut s = Scenario::default();
            s.hydraulics.ripple = ripple;
            let plant = Plant::new(&s);
            let omega_in = plant.input_omega(11000.0);
            let on = plant.on_speed(omega_in, Load::Power(30e3));
            let mut y = plant.initial_state(&on);
            y[P] = on.pressure_pa * p_scale * if p_scale > 1.0 { 16.0 } else { 1.0 };
            // ω_m for an output speed of w_out_scale·ω_ref.
            y[OMEGA_M] =
                (w_out_scale * plant.omega_ref - plant.carrier_ratio * omega_in) / plant.ring_ratio;
            y[THETA_P] = 0.17;
            y[THETA_M] = 0.3;
            y[X] = if stop > 0.0 {
                plant.servo.stroke
            } else {
                on.actuator_m
            };
            let x_cmd = if stop > 0.0 {
                plant.servo.stroke * 1.5
            } else {
                on.actuator_m * cmd_scale
            };
            let at = |dt: f64| Inputs {
                omega_in: omega_in + 300.0 * dt,
                alpha_in: 300.0,
                load,
                x_cmd,
            };
            let h = 1e-5;
            assert_step_matches(m, &plant, &y, h, [&at(0.0), &at(0.5 * h), &at(h)], name);
        }
    }

    /// The fast step from `y` against [`reference_step`]: every state to 1e-12 of its size
    /// (angles modulo the ripple period, as the fast step keeps them), every power flow's
    /// RK4 sum to 1e-12 of its size or 1 W.
    fn assert_step_matches(
        m: impl MulAdd,
        plant: &Plant,
        y: &State,
        h: f64,
        u: [&Inputs; 3],
        name: &str,
    ) {
        let (expected, expected_powers) = reference_step(plant, y, h, u);
        let mut fast = *y;
        let powers = plant
            .rk4_step(m, &mut fast, &plant.step_size(h), u[0], u[1], u[2])
            .to_flows()
            * (1.0 / 6.0);
        for (i, (a, b)) in fast.iter().zip(expected.iter()).enumerate() {
            let scale = b.abs().max(1e-3);
            let diff = if i == THETA_P || i == THETA_M {
                let period = plant.ripple.period();
                let d = (a - b).rem_euclid(period);
                d.min(period - d)
            } else {
                (a - b).abs()
            };
            assert!(diff <= 1e-12 * scale, "{name}: state {i}: {a} against {b}");
        }
        // Each power flow within 1e-12 of the step's largest: the input power is a sum of
        // terms that cancel (at 67 kW of load it can be 56 W), whose rounding is the terms'.
        let expected_powers = expected_powers.to_array();
        let scale = expected_powers.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for (i, (a, b)) in powers.to_array().iter().zip(&expected_powers).enumerate() {
            assert!(
                (a - b).abs() <= 1e-12 * scale,
                "{name}: power {i}: {a} against {b}"
            );
        }
    }

    /// A state and inputs of a valid scenario, anywhere the run can take them: pressure
    /// from a tenth of on-speed to past the relief valve, output from a tenth of its speed
    /// to a third over, any angles, the actuator anywhere on its stroke and commanded
    /// anywhere (beyond the stops included), a power or a torque load, the engine
    /// accelerating or slowing, the ripple of 3 to 14 pistons or none.
    #[derive(Debug, Clone)]
    struct Case {
        pistons: u32,
        ripple: bool,
        leakage_scale: f64,
        n2_rpm: f64,
        alpha_in: f64,
        p_scale: f64,
        w_out_scale: f64,
        theta: (f64, f64),
        x: f64,
        x_cmd: f64,
        load: Load,
        /// kW/s for a power load, N·m/s for a torque load.
        load_slope: f64,
    }

    fn cases() -> impl Strategy<Value = Case> {
        let load = prop_oneof![
            (0.0f64..90e3).prop_map(Load::Power),
            (0.0f64..200.0).prop_map(Load::Torque),
        ];
        (
            (3u32..=14, any::<bool>(), 0.25f64..4.0),
            (4_000.0f64..12_500.0, -3_000.0f64..3_000.0),
            (0.1f64..40.0, 0.1f64..1.3),
            (0.0f64..std::f64::consts::TAU, 0.0f64..std::f64::consts::TAU),
            (-1.0f64..=1.0, -1.5f64..=1.5),
            (load, -500.0f64..500.0),
        )
            .prop_map(
                |(
                    (pistons, ripple, leakage_scale),
                    (n2_rpm, alpha_in),
                    (p_scale, w_out_scale),
                    theta,
                    (x, x_cmd),
                    (load, load_slope),
                )| Case {
                    pistons,
                    ripple,
                    leakage_scale,
                    n2_rpm,
                    alpha_in,
                    p_scale,
                    w_out_scale,
                    theta,
                    x,
                    x_cmd,
                    load,
                    load_slope,
                },
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// The hand-picked cases above, generalised: the fast step is RK4 on `derivative`
        /// over random valid states, commands and loads, on every kernel this CPU has.
        #[test]
        fn fast_step_is_rk4_on_the_derivative_everywhere(case in cases()) {
            let h = 1e-5;
            let (plant, y, u) = case_step(&case, case.pistons, case.ripple, h);
            let u = [&u[0], &u[1], &u[2]];
            let name = format!("{case:?}");
            assert_step_matches(Separate, &plant, &y, h, u, &name);
            if let Some(fused) = Fused::detect() {
                assert_step_matches(fused, &plant, &y, h, u, &name);
            }
        }
    }

    /// A case's plant, state and inputs at the start, middle and end of a step of length h
    /// (the engine and the load ramping within it, as a profile's segment does); the
    /// case's piston count and ripple replaced by the given ones.
    fn case_step(case: &Case, pistons: u32, ripple: bool, h: f64) -> (Plant, State, [Inputs; 3]) {
        let mut s = Scenario::default();
        s.hydraulics.pistons = pistons;
        s.hydraulics.ripple = ripple;
        s.hydraulics.leakage_coefficient *= case.leakage_scale;
        let plant = Plant::new(&s);
        let omega_in = plant.input_omega(case.n2_rpm);
        let on = plant.on_speed(omega_in, Load::Power(30e3));
        let mut y = plant.initial_state(&on);
        y[P] = on.pressure_pa.abs().max(1e5) * case.p_scale;
        y[OMEGA_M] = (case.w_out_scale * plant.omega_ref - plant.carrier_ratio * omega_in)
            / plant.ring_ratio;
        y[THETA_P] = case.theta.0 % plant.ripple.period();
        y[THETA_M] = case.theta.1 % plant.ripple.period();
        y[X] = case.x * plant.servo.stroke;
        let at = |dt: f64| Inputs {
            omega_in: omega_in + case.alpha_in * dt,
            alpha_in: case.alpha_in,
            load: match case.load {
                Load::Power(watts) => Load::Power(watts + case.load_slope * 1e3 * dt),
                Load::Torque(torque) => Load::Torque(torque + case.load_slope * dt),
            },
            x_cmd: case.x_cmd * plant.servo.stroke,
        };
        (plant, y, [at(0.0), at(0.5 * h), at(h)])
    }

    impl Case {
        /// The case with a torque load read as a power load of a thousand times its
        /// number (W), its slope then in kW/s: the ensemble's lanes carry power loads
        /// only.
        fn as_power(&self) -> Case {
            match self.load {
                Load::Power(_) => self.clone(),
                Load::Torque(torque) => Case {
                    load: Load::Power(torque * 1e3),
                    ..self.clone()
                },
            }
        }
    }

    /// One case's plant, state, inputs and step length.
    type LaneCase = ((Plant, State, [Inputs; 3]), f64);

    /// The ensemble step on L lanes of cases (cycled), their steps cycled through `steps`,
    /// the first case's ripple series for all: each lane's case, the lanes' plant, their
    /// state after the step, and the power flows' RK4 sums.
    fn ensemble_step<const L: usize>(
        m: impl MulAdd,
        cases: &[Case],
        steps: &[f64],
    ) -> (
        Vec<LaneCase>,
        ensemble::PlantLanes<L>,
        ensemble::StateLanes<L>,
        ensemble::FlowLanes<L>,
    ) {
        use crate::numerics::f64s::F64s;
        use ensemble::{InputLanes, PlantLanes, StateLanes};
        let (pistons, ripple) = (cases[0].pistons, cases[0].ripple);
        let lanes: Vec<_> = (0..L)
            .map(|i| {
                let h = steps[i % steps.len()];
                (
                    case_step(&cases[i % cases.len()].as_power(), pistons, ripple, h),
                    h,
                )
            })
            .collect();
        let mut plants = PlantLanes::<L>::default();
        let mut y = StateLanes::<L>::ZERO;
        let mut inputs = [InputLanes::<L>::ZERO; 3];
        let mut x_cmd = F64s::<L>::ZERO;
        for (i, ((plant, y0, u), h)) in lanes.iter().enumerate() {
            plants.set(i, plant, *h);
            y.set(i, y0);
            for (lanes, u) in inputs.iter_mut().zip(u) {
                let Load::Power(watts) = u.load else {
                    unreachable!("power loads only")
                };
                lanes.set(i, u.omega_in, u.alpha_in, watts);
            }
            x_cmd.0[i] = u[0].x_cmd;
        }
        let series = lanes[0].0.0.ripple;
        let flows = plants.rk4_step(
            m,
            &series,
            &mut y,
            x_cmd,
            [&inputs[0], &inputs[1], &inputs[2]],
        );
        (lanes, plants, y, flows)
    }

    /// The ensemble step on L lanes of cases against [`reference_step`] lane by lane, to
    /// the tolerances of [`assert_step_matches`].
    fn assert_ensemble_matches<const L: usize>(m: impl MulAdd, cases: &[Case], steps: &[f64]) {
        let (lanes, plants, y, flows) = ensemble_step::<L>(m, cases, steps);
        for (i, ((plant, y0, u), h)) in lanes.iter().enumerate() {
            let (expected, expected_powers) = reference_step(plant, y0, *h, [&u[0], &u[1], &u[2]]);
            let name = format!("lane {i} of {L}, h = {h}: {:?}", cases[i % cases.len()]);
            for (k, (a, b)) in y.get(i).iter().zip(expected.iter()).enumerate() {
                let scale = b.abs().max(1e-3);
                let diff = if k == THETA_P || k == THETA_M {
                    let period = plant.ripple.period();
                    let d = (a - b).rem_euclid(period);
                    d.min(period - d)
                } else {
                    (a - b).abs()
                };
                assert!(diff <= 1e-12 * scale, "{name}: state {k}: {a} against {b}");
            }
            // Each power flow to 1e-12 of the largest (the input power is a difference of
            // terms of that size, and cancels where the pressure is far past the relief).
            let powers = flows.get(i) * (1.0 / 6.0);
            let expected_powers = expected_powers.to_array();
            let largest = expected_powers.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for (k, (a, b)) in powers.to_array().iter().zip(expected_powers).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-12 * largest,
                    "{name}: power {k}: {a} against {b}"
                );
            }
            // A lane's stability is its own state's.
            let limit = 10.0 * plant.hydraulics.relief_pressure;
            let y_i = y.get(i);
            assert_eq!(
                plants.stable(&y).0[i],
                y_i[P].abs() <= limit && y_i[OMEGA_M].is_finite(),
                "{name}"
            );
        }
    }

    /// The ensemble step on L lanes of cases against the single fast step of each lane's
    /// case: every state variable and power sum the same to the bit.
    fn assert_ensemble_is_the_single_step<const L: usize>(
        m: impl MulAdd,
        cases: &[Case],
        steps: &[f64],
    ) {
        let (lanes, _, y, flows) = ensemble_step::<L>(m, cases, steps);
        for (i, ((plant, y0, u), h)) in lanes.iter().enumerate() {
            let mut single = *y0;
            let powers = plant.rk4_step(m, &mut single, &plant.step_size(*h), &u[0], &u[1], &u[2]);
            let bits = |v: &[f64]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            let name = format!("lane {i} of {L}, h = {h}: {:?}", cases[i % cases.len()]);
            assert_eq!(
                bits(y.get(i).as_slice()),
                bits(single.as_slice()),
                "{name}: state"
            );
            assert_eq!(
                bits(&flows.get(i).to_array()),
                bits(&powers.to_flows().to_array()),
                "{name}: powers"
            );
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Lane by lane, the ensemble step is the single fast step to the bit, and RK4 on
        /// `derivative` to 1e-12, for lanes that differ in every constant, state, input and
        /// step length (and share the ripple series), on 2, 4 and 8 lanes with either
        /// rounding; the cases reach every rare branch (relief, slow output, actuator at
        /// its limit or a stop, angles out of range).
        #[test]
        fn ensemble_step_is_the_single_step_and_rk4_on_the_derivative(
            cases in proptest::collection::vec(cases(), 8),
            steps in proptest::collection::vec(1e-6f64..4e-5, 1..4),
        ) {
            fn both<const L: usize>(m: impl MulAdd, cases: &[Case], steps: &[f64]) {
                assert_ensemble_is_the_single_step::<L>(m, cases, steps);
                assert_ensemble_matches::<L>(m, cases, steps);
            }
            both::<2>(Separate, &cases, &steps);
            both::<4>(Separate, &cases, &steps);
            both::<8>(Separate, &cases, &steps);
            if let Some(fused) = Fused::detect() {
                both::<4>(fused, &cases, &steps);
                both::<8>(fused, &cases, &steps);
            }
        }
    }

    #[test]
    fn on_speed_state_is_a_fixed_point_without_ripple() {
        let mut s = Scenario::default();
        s.hydraulics.ripple = false;
        let plant = Plant::new(&s);
        let omega_in = plant.input_omega(11000.0);
        let on = plant.on_speed(omega_in, Load::Power(30e3));
        let y = plant.initial_state(&on);
        let u = Inputs {
            omega_in,
            alpha_in: 0.0,
            load: Load::Power(30e3),
            x_cmd: on.actuator_m,
        };
        let (dy, signals, _) = plant.derivative(&y, &u);
        assert_relative_eq!(signals.omega_out, plant.omega_ref, max_relative = 1e-14);
        // Relative to the flows and torques that balance (about 1e-3 m³/s, 50 N·m).
        assert!((dy[P] * plant.hydraulics.capacitance).abs() < 1e-15);
        assert!(dy[OMEGA_M].abs() < 1e-10);
        assert_eq!(dy[X], 0.0);
    }
}
