//! The ensemble step: classical RK4 on [`Plant::derivative`]'s equations (MODEL.md §3,
//! §6) for L scenarios at once, one per lane of [`F64s`]. The lanes share the ripple
//! series (the piston count and whether ripple is on) and nothing else: every constant,
//! the step length, the inputs and the state are the lane's own.
//!
//! Written as the plain model is, equation by equation: a scenario's step is a chain of
//! dependent operations that leaves most of a vector register idle, and L scenarios side
//! by side fill it. The rare branches (the relief valve, the low-speed load limit, the
//! actuator's rate limit and stops) are lane-by-lane selects. The test
//! `ensemble_step_is_rk4_on_the_derivative` holds each lane to the reference RK4 on
//! `derivative`.

use super::{OMEGA_M, P, PowerFlows};
use super::{Plant, State, THETA_M, THETA_OUT, THETA_P, X};
use crate::hydraulics::Ripple;
use crate::numerics::f64s::{F64s, Mask};
use crate::numerics::lanes::MulAdd;

/// The drive's constants of L scenarios, lane by lane, with each one's step length.
#[derive(Debug, Clone, Copy)]
pub struct PlantLanes<const L: usize> {
    carrier_ratio: F64s<L>,
    ring_ratio: F64s<L>,
    pump_ratio: F64s<L>,
    /// c = N·S·R/π.
    displacement_coefficient: F64s<L>,
    motor_displacement: F64s<L>,
    leakage_coefficient: F64s<L>,
    relief_pressure: F64s<L>,
    relief_coefficient: F64s<L>,
    pump_viscous: F64s<L>,
    motor_viscous: F64s<L>,
    inv_capacitance: F64s<L>,
    inv_reflected_inertia: F64s<L>,
    generator_inertia: F64s<L>,
    windage: F64s<L>,
    min_load_speed: F64s<L>,
    inv_arm: F64s<L>,
    stroke: F64s<L>,
    inv_time_constant: F64s<L>,
    max_rate: F64s<L>,
    /// Ten relief settings: beyond it the run is unstable (MODEL.md §6).
    pressure_limit: F64s<L>,
    h: F64s<L>,
    /// The actuator's closed-form stages for this h: β_2, β_3, β_4 and the step's gain
    /// (see [`Servo::stages`](crate::actuator::Servo::stages)).
    lag: [F64s<L>; 4],
}

/// The integrated state of L scenarios (see [`State`]).
#[derive(Debug, Clone, Copy)]
pub struct StateLanes<const L: usize> {
    pub p: F64s<L>,
    pub omega_m: F64s<L>,
    pub theta_p: F64s<L>,
    pub theta_m: F64s<L>,
    pub theta_out: F64s<L>,
    pub x: F64s<L>,
}

/// The inputs of L scenarios at one instant (see [`Inputs`](super::Inputs)); the load is
/// electrical power, as in every transient run.
#[derive(Debug, Clone, Copy)]
pub struct InputLanes<const L: usize> {
    pub omega_in: F64s<L>,
    pub alpha_in: F64s<L>,
    /// P_L, W.
    pub power: F64s<L>,
}

/// The six power flows of L scenarios (see [`PowerFlows`]).
#[derive(Debug, Clone, Copy)]
pub struct FlowLanes<const L: usize> {
    pub input: F64s<L>,
    pub output: F64s<L>,
    pub leakage: F64s<L>,
    pub relief: F64s<L>,
    pub viscous: F64s<L>,
    pub windage: F64s<L>,
}

/// dy/dt of a stage, the actuator's apart (θ_out's rate ω_out only sums).
#[derive(Clone, Copy)]
struct Rates<const L: usize> {
    dp: F64s<L>,
    d_omega_m: F64s<L>,
    omega_p: F64s<L>,
    omega_m: F64s<L>,
    omega_out: F64s<L>,
}

impl<const L: usize> Rates<L> {
    /// self + w·k, lane by lane.
    #[inline(always)]
    fn add<M: MulAdd>(&mut self, m: M, w: f64, k: &Rates<L>) {
        let w = F64s::splat(w);
        self.dp = w.mul_add(m, k.dp, self.dp);
        self.d_omega_m = w.mul_add(m, k.d_omega_m, self.d_omega_m);
        self.omega_p = w.mul_add(m, k.omega_p, self.omega_p);
        self.omega_m = w.mul_add(m, k.omega_m, self.omega_m);
        self.omega_out = w.mul_add(m, k.omega_out, self.omega_out);
    }
}

impl<const L: usize> FlowLanes<L> {
    /// self + w·k, lane by lane.
    #[inline(always)]
    fn add<M: MulAdd>(&mut self, m: M, w: f64, k: &FlowLanes<L>) {
        let w = F64s::splat(w);
        self.input = w.mul_add(m, k.input, self.input);
        self.output = w.mul_add(m, k.output, self.output);
        self.leakage = w.mul_add(m, k.leakage, self.leakage);
        self.relief = w.mul_add(m, k.relief, self.relief);
        self.viscous = w.mul_add(m, k.viscous, self.viscous);
        self.windage = w.mul_add(m, k.windage, self.windage);
    }
}

impl<const L: usize> Default for PlantLanes<L> {
    /// Every lane the default scenario's drive at a 10-µs step: a lane with no scenario
    /// in it steps that, and nothing reads it.
    fn default() -> PlantLanes<L> {
        let plant = Plant::new(&crate::Scenario::default());
        let mut lanes = PlantLanes::zeroed();
        for i in 0..L {
            lanes.set(i, &plant, 1e-5);
        }
        lanes
    }
}

impl<const L: usize> PlantLanes<L> {
    fn zeroed() -> PlantLanes<L> {
        let z = F64s::ZERO;
        PlantLanes {
            carrier_ratio: z,
            ring_ratio: z,
            pump_ratio: z,
            displacement_coefficient: z,
            motor_displacement: z,
            leakage_coefficient: z,
            relief_pressure: z,
            relief_coefficient: z,
            pump_viscous: z,
            motor_viscous: z,
            inv_capacitance: z,
            inv_reflected_inertia: z,
            generator_inertia: z,
            windage: z,
            min_load_speed: z,
            inv_arm: z,
            stroke: z,
            inv_time_constant: z,
            max_rate: z,
            pressure_limit: z,
            h: z,
            lag: [z; 4],
        }
    }

    /// k_c, lane by lane.
    #[inline(always)]
    pub fn carrier_ratio(&self) -> F64s<L> {
        self.carrier_ratio
    }

    /// k_r, lane by lane.
    #[inline(always)]
    pub fn ring_ratio(&self) -> F64s<L> {
        self.ring_ratio
    }

    /// The step length h, lane by lane.
    #[inline(always)]
    pub fn h(&self) -> F64s<L> {
        self.h
    }

    /// Puts `plant`, stepping by h, in lane i.
    pub fn set(&mut self, i: usize, plant: &Plant, h: f64) {
        let hy = &plant.hydraulics;
        let servo = &plant.servo;
        for (lanes, value) in [
            (&mut self.carrier_ratio, plant.carrier_ratio),
            (&mut self.ring_ratio, plant.ring_ratio),
            (&mut self.pump_ratio, plant.pump_ratio),
            (
                &mut self.displacement_coefficient,
                hy.displacement_coefficient,
            ),
            (&mut self.motor_displacement, hy.motor_displacement),
            (&mut self.leakage_coefficient, hy.leakage_coefficient),
            (&mut self.relief_pressure, hy.relief_pressure),
            (&mut self.relief_coefficient, hy.relief_coefficient),
            (&mut self.pump_viscous, hy.pump_viscous),
            (&mut self.motor_viscous, hy.motor_viscous),
            (&mut self.inv_capacitance, plant.inv_capacitance),
            (&mut self.inv_reflected_inertia, plant.inv_reflected_inertia),
            (&mut self.generator_inertia, plant.generator_inertia),
            (&mut self.windage, plant.windage),
            (&mut self.min_load_speed, plant.min_load_speed),
            (&mut self.inv_arm, servo.inv_arm),
            (&mut self.stroke, servo.stroke),
            (&mut self.inv_time_constant, servo.inv_time_constant),
            (&mut self.max_rate, servo.max_rate),
            (&mut self.pressure_limit, 10.0 * hy.relief_pressure),
            (&mut self.h, h),
        ] {
            lanes.0[i] = value;
        }
        for (lanes, value) in self.lag.iter_mut().zip(servo.free_lag(h).coefficients()) {
            lanes.0[i] = value;
        }
    }

    /// One classical RK4 step of every lane: `start`, `mid` and `end` are the inputs at
    /// t, t + h/2 and t + h, `x_cmd` the held commands. Returns the power flows' RK4 sums
    /// P1 + 2·P2 + 2·P3 + P4 (W), of which h/6 is the step's energy. θ_p and θ_m are kept
    /// modulo the ripple period, x inside the stops, as [`Plant::rk4_step`] keeps them.
    #[inline(always)]
    pub fn rk4_step<M: MulAdd>(
        &self,
        m: M,
        ripple: &Ripple,
        y: &mut StateLanes<L>,
        x_cmd: F64s<L>,
        [start, mid, end]: [&InputLanes<L>; 3],
    ) -> FlowLanes<L> {
        let h = self.h;
        let half = h * 0.5;
        let y1 = *y;
        // The actuator's stages, and with them its step, first: nothing else feeds them.
        let (x, x_end) = self.actuator_stages(m, y1.x, x_cmd);
        // (R1)–(R4) of `rk4.rs`'s sheet, without its regrouping: y_k+1 = y_1 + a·h·f_k.
        let along = |a: F64s<L>, k: &Rates<L>, x: F64s<L>| StateLanes {
            p: a.mul_add(m, k.dp, y1.p),
            omega_m: a.mul_add(m, k.d_omega_m, y1.omega_m),
            theta_p: a.mul_add(m, k.omega_p, y1.theta_p),
            theta_m: a.mul_add(m, k.omega_m, y1.theta_m),
            theta_out: y1.theta_out,
            x,
        };
        // Σ w_k·f_k with w = 1, 2, 2, 1, kept as the stages go, so that a stage's values
        // die with it.
        let (k1, mut flows) = self.derivative(m, ripple, &y1, start);
        let mut sums = k1;
        let (k2, p2) = self.derivative(m, ripple, &along(half, &k1, x[1]), mid);
        sums.add(m, 2.0, &k2);
        flows.add(m, 2.0, &p2);
        let (k3, p3) = self.derivative(m, ripple, &along(half, &k2, x[2]), mid);
        sums.add(m, 2.0, &k3);
        flows.add(m, 2.0, &p3);
        let (k4, p4) = self.derivative(m, ripple, &along(h, &k3, x[3]), end);
        sums.add(m, 1.0, &k4);
        flows.add(m, 1.0, &p4);

        let sixth = h * (1.0 / 6.0);
        y.p = sixth.mul_add(m, sums.dp, y1.p);
        y.omega_m = sixth.mul_add(m, sums.d_omega_m, y1.omega_m);
        y.theta_p = ripple.wrap_lanes(sixth.mul_add(m, sums.omega_p, y1.theta_p));
        y.theta_m = ripple.wrap_lanes(sixth.mul_add(m, sums.omega_m, y1.theta_m));
        y.theta_out = sixth.mul_add(m, sums.omega_out, y1.theta_out);
        y.x = x_end.limit(self.stroke);
        flows
    }

    /// [`Plant::derivative`] in every lane: the rates of MODEL.md §3 and the power flows
    /// of §8 (θ_out is not read).
    #[inline(always)]
    fn derivative<M: MulAdd>(
        &self,
        m: M,
        ripple: &Ripple,
        y: &StateLanes<L>,
        u: &InputLanes<L>,
    ) -> (Rates<L>, FlowLanes<L>) {
        let (p, omega_m) = (y.p, y.omega_m);
        // §3 kinematics.
        let omega_out = self
            .carrier_ratio
            .mul_add(m, u.omega_in, self.ring_ratio * omega_m);
        let omega_p = self.pump_ratio * u.omega_in;
        // §3 swash plate: tan γ = sin γ/cos γ, sin γ = x/arm within the stops.
        let sin_gamma = (y.x * self.inv_arm).limit(F64s::splat(1.0));
        let cos2_gamma = (-sin_gamma).mul_add(m, sin_gamma, F64s::splat(1.0));
        let tan_gamma = cos2_gamma.sqrt() * (sin_gamma / cos2_gamma);
        let pump_displacement = self.displacement_coefficient * tan_gamma;
        // §3 ripple factor, eq. (8).
        let (r_p, r_m) = (
            ripple.factor_lanes(m, y.theta_p),
            ripple.factor_lanes(m, y.theta_m),
        );

        // Flows: eq. (3) for the pump, eq. (4) for the motor, eq. (5) for the leakage,
        // and the relief valve beyond its setting.
        let pump_flow = pump_displacement * omega_p * r_p;
        let motor_flow = self.motor_displacement * omega_m * r_m;
        let leakage_flow = self.leakage_coefficient * p;
        let relief_flow = (self.relief_coefficient
            * (p.abs() - self.relief_pressure).larger(F64s::ZERO))
        .copysign(p);
        let dp = (pump_flow - motor_flow - leakage_flow - relief_flow) * self.inv_capacitance;

        // Torques: eq. (8) with the mean of eq. (9) corrected to D_m·p; the power load
        // limited below a quarter of the reference speed.
        let load_torque = u.power / omega_out.larger(self.min_load_speed);
        let motor_torque = self.motor_displacement * p * r_m;
        let (k_r, k_c) = (self.ring_ratio, self.carrier_ratio);
        let output_drag = self.windage.mul_add(m, omega_out, load_torque)
            + self.generator_inertia * k_c * u.alpha_in;
        let d_omega_m = ((-self.motor_viscous).mul_add(m, omega_m, motor_torque)
            - k_r * output_drag)
            * self.inv_reflected_inertia;

        let d_omega_out = k_c.mul_add(m, u.alpha_in, k_r * d_omega_m);
        let output_torque = self.generator_inertia.mul_add(
            m,
            d_omega_out,
            self.windage.mul_add(m, omega_out, load_torque),
        );
        let pump_torque = pump_displacement * p * r_p + self.pump_viscous * omega_p;
        let input_torque = k_c.mul_add(m, output_torque, self.pump_ratio * pump_torque);

        let rates = Rates {
            dp,
            d_omega_m,
            omega_p,
            omega_m,
            omega_out,
        };
        let flows = FlowLanes {
            input: input_torque * u.omega_in,
            output: load_torque * omega_out,
            leakage: leakage_flow * p,
            relief: relief_flow * p,
            viscous: (self.pump_viscous * omega_p).mul_add(
                m,
                omega_p,
                self.motor_viscous * omega_m * omega_m,
            ),
            windage: self.windage * omega_out * omega_out,
        };
        (rates, flows)
    }

    /// [`Servo::stages`](crate::actuator::Servo::stages) in every lane: RK4's four stage
    /// positions over the step from x1 under the held command, and the step's end (before
    /// the stops clamp it). Where every lane is away from the rate limit and the stops,
    /// the closed form of the free lag; elsewhere RK4's walk on the rate.
    #[inline(always)]
    fn actuator_stages<M: MulAdd>(
        &self,
        m: M,
        x1: F64s<L>,
        command: F64s<L>,
    ) -> ([F64s<L>; 4], F64s<L>) {
        let d = command - x1;
        let free = (d * self.inv_time_constant)
            .abs()
            .le(self.max_rate)
            .and(x1.abs().lt(self.stroke))
            .and(command.abs().lt(self.stroke));
        if free.all() {
            let [b2, b3, b4, gain] = self.lag;
            let stage = |b: F64s<L>| b.mul_add(m, d, x1);
            (
                [x1, stage(b2), stage(b3), stage(b4)],
                gain.mul_add(m, d, x1),
            )
        } else {
            let h = self.h;
            let half = h * 0.5;
            let v1 = self.actuator_rate(x1, command);
            let x2 = half.mul_add(m, v1, x1);
            let v2 = self.actuator_rate(x2, command);
            let x3 = half.mul_add(m, v2, x1);
            let v3 = self.actuator_rate(x3, command);
            let x4 = h.mul_add(m, v3, x1);
            let v4 = self.actuator_rate(x4, command);
            let sum = F64s::splat(2.0).mul_add(m, v2 + v3, v1 + v4);
            ([x1, x2, x3, x4], (h * (1.0 / 6.0)).mul_add(m, sum, x1))
        }
    }

    /// [`Servo::rate`](crate::actuator::Servo::rate) in every lane: the lag towards the
    /// command, rate-limited, and 0 into a stop.
    #[inline(always)]
    fn actuator_rate(&self, x: F64s<L>, command: F64s<L>) -> F64s<L> {
        let rate = ((command - x) * self.inv_time_constant).limit(self.max_rate);
        let zero = F64s::ZERO;
        let into_stop =
            (x.ge(self.stroke).and(rate.gt(zero))).or(x.le(-self.stroke).and(rate.lt(zero)));
        into_stop.select(zero, rate)
    }

    /// Lane by lane, whether the state is finite and |p| within ten relief settings
    /// ([`check_stable`](crate::sim)'s test, on p and ω_m for the same reasons).
    #[allow(clippy::eq_op)] // v − v is the finiteness test
    #[inline(always)]
    pub fn stable(&self, y: &StateLanes<L>) -> Mask<L> {
        y.p.abs()
            .le(self.pressure_limit)
            .and((y.omega_m - y.omega_m).le(F64s::ZERO))
    }
}

impl<const L: usize> StateLanes<L> {
    pub const ZERO: StateLanes<L> = StateLanes {
        p: F64s::ZERO,
        omega_m: F64s::ZERO,
        theta_p: F64s::ZERO,
        theta_m: F64s::ZERO,
        theta_out: F64s::ZERO,
        x: F64s::ZERO,
    };

    /// Lane i as a [`State`].
    #[inline(always)]
    pub fn get(&self, i: usize) -> State {
        State::from([
            self.p.0[i],
            self.omega_m.0[i],
            self.theta_p.0[i],
            self.theta_m.0[i],
            self.theta_out.0[i],
            self.x.0[i],
        ])
    }

    /// Puts `y` in lane i.
    pub fn set(&mut self, i: usize, y: &State) {
        self.p.0[i] = y[P];
        self.omega_m.0[i] = y[OMEGA_M];
        self.theta_p.0[i] = y[THETA_P];
        self.theta_m.0[i] = y[THETA_M];
        self.theta_out.0[i] = y[THETA_OUT];
        self.x.0[i] = y[X];
    }
}

impl<const L: usize> InputLanes<L> {
    pub const ZERO: InputLanes<L> = InputLanes {
        omega_in: F64s::ZERO,
        alpha_in: F64s::ZERO,
        power: F64s::ZERO,
    };

    /// Puts (ω_in, α_in, P_L) in lane i.
    #[inline(always)]
    pub fn set(&mut self, i: usize, omega_in: f64, alpha_in: f64, power: f64) {
        self.omega_in.0[i] = omega_in;
        self.alpha_in.0[i] = alpha_in;
        self.power.0[i] = power;
    }
}

impl<const L: usize> FlowLanes<L> {
    /// Every flow v in every lane.
    pub const fn splat(v: f64) -> FlowLanes<L> {
        let v = F64s::splat(v);
        FlowLanes {
            input: v,
            output: v,
            leakage: v,
            relief: v,
            viscous: v,
            windage: v,
        }
    }

    /// Puts `flows` in lane i.
    pub fn set(&mut self, i: usize, flows: &PowerFlows) {
        self.input.0[i] = flows.input;
        self.output.0[i] = flows.output;
        self.leakage.0[i] = flows.leakage;
        self.relief.0[i] = flows.relief;
        self.viscous.0[i] = flows.viscous;
        self.windage.0[i] = flows.windage;
    }

    #[cfg(test)]
    pub(crate) fn with_input(self, input: F64s<L>) -> FlowLanes<L> {
        FlowLanes { input, ..self }
    }

    #[cfg(test)]
    pub(crate) fn with_output(self, output: F64s<L>) -> FlowLanes<L> {
        FlowLanes { output, ..self }
    }

    /// Lane i's six.
    #[inline(always)]
    pub fn get(&self, i: usize) -> PowerFlows {
        PowerFlows {
            input: self.input.0[i],
            output: self.output.0[i],
            leakage: self.leakage.0[i],
            relief: self.relief.0[i],
            viscous: self.viscous.0[i],
            windage: self.windage.0[i],
        }
    }
}
