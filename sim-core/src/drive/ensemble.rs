//! The ensemble step: [`Plant::rk4_step`] for L scenarios at once, one per lane of
//! [`F64s`]. The lanes share the ripple series (the piston count and whether ripple is
//! on) and nothing else: every constant, the step length, the inputs and the state are
//! the lane's own.
//!
//! A scenario's step is a chain of dependent operations that leaves most of a vector
//! register idle; L scenarios side by side fill it. Lane by lane this is the single step
//! of `rk4.rs`, operation for operation in the same order (its algebra sheet, S1–S7 and
//! R1–R4, names the equations), so that a lane's results are the single run's to the
//! bit: where the single step branches (the actuator's free lag or walk, the ripple's
//! reduction, the angles' wrap, the relief valve, the low-speed load limit), the lanes
//! take both ways where they differ and select. The test
//! `ensemble_step_is_the_single_step_and_rk4_on_the_derivative` holds it to `rk4.rs` to
//! the bit and to the plain RK4 on `derivative` to 1e-12.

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
    /// (B_m + k_r²·B_g)/J.
    omega_m_damping: F64s<L>,
    generator_inertia: F64s<L>,
    windage: F64s<L>,
    min_load_speed: F64s<L>,
    inv_arm: F64s<L>,
    stroke: F64s<L>,
    inv_time_constant: F64s<L>,
    max_rate: F64s<L>,
    /// Ten relief settings: beyond it the run is unstable (MODEL.md §6).
    pressure_limit: F64s<L>,
    /// h, h/2 and h/6 as [`StepSize`](super::StepSize) has them.
    h: F64s<L>,
    half: F64s<L>,
    sixth: F64s<L>,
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

/// One stage's rates and power flows in every lane (`rk4.rs`'s `Stage`, its pairs apart).
#[derive(Clone, Copy)]
struct Stage<const L: usize> {
    dp: F64s<L>,
    d_omega_m: F64s<L>,
    /// dω_m/dt without the power load's part.
    free_rate: F64s<L>,
    /// k_r·P_L/J: dω_m/dt = free_rate − load_rate/ω_out.
    load_rate: F64s<L>,
    inv_omega_out: F64s<L>,
    /// Input and output power, W, without the pump's viscous loss.
    input: F64s<L>,
    output: F64s<L>,
    /// p² and ω_m², of which the step's sums make K·p² and B_m·ω_m².
    p2: F64s<L>,
    omega_m2: F64s<L>,
    relief: F64s<L>,
    windage: F64s<L>,
}

/// The RK4 sums Σ w_k·(stage k's value), w = 1, 2, 2, 1, kept as the stages go (`rk4.rs`'s
/// `Sums`, its pairs apart).
struct Sums<const L: usize> {
    dp: F64s<L>,
    d_omega_m: F64s<L>,
    omega_m: F64s<L>,
    omega_out: F64s<L>,
    input: F64s<L>,
    output: F64s<L>,
    p2: F64s<L>,
    omega_m2: F64s<L>,
    relief: F64s<L>,
    windage: F64s<L>,
}

impl<const L: usize> Sums<L> {
    #[inline(always)]
    fn zero() -> Sums<L> {
        let z = F64s::ZERO;
        Sums {
            dp: z,
            d_omega_m: z,
            omega_m: z,
            omega_out: z,
            input: z,
            output: z,
            p2: z,
            omega_m2: z,
            relief: z,
            windage: z,
        }
    }

    #[inline(always)]
    fn add<M: MulAdd>(
        &mut self,
        m: M,
        k: &Stage<L>,
        omega_m: F64s<L>,
        omega_out: F64s<L>,
        weight: f64,
    ) {
        let w = F64s::splat(weight);
        let add = |sum: &mut F64s<L>, v: F64s<L>| *sum = w.mul_add(m, v, *sum);
        add(&mut self.dp, k.dp);
        add(&mut self.d_omega_m, k.d_omega_m);
        add(&mut self.omega_m, omega_m);
        add(&mut self.omega_out, omega_out);
        add(&mut self.input, k.input);
        add(&mut self.output, k.output);
        add(&mut self.p2, k.p2);
        add(&mut self.omega_m2, k.omega_m2);
        add(&mut self.relief, k.relief);
        add(&mut self.windage, k.windage);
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
            omega_m_damping: z,
            generator_inertia: z,
            windage: z,
            min_load_speed: z,
            inv_arm: z,
            stroke: z,
            inv_time_constant: z,
            max_rate: z,
            pressure_limit: z,
            h: z,
            half: z,
            sixth: z,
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

    /// h/6, lane by lane.
    #[inline(always)]
    pub fn sixth(&self) -> F64s<L> {
        self.sixth
    }

    /// Lane i's step instead: its length and what the step derives from it (a part of a
    /// split step, then the whole step again).
    #[inline(always)]
    pub fn set_step(&mut self, i: usize, step: &super::StepSize) {
        self.h.0[i] = step.h;
        self.half.0[i] = step.half;
        self.sixth.0[i] = step.sixth;
        for (lanes, value) in self.lag.iter_mut().zip(step.lag.coefficients()) {
            lanes.0[i] = value;
        }
    }

    /// Puts `plant`, stepping by h, in lane i.
    pub fn set(&mut self, i: usize, plant: &Plant, h: f64) {
        let step = plant.step_size(h);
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
            (&mut self.omega_m_damping, plant.omega_m_damping),
            (&mut self.generator_inertia, plant.generator_inertia),
            (&mut self.windage, plant.windage),
            (&mut self.min_load_speed, plant.min_load_speed),
            (&mut self.inv_arm, servo.inv_arm),
            (&mut self.stroke, servo.stroke),
            (&mut self.inv_time_constant, servo.inv_time_constant),
            (&mut self.max_rate, servo.max_rate),
            (&mut self.pressure_limit, 10.0 * hy.relief_pressure),
            (&mut self.h, h),
            (&mut self.half, step.half),
            (&mut self.sixth, step.sixth),
        ] {
            lanes.0[i] = value;
        }
        for (lanes, value) in self.lag.iter_mut().zip(step.lag.coefficients()) {
            lanes.0[i] = value;
        }
    }

    /// [`Plant::rk4_step`] in every lane: one classical RK4 step, `start`, `mid` and `end`
    /// the inputs at t, t + h/2 and t + h, `x_cmd` the held commands. Returns the power
    /// flows' RK4 sums P1 + 2·P2 + 2·P3 + P4 (W), of which h/6 is the step's energy.
    /// Lane by lane the operations of `rk4.rs`, in its order; see its sheet for the
    /// equations (R1)–(R4) and (S1)–(S7) named below.
    #[inline(always)]
    pub fn rk4_step<M: MulAdd>(
        &self,
        m: M,
        ripple: &Ripple,
        y: &mut StateLanes<L>,
        x_cmd: F64s<L>,
        [start, mid, end]: [&InputLanes<L>; 3],
    ) -> FlowLanes<L> {
        let (h, half, sixth) = (self.h, self.half, self.sixth);
        let (c, k_r) = (self.displacement_coefficient, self.ring_ratio);

        // (S2) and (S6): the actuator's stages, and with them its step, first: nothing
        // else feeds them.
        let ([x1, x2, x3, x4], x_end) = self.actuator_stages(m, y.x, x_cmd);
        y.x = x_end.limit(self.stroke);
        let (c_tan_gamma1, c_tan_gamma2) = (c * self.tan_angle(m, x1), c * self.tan_angle(m, x2));
        let (tan_gamma3, tan_gamma4) = (self.tan_angle(m, x3), self.tan_angle(m, x4));

        let (p1, omega_m1, theta_p, theta_m) = (y.p, y.omega_m, y.theta_p, y.theta_m);
        let (omega_p_start, omega_p_mid, omega_p_end) = (
            self.pump_ratio * start.omega_in,
            self.pump_ratio * mid.omega_in,
            self.pump_ratio * end.omega_in,
        );
        // (S3) and (R3): the ripple's angles less half its period, at the step's start.
        let half_period = ripple.half_period();
        let (motor_phase, pump_phase) = (theta_m - half_period, theta_p - half_period);
        let (pump_ripple1, pump_ripple2) =
            ripple.factors_centred_lanes(m, pump_phase, half.mul_add(m, omega_p_start, pump_phase));
        let (pump_disp1, pump_disp2) = (c_tan_gamma1 * pump_ripple1, c_tan_gamma2 * pump_ripple2);
        let (motor_ripple1, motor_ripple2) =
            ripple.factors_centred_lanes(m, motor_phase, half.mul_add(m, omega_m1, motor_phase));
        let four = F64s::splat(4.0);
        y.theta_p = ripple.wrap_lanes(sixth.mul_add(
            m,
            four.mul_add(m, omega_p_mid, omega_p_start + omega_p_end),
            theta_p,
        ));

        // (R1), (R2), (R4): the stages, their sums kept as they go.
        let mut sums = Sums::zero();
        let omega_out1 = k_r.mul_add(m, omega_m1, self.carrier_ratio * start.omega_in);
        let k1 = self.stage(
            m,
            p1,
            omega_m1,
            omega_out1,
            motor_ripple1,
            pump_disp1,
            start,
        );
        sums.add(m, &k1, omega_m1, omega_out1, 1.0);
        let (p2, omega_m2, omega_out2) = self.advance(m, p1, omega_m1, mid, half, &k1);
        let (motor_ripple3, pump_ripple3) = ripple.factors_centred_lanes(
            m,
            half.mul_add(m, omega_m2, motor_phase),
            half.mul_add(m, omega_p_mid, pump_phase),
        );
        let k2 = self.stage(m, p2, omega_m2, omega_out2, motor_ripple2, pump_disp2, mid);
        sums.add(m, &k2, omega_m2, omega_out2, 2.0);
        let (p3, omega_m3, omega_out3) = self.advance(m, p1, omega_m1, mid, half, &k2);
        let (motor_ripple4, pump_ripple4) = ripple.factors_centred_lanes(
            m,
            h.mul_add(m, omega_m3, motor_phase),
            h.mul_add(m, omega_p_mid, pump_phase),
        );
        let pump_disp3 = c * tan_gamma3 * pump_ripple3;
        let k3 = self.stage(m, p3, omega_m3, omega_out3, motor_ripple3, pump_disp3, mid);
        sums.add(m, &k3, omega_m3, omega_out3, 2.0);
        let (p4, omega_m4, omega_out4) = self.advance(m, p1, omega_m1, end, h, &k3);
        let pump_disp4 = c * tan_gamma4 * pump_ripple4;
        let k4 = self.stage(m, p4, omega_m4, omega_out4, motor_ripple4, pump_disp4, end);
        sums.add(m, &k4, omega_m4, omega_out4, 1.0);

        y.p = sixth.mul_add(m, sums.dp, p1);
        y.omega_m = sixth.mul_add(m, sums.d_omega_m, omega_m1);
        y.theta_m = ripple.wrap_lanes(sixth.mul_add(m, sums.omega_m, theta_m));
        y.theta_out = sixth.mul_add(m, sums.omega_out, y.theta_out);

        // B_p·ω_p² depends on the inputs alone: once a step, into the input and viscous
        // power.
        let pump_viscous = self.pump_viscous
            * four.mul_add(
                m,
                omega_p_mid * omega_p_mid,
                omega_p_start.mul_add(m, omega_p_start, omega_p_end * omega_p_end),
            );
        FlowLanes {
            input: sums.input + pump_viscous,
            output: sums.output + 0.0,
            leakage: self.leakage_coefficient * sums.p2 + 0.0,
            viscous: self.motor_viscous * sums.omega_m2 + pump_viscous,
            relief: sums.relief,
            windage: sums.windage,
        }
    }

    /// tan γ for actuator position x (S2): [`Servo::tan_angles`](crate::actuator::Servo)
    /// lane by lane.
    #[inline(always)]
    fn tan_angle<M: MulAdd>(&self, m: M, x: F64s<L>) -> F64s<L> {
        let one = F64s::splat(1.0);
        let s = (x * self.inv_arm).limit(one);
        let w = (-s).mul_add(m, s, one);
        w.sqrt() * (s / w)
    }

    /// One stage's rates and power flows (S4), (S5), (S7) at (p, ω_m, ω_out), with the
    /// motor ripple r_m and the pump displacement c·tan γ·r_p: `rk4.rs`'s `stage`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn stage<M: MulAdd>(
        &self,
        m: M,
        p: F64s<L>,
        omega_m: F64s<L>,
        omega_out: F64s<L>,
        motor_ripple: F64s<L>,
        pump_displacement: F64s<L>,
        u: &InputLanes<L>,
    ) -> Stage<L> {
        // 1/max(ω_out, ω_ref/4): the single step's two branches give this same value.
        let inv_omega_out = F64s::splat(1.0) / omega_out.larger(self.min_load_speed);
        let motor_displacement = self.motor_displacement * motor_ripple;
        let pump_flow = pump_displacement * (self.pump_ratio * u.omega_in);
        // `Loop::relief_flow`: open beyond the setting.
        let over = p.abs() - self.relief_pressure;
        let relief_flow = p
            .abs()
            .gt(self.relief_pressure)
            .select((self.relief_coefficient * over).copysign(p), F64s::ZERO);
        let dp = (-motor_displacement).mul_add(
            m,
            omega_m,
            (-self.leakage_coefficient).mul_add(m, p, pump_flow - relief_flow),
        ) * self.inv_capacitance;
        let carrier_speed = self.carrier_ratio * u.omega_in;
        let inertial_torque = self.generator_inertia * self.carrier_ratio * u.alpha_in;
        // A power load's fixed torque is −0, which a sum leaves out, as there.
        let fixed_torque = F64s::splat(-0.0);
        let free_rate = (-(self.ring_ratio * self.inv_reflected_inertia)).mul_add(
            m,
            self.windage.mul_add(m, carrier_speed, inertial_torque) + fixed_torque,
            (motor_displacement * self.inv_reflected_inertia).mul_add(
                m,
                p,
                -(self.omega_m_damping * omega_m),
            ),
        );
        let load_rate = self.ring_ratio * self.inv_reflected_inertia * u.power;
        let d_omega_m = (-load_rate).mul_add(m, inv_omega_out, free_rate);

        let load_torque = u.power.mul_add(m, inv_omega_out, fixed_torque);
        let windage_torque = self.windage * omega_out;
        let output_torque = (self.generator_inertia * self.ring_ratio).mul_add(
            m,
            d_omega_m,
            (windage_torque + inertial_torque) + load_torque,
        );
        Stage {
            dp,
            d_omega_m,
            free_rate,
            load_rate,
            inv_omega_out,
            input: output_torque.mul_add(m, carrier_speed, pump_flow * p),
            output: load_torque.mul_add(m, omega_out, F64s::ZERO),
            p2: p * p,
            omega_m2: omega_m * omega_m,
            relief: relief_flow * p,
            windage: windage_torque * omega_out,
        }
    }

    /// The next stage's p, ω_m and ω_out, a·h on from the step's start along stage k's
    /// rates (R1), (R2): `rk4.rs`'s `advance`.
    #[inline(always)]
    fn advance<M: MulAdd>(
        &self,
        m: M,
        p1: F64s<L>,
        omega_m1: F64s<L>,
        u: &InputLanes<L>,
        a: F64s<L>,
        k: &Stage<L>,
    ) -> (F64s<L>, F64s<L>, F64s<L>) {
        let k_r = self.ring_ratio;
        let load_step = a * k.load_rate;
        let omega_m_rest = a.mul_add(m, k.free_rate, omega_m1);
        let omega_out_rest = (k_r * a).mul_add(
            m,
            k.free_rate,
            k_r.mul_add(m, omega_m1, self.carrier_ratio * u.omega_in),
        );
        (
            a.mul_add(m, k.dp, p1),
            (-load_step).mul_add(m, k.inv_omega_out, omega_m_rest),
            (-(k_r * load_step)).mul_add(m, k.inv_omega_out, omega_out_rest),
        )
    }

    /// [`Servo::stages`](crate::actuator::Servo::stages) in every lane: RK4's four stage
    /// positions over the step from x1 under the held command, and the step's end (before
    /// the stops clamp it). Away from the rate limit and the stops, the closed form of the
    /// free lag; elsewhere RK4's walk on the rate, lane by lane, so that a lane's result
    /// never depends on the other lanes'. When every lane is free, which is nearly
    /// always, the walk is not computed.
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
        let [b2, b3, b4, gain] = self.lag;
        let stage = |b: F64s<L>| b.mul_add(m, d, x1);
        let closed = (
            [stage(F64s::ZERO), stage(b2), stage(b3), stage(b4)],
            gain.mul_add(m, d, x1),
        );
        if free.all() {
            return closed;
        }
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
        let walk = ([x1, x2, x3, x4], (h / 6.0).mul_add(m, sum, x1));
        (
            std::array::from_fn(|k| free.select(closed.0[k], walk.0[k])),
            free.select(closed.1, walk.1),
        )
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

    /// Lane by lane, whether the step from y, with the inputs `start` at its start, may
    /// hold a cusp of the ripple: whether the pump's or the motor's angle, turning 1.5 h at
    /// its start speed, would leave [0, period). That is [`Ripple::cusp_within`]'s first
    /// test by the same operations, so a lane it passes over has no cusp in its step;
    /// [`Plant::cusps_within`] tells of the others (the test
    /// `a_lane_passed_over_has_no_cusp` holds it to that).
    #[inline(always)]
    pub fn may_cross_cusps(
        &self,
        ripple: &Ripple,
        y: &StateLanes<L>,
        start: &InputLanes<L>,
    ) -> Mask<L> {
        // Twice half the period: the period, exactly.
        let period = F64s::splat(2.0 * ripple.half_period());
        let h = self.h;
        // `Ripple::cusp_within`'s end angle θ + h·(ω + ½·α·h), the same operations in the
        // same order, so that a lane it passes over is one that finds no cusp.
        let stays = |theta: F64s<L>, omega: F64s<L>, alpha: F64s<L>| {
            let end = theta + h * (omega + F64s::splat(0.5) * alpha * h);
            end.lt(period).and(end.ge(F64s::ZERO))
        };
        let pump = stays(
            y.theta_p,
            self.pump_ratio * start.omega_in,
            self.pump_ratio * start.alpha_in,
        );
        !pump.and(stays(y.theta_m, y.omega_m, F64s::ZERO))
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

    /// `yes` in the lanes where `mask` holds, `no` elsewhere.
    #[inline(always)]
    pub fn select(mask: Mask<L>, yes: &StateLanes<L>, no: &StateLanes<L>) -> StateLanes<L> {
        StateLanes {
            p: mask.select(yes.p, no.p),
            omega_m: mask.select(yes.omega_m, no.omega_m),
            theta_p: mask.select(yes.theta_p, no.theta_p),
            theta_m: mask.select(yes.theta_m, no.theta_m),
            theta_out: mask.select(yes.theta_out, no.theta_out),
            x: mask.select(yes.x, no.x),
        }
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

    /// `yes` in the lanes where `mask` holds, `no` elsewhere.
    #[inline(always)]
    pub fn select(mask: Mask<L>, yes: &InputLanes<L>, no: &InputLanes<L>) -> InputLanes<L> {
        InputLanes {
            omega_in: mask.select(yes.omega_in, no.omega_in),
            alpha_in: mask.select(yes.alpha_in, no.alpha_in),
            power: mask.select(yes.power, no.power),
        }
    }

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    /// Every lane whose step `Plant::cusps_within` splits, `may_cross_cusps` flags, and it
    /// passes over most of the others: angles all over the period (and near its ends),
    /// turning forward and back, speeding up and slowing down, at steps from 1 µs to
    /// 0.2 ms, 7 and 9 pistons.
    #[test]
    fn a_lane_passed_over_has_no_cusp() {
        let (mut split, mut flagged, mut lanes_seen) = (0, 0, 0);
        for pistons in [7, 9] {
            let mut s = Scenario::default();
            s.hydraulics.pistons = pistons;
            s.drive.pump_ratio = 1.2;
            let plant = Plant::new(&s);
            let period = plant.ripple.period();
            let mut plants = PlantLanes::<4>::default();
            let steps = [1e-6, 1e-5, 1e-4, 2e-4];
            for (i, h) in steps.into_iter().enumerate() {
                plants.set(i, &plant, h);
            }
            for k in 1..400 {
                // Angles spread over (0, period), more of them near its ends.
                let u = f64::from(k) / 400.0;
                let theta = period * (0.5 - 0.5 * (std::f64::consts::PI * u).cos());
                for (omega_in, omega_m, alpha_in) in [
                    (600.0, 300.0, 0.0),
                    (900.0, -250.0, 4_000.0),
                    (450.0, 0.0, -9_000.0),
                    (1_200.0, 1_500.0, 0.0),
                    // An input so fast to speed up that at the longer steps the pump
                    // reaches a cusp its start speed alone would not.
                    (450.0, 0.0, 3.0e6),
                ] {
                    let mut y = StateLanes::<4>::ZERO;
                    let mut start = InputLanes::<4>::ZERO;
                    let mut state = State::zeros();
                    state[THETA_P] = theta;
                    state[THETA_M] = period - theta;
                    state[OMEGA_M] = omega_m;
                    for i in 0..4 {
                        y.set(i, &state);
                        start.set(i, omega_in, alpha_in, 0.0);
                    }
                    let may = plants.may_cross_cusps(&plant.ripple, &y, &start);
                    for (i, h) in steps.into_iter().enumerate() {
                        let cusps = plant.cusps_within(&y.get(i), omega_in, alpha_in, h);
                        lanes_seen += 1;
                        flagged += usize::from(may.0[i]);
                        if cusps[0] < h {
                            split += 1;
                            assert!(
                                may.0[i],
                                "{pistons} pistons, h = {h}, θ = {theta}, ω_in = {omega_in}, \
                                 ω_m = {omega_m}: a cusp at {cusps:?} passed over"
                            );
                        }
                    }
                }
            }
        }
        // The sweep met cusps, and the test let through few lanes without one.
        assert!(split > 100, "{split} split lanes");
        assert!(
            flagged < 2 * split,
            "{flagged} flagged for {split} split of {lanes_seen}"
        );
    }
}
