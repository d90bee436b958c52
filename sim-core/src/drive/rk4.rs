//! The fast RK4 step of the drive: [`Plant::derivative`](super::Plant::derivative)'s
//! equations (MODEL.md §3) arranged for speed, held to the plain RK4 on `derivative` by the
//! tests `fast_step_is_rk4_on_the_derivative` and `…_everywhere`.
//!
//! # Algebra sheet
//!
//! One stage at (p, ω_m) with that stage's inputs (ω_in, α_in, the load P_L or T_torque, x),
//! J = J_m + k_r²·J_g:
//!
//! - (S1) ω_out = k_c·ω_in + k_r·ω_m, ω_p = k_p·ω_in (§3 kinematics).
//! - (S2) c·tan γ from x (§3 swash plate): `c_tan_gamma12`, `tan_gamma3`, `tan_gamma4`.
//! - (S3) r_p = r(θ_p), r_m = r(θ_m) (§3 ripple factor): `pump_ripple*`, `motor_ripple*`;
//!   `pump_disp*` = c·tan γ·r_p.
//! - (S4) dp/dt = (c·tan γ·r_p·ω_p − D_m·r_m·ω_m − K·p − Q_r(p))/C_h (§3, first state
//!   equation): `dp`.
//! - (S5) dω_m/dt = free_rate − load_rate/ω_out*, with ω_out* = max(ω_out, ω_ref/4),
//!   load_rate = k_r·P_L/J and
//!   free_rate = (D_m·r_m/J)·p − ((B_m + k_r²·B_g)/J)·ω_m − (k_r/J)·(B_g·k_c·ω_in +
//!   J_g·k_c·α_in + T_torque): §3's J·dω_m/dt = D_m·p·r_m − B_m·ω_m − k_r·(T_L + B_g·ω_out +
//!   J_g·k_c·α_in) with ω_out expanded by (S1) and T_L = P_L/ω_out* + T_torque.
//! - (S6) dθ_p/dt = ω_p, dθ_m/dt = ω_m, dθ_out/dt = ω_out; dx/dt from the actuator
//!   (`Servo::stages`).
//! - (S7) Power flows (§8): input = k_c·T_out·ω_in + Q_p·p + B_p·ω_p² (that is T_in·ω_in, with
//!   T_out = T_L + B_g·ω_out + J_g·(k_c·α_in + k_r·dω_m/dt)), output = T_L·ω_out,
//!   leakage = K·p², relief = Q_r·p, viscous = B_p·ω_p² + B_m·ω_m², windage = B_g·ω_out².
//!
//! RK4 (§6), stage k + 1 at a·h from the step's start (a = ½, ½, 1), along stage k's rates:
//!
//! - (R1) p_{k+1} = p_1 + a·h·dp_k.
//! - (R2) ω_m,k+1 = (ω_m,1 + a·h·free_rate_k) − a·h·load_rate_k·(1/ω_out*_k), and ω_out,k+1 =
//!   (k_c·ω_in,k+1 + k_r·ω_m,1 + k_r·a·h·free_rate_k) − k_r·a·h·load_rate_k·(1/ω_out*_k): (S1)
//!   regrouped so that the chain through 1/ω_out is one multiply-add (`advance`).
//! - (R3) θ_p depends on the inputs only: θ_p,end = θ_p + h/6·(ω_p,start + 4·ω_p,mid +
//!   ω_p,end), and its stages' ripple phases are known before any stage.
//! - (R4) y_end = y_1 + h/6·Σ w_k·f_k with w = 1, 2, 2, 1 (`Sums`); θ_p and θ_m are kept
//!   modulo the ripple period (`Ripple::wrap`), and B_p·ω_p², which depends on the inputs
//!   alone, is added to the input and viscous power once a step.

use super::*;

impl Plant {
    /// One classical RK4 step of length h = `step.h` on [`Plant::derivative`]; `start`,
    /// `mid` and `end` are the inputs at t, t + h/2 and t + h. Returns the power flows'
    /// RK4 sums P1 + 2·P2 + 2·P3 + P4 (W), of which h/6 is the step's energy. θ_p and θ_m
    /// are kept modulo the ripple period.
    ///
    /// The same equations as `derivative`, arranged for speed (the test
    /// `fast_step_is_rk4_on_the_derivative` holds it to that):
    /// - The actuator and the pump angle do not depend on the rest of the state (dx/dt
    ///   needs only x and the held command, dθ_p/dt only the input speed), so their four
    ///   stage values, and the plate angles and pump ripple they give, come first and
    ///   two at a time as packed operations; so do the motor ripple of stages 1 and 2,
    ///   and of stage k + 1 beside the pump's once ω_m of stage k is known.
    /// - Through the stages runs one long dependency: ω_out → T_L = P_L/ω_out → dω_m/dt
    ///   → the next stage's ω_out. It is kept to a division, a multiply and a subtract:
    ///   the next stage's ω_m and ω_out are formed as (everything else) − c·(1/ω_out).
    /// - The relief valve and the low-speed load limit are rare branches; there is no
    ///   call in the step, not even on them (every call makes the compiler keep the
    ///   step's values in memory around it, on the common path too).
    /// - The RK4 sums are kept as the stages go, in packed pairs, so a stage's values
    ///   die with it.
    ///
    /// `m` says how a·b + c is rounded (see [`MulAdd`]).
    #[inline(always)]
    pub fn rk4_step<M: MulAdd>(
        &self,
        m: M,
        y: &mut State,
        step: &StepSize,
        start: &Inputs,
        mid: &Inputs,
        end: &Inputs,
    ) -> PowerPairs {
        let StepSize { h, half, sixth, .. } = *step;
        let ripple = &self.ripple;
        let c = self.hydraulics.displacement_coefficient;
        let k_r = self.ring_ratio;

        // The actuator's stages, and with them its step, first: nothing else feeds them.
        let ([x12, x34], x_end) =
            self.servo
                .stages(m, y[X], [start.x_cmd, mid.x_cmd, end.x_cmd], &step.lag);
        y[X] = self.servo.clamp(x_end);
        // c·tan γ of stages 1 and 2 (the pump displacement before its ripple), and tan γ
        // of stages 3 and 4, whose pump ripple pairs with the motor's further down.
        let c_tan_gamma12 = f64x2::splat(c) * self.servo.tan_angles(m, x12);
        let [tan_gamma3, tan_gamma4] = self.servo.tan_angles(m, x34).to_array();

        let (p1, omega_m1, theta_p, theta_m) = (y[P], y[OMEGA_M], y[THETA_P], y[THETA_M]);
        let (omega_p_start, omega_p_mid, omega_p_end) = (
            self.pump_ratio * start.omega_in,
            self.pump_ratio * mid.omega_in,
            self.pump_ratio * end.omega_in,
        );
        // The ripple's angles less half its period, at the step's start.
        let (motor_phase, pump_phase) = (
            theta_m - ripple.half_period(),
            theta_p - ripple.half_period(),
        );
        let phases = pair(motor_phase, pump_phase);
        let [pump_disp1, pump_disp2] = (c_tan_gamma12
            * ripple.factors_centred(
                m,
                pair(pump_phase, m.mul_add(half, omega_p_start, pump_phase)),
            ))
        .to_array();
        let [motor_ripple1, motor_ripple2] = ripple
            .factors_centred(m, pair(motor_phase, m.mul_add(half, omega_m1, motor_phase)))
            .to_array();
        y[THETA_P] = ripple.wrap(m.mul_add(
            sixth,
            m.mul_add(4.0, omega_p_mid, omega_p_start + omega_p_end),
            theta_p,
        ));

        let mut sums = Sums::default();
        let omega_out1 = m.mul_add(k_r, omega_m1, self.carrier_ratio * start.omega_in);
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
        let [motor_ripple3, pump_ripple3] = ripple
            .factors_centred(
                m,
                m.mul_add2(f64x2::splat(half), pair(omega_m2, omega_p_mid), phases),
            )
            .to_array();
        let k2 = self.stage(m, p2, omega_m2, omega_out2, motor_ripple2, pump_disp2, mid);
        sums.add(m, &k2, omega_m2, omega_out2, 2.0);
        let (p3, omega_m3, omega_out3) = self.advance(m, p1, omega_m1, mid, half, &k2);
        let [motor_ripple4, pump_ripple4] = ripple
            .factors_centred(
                m,
                m.mul_add2(f64x2::splat(h), pair(omega_m3, omega_p_mid), phases),
            )
            .to_array();
        let k3 = self.stage(
            m,
            p3,
            omega_m3,
            omega_out3,
            motor_ripple3,
            c * tan_gamma3 * pump_ripple3,
            mid,
        );
        sums.add(m, &k3, omega_m3, omega_out3, 2.0);
        let (p4, omega_m4, omega_out4) = self.advance(m, p1, omega_m1, end, h, &k3);
        let k4 = self.stage(
            m,
            p4,
            omega_m4,
            omega_out4,
            motor_ripple4,
            c * tan_gamma4 * pump_ripple4,
            end,
        );
        sums.add(m, &k4, omega_m4, omega_out4, 1.0);

        let [dp, d_omega_m] = sums.rates.to_array();
        let [omega_m, omega_out] = sums.speeds.to_array();
        y[P] = m.mul_add(sixth, dp, p1);
        y[OMEGA_M] = m.mul_add(sixth, d_omega_m, omega_m1);
        y[THETA_M] = ripple.wrap(m.mul_add(sixth, omega_m, theta_m));
        y[THETA_OUT] = m.mul_add(sixth, omega_out, y[THETA_OUT]);

        let b_p = self.hydraulics.pump_viscous;
        let pump_viscous = b_p
            * m.mul_add(
                4.0,
                omega_p_mid * omega_p_mid,
                m.mul_add(omega_p_start, omega_p_start, omega_p_end * omega_p_end),
            );
        // The pump's viscous loss B_p·ω_p² depends on the inputs alone: it goes into the
        // input power and the viscous losses once a step, not at each stage.
        let [input_output, squares, relief_windage] = sums.powers;
        let leakage_viscous = pair(
            self.hydraulics.leakage_coefficient,
            self.hydraulics.motor_viscous,
        ) * squares;
        PowerPairs([
            input_output + pair(pump_viscous, 0.0),
            leakage_viscous + pair(0.0, pump_viscous),
            relief_windage,
        ])
    }

    /// One stage's rates and power flows at (p, ω_m, ω_out), with the motor ripple r_m and
    /// the pump displacement c·tan γ·r_p: (S4), (S5) and (S7) of the sheet above, with
    /// dω_m/dt = free_rate − load_rate/ω_out*.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn stage<M: MulAdd>(
        &self,
        m: M,
        p: f64,
        omega_m: f64,
        omega_out: f64,
        motor_ripple: f64,
        pump_displacement: f64,
        u: &Inputs,
    ) -> Stage {
        let h = &self.hydraulics;
        let inv_omega_out = if omega_out > self.min_load_speed {
            1.0 / omega_out
        } else {
            self.inv_load_speed(omega_out)
        };
        let motor_displacement = h.motor_displacement * motor_ripple;
        let pump_flow = pump_displacement * (self.pump_ratio * u.omega_in);
        let relief_flow = h.relief_flow(p);
        let dp = m.mul_add(
            -motor_displacement,
            omega_m,
            m.mul_add(-h.leakage_coefficient, p, pump_flow - relief_flow),
        ) * self.inv_capacitance;
        // (T_m − B_m·ω_m − k_r·(B_g·ω_out + J_g·k_c·α_in + T_L,torque))/J, with
        // ω_out = k_c·ω_in + k_r·ω_m; the power load's k_r·P_L/(J·ω_out) comes off after.
        let carrier_speed = self.carrier_ratio * u.omega_in;
        let inertial_torque = self.generator_inertia * self.carrier_ratio * u.alpha_in;
        let (load_power, fixed_torque) = self.load_parts(u.load);
        let free_rate = m.mul_add(
            -(self.ring_ratio * self.inv_reflected_inertia),
            m.mul_add(self.windage, carrier_speed, inertial_torque) + fixed_torque,
            m.mul_add(
                motor_displacement * self.inv_reflected_inertia,
                p,
                -(self.omega_m_damping * omega_m),
            ),
        );
        let load_rate = self.load_rate(u.load);
        let d_omega_m = m.mul_add(-load_rate, inv_omega_out, free_rate);

        let load_torque = m.mul_add(load_power, inv_omega_out, fixed_torque);
        let windage_torque = self.windage * omega_out;
        let output_torque = m.mul_add(
            self.generator_inertia * self.ring_ratio,
            d_omega_m,
            (windage_torque + inertial_torque) + load_torque,
        );
        Stage {
            rates: pair(dp, d_omega_m),
            free_rate,
            load_rate,
            inv_omega_out,
            powers: [
                m.mul_add2(
                    pair(output_torque, load_torque),
                    pair(carrier_speed, omega_out),
                    pair(pump_flow * p, 0.0),
                ),
                // K·p² and B_m·ω_m², their constants applied to the step's sums.
                {
                    let p_w = pair(p, omega_m);
                    p_w * p_w
                },
                pair(relief_flow, windage_torque) * pair(p, omega_out),
            ],
        }
    }

    /// (P_L, 0) for a power load, (0, T_L) for a torque load. The power load's 0 is −0,
    /// which a sum leaves out (x + −0 is x for every x, so the compiler drops the add;
    /// x + 0 would turn a −0 into +0).
    #[inline(always)]
    fn load_parts(&self, load: Load) -> (f64, f64) {
        match load {
            Load::Power(watts) => (watts, -0.0),
            Load::Torque(torque) => (0.0, torque),
        }
    }

    /// k_r·P_L/J, the power load's pull on ω_m per 1/ω_out.
    #[inline(always)]
    fn load_rate(&self, load: Load) -> f64 {
        self.ring_ratio * self.inv_reflected_inertia * self.load_parts(load).0
    }

    /// The next stage's p, ω_m and ω_out, a·h on from the step's start along stage k's
    /// rates; `u` are the next stage's inputs (its ω_in gives its ω_out), stage k's load
    /// is in `k` (a load that ramps within the step pulls stage k by its own value).
    #[inline(always)]
    fn advance<M: MulAdd>(
        &self,
        m: M,
        p1: f64,
        omega_m1: f64,
        u: &Inputs,
        a: f64,
        k: &Stage,
    ) -> (f64, f64, f64) {
        let k_r = self.ring_ratio;
        let load_step = a * k.load_rate;
        let [dp, _] = k.rates.to_array();
        let omega_m_rest = m.mul_add(a, k.free_rate, omega_m1);
        let omega_out_rest = m.mul_add(
            k_r * a,
            k.free_rate,
            m.mul_add(k_r, omega_m1, self.carrier_ratio * u.omega_in),
        );
        (
            m.mul_add(a, dp, p1),
            m.mul_add(-load_step, k.inv_omega_out, omega_m_rest),
            m.mul_add(-(k_r * load_step), k.inv_omega_out, omega_out_rest),
        )
    }

    /// 1/max(ω_out, ω_ref/4): below a quarter of the reference speed the power load
    /// is limited (MODEL.md §3). Inline on purpose, as are the other rare branches.
    #[inline(always)]
    fn inv_load_speed(&self, omega_out: f64) -> f64 {
        1.0 / larger(omega_out, self.min_load_speed)
    }
}

/// One stage's rates and power flows.
#[derive(Clone, Copy)]
struct Stage {
    /// (dp/dt, dω_m/dt).
    rates: f64x2,
    /// dω_m/dt without the power load's part.
    free_rate: f64,
    /// k_r·P_L/J of this stage's load: dω_m/dt = free_rate − load_rate/ω_out.
    load_rate: f64,
    /// 1/max(ω_out, ω_ref/4).
    inv_omega_out: f64,
    /// (input, output) and (relief, windage), W, and (p², ω_m²), which the step's
    /// sums turn into the leakage and motor viscous powers K·p² and B_m·ω_m².
    powers: [f64x2; 3],
}

/// The RK4 sums Σ w_k·(stage k's value), w = 1, 2, 2, 1, kept as the stages go.
#[derive(Default)]
struct Sums {
    /// Of (dp/dt, dω_m/dt).
    rates: f64x2,
    /// Of (ω_m, ω_out): dθ_m/dt and dθ_out/dt.
    speeds: f64x2,
    powers: [f64x2; 3],
}

impl Sums {
    #[inline(always)]
    fn add<M: MulAdd>(&mut self, m: M, k: &Stage, omega_m: f64, omega_out: f64, weight: f64) {
        let w = f64x2::splat(weight);
        self.rates = m.mul_add2(w, k.rates, self.rates);
        self.speeds = m.mul_add2(w, pair(omega_m, omega_out), self.speeds);
        let [a, b, c] = k.powers;
        let [sa, sb, sc] = self.powers;
        self.powers = [
            m.mul_add2(w, a, sa),
            m.mul_add2(w, b, sb),
            m.mul_add2(w, c, sc),
        ];
    }
}
