//! The fast RK4 step of the drive: [`Plant::derivative`](super::Plant::derivative)'s
//! equations (MODEL.md §3) arranged for speed, held to the plain RK4 on `derivative` by the
//! tests `fast_step_is_rk4_on_the_derivative` and `…_everywhere`.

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
        let c_tan12 = f64x2::splat(c) * self.servo.tan_angles(m, x12);
        let [tan3, tan4] = self.servo.tan_angles(m, x34).to_array();

        let (p1, w1, theta_p, theta_m) = (y[P], y[OMEGA_M], y[THETA_P], y[THETA_M]);
        let (omega_p_start, omega_p_mid, omega_p_end) = (
            self.pump_ratio * start.omega_in,
            self.pump_ratio * mid.omega_in,
            self.pump_ratio * end.omega_in,
        );
        // The ripple's angles less half its period, at the step's start.
        let (um, up) = (
            theta_m - ripple.half_period(),
            theta_p - ripple.half_period(),
        );
        let u_mp = pair(um, up);
        let [pd1, pd2] = (c_tan12
            * ripple.factors_centred(m, pair(up, m.mul_add(half, omega_p_start, up))))
        .to_array();
        let [rm1, rm2] = ripple
            .factors_centred(m, pair(um, m.mul_add(half, w1, um)))
            .to_array();
        y[THETA_P] = ripple.wrap(m.mul_add(
            sixth,
            m.mul_add(4.0, omega_p_mid, omega_p_start + omega_p_end),
            theta_p,
        ));

        let mut sums = Sums::default();
        let o1 = m.mul_add(k_r, w1, self.carrier_ratio * start.omega_in);
        let k1 = self.stage(m, p1, w1, o1, rm1, pd1, start);
        sums.add(m, &k1, w1, o1, 1.0);
        let (p2, w2, o2) = self.advance(m, p1, w1, mid, half, &k1);
        let [rm3, rp3] = ripple
            .factors_centred(
                m,
                m.mul_add2(f64x2::splat(half), pair(w2, omega_p_mid), u_mp),
            )
            .to_array();
        let k2 = self.stage(m, p2, w2, o2, rm2, pd2, mid);
        sums.add(m, &k2, w2, o2, 2.0);
        let (p3, w3, o3) = self.advance(m, p1, w1, mid, half, &k2);
        let [rm4, rp4] = ripple
            .factors_centred(m, m.mul_add2(f64x2::splat(h), pair(w3, omega_p_mid), u_mp))
            .to_array();
        let k3 = self.stage(m, p3, w3, o3, rm3, c * tan3 * rp3, mid);
        sums.add(m, &k3, w3, o3, 2.0);
        let (p4, w4, o4) = self.advance(m, p1, w1, end, h, &k3);
        let k4 = self.stage(m, p4, w4, o4, rm4, c * tan4 * rp4, end);
        sums.add(m, &k4, w4, o4, 1.0);

        let [dp, d_omega_m] = sums.rates.to_array();
        let [omega_m, omega_out] = sums.speeds.to_array();
        y[P] = m.mul_add(sixth, dp, p1);
        y[OMEGA_M] = m.mul_add(sixth, d_omega_m, w1);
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

    /// One stage's rates and power flows at (p, ω_m) with ω_out = o, the motor ripple
    /// r_m and the pump displacement c·tan γ·r_p: the equations of
    /// [`Plant::derivative`], with dω_m/dt = g − (k_r·P_L/J)/ω_out.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn stage<M: MulAdd>(
        &self,
        m: M,
        p: f64,
        omega_m: f64,
        o: f64,
        r_m: f64,
        pump_displacement: f64,
        u: &Inputs,
    ) -> Stage {
        let h = &self.hydraulics;
        let inv_o = if o > self.min_load_speed {
            1.0 / o
        } else {
            self.inv_load_speed(o)
        };
        let motor_displacement = h.motor_displacement * r_m;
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
        let g = m.mul_add(
            -(self.ring_ratio * self.inv_reflected_inertia),
            m.mul_add(self.windage, carrier_speed, inertial_torque) + fixed_torque,
            m.mul_add(
                motor_displacement * self.inv_reflected_inertia,
                p,
                -(self.omega_m_damping * omega_m),
            ),
        );
        let d_omega_m = m.mul_add(-self.load_rate(u.load), inv_o, g);

        let load_torque = m.mul_add(load_power, inv_o, fixed_torque);
        let windage_torque = self.windage * o;
        let output_torque = m.mul_add(
            self.generator_inertia * self.ring_ratio,
            d_omega_m,
            (windage_torque + inertial_torque) + load_torque,
        );
        Stage {
            rates: pair(dp, d_omega_m),
            g,
            load_rate: self.load_rate(u.load),
            inv_o,
            powers: [
                m.mul_add2(
                    pair(output_torque, load_torque),
                    pair(carrier_speed, o),
                    pair(pump_flow * p, 0.0),
                ),
                // K·p² and B_m·ω_m², their constants applied to the step's sums.
                {
                    let p_w = pair(p, omega_m);
                    p_w * p_w
                },
                pair(relief_flow, windage_torque) * pair(p, o),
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
        w1: f64,
        u: &Inputs,
        a: f64,
        k: &Stage,
    ) -> (f64, f64, f64) {
        let k_r = self.ring_ratio;
        let load_step = a * k.load_rate;
        let [dp, _] = k.rates.to_array();
        let w_rest = m.mul_add(a, k.g, w1);
        let o_rest = m.mul_add(
            k_r * a,
            k.g,
            m.mul_add(k_r, w1, self.carrier_ratio * u.omega_in),
        );
        (
            m.mul_add(a, dp, p1),
            m.mul_add(-load_step, k.inv_o, w_rest),
            m.mul_add(-(k_r * load_step), k.inv_o, o_rest),
        )
    }

    /// 1/max(ω_out, ω_ref/4): below a quarter of the reference speed the power load
    /// is limited (MODEL.md §3). Inline on purpose, as are the other rare branches.
    #[inline(always)]
    fn inv_load_speed(&self, o: f64) -> f64 {
        1.0 / larger(o, self.min_load_speed)
    }
}

/// One stage's rates and power flows.
#[derive(Clone, Copy)]
struct Stage {
    /// (dp/dt, dω_m/dt).
    rates: f64x2,
    /// dω_m/dt without the power load's part.
    g: f64,
    /// k_r·P_L/J of this stage's load: dω_m/dt = g − load_rate/ω_out.
    load_rate: f64,
    /// 1/max(ω_out, ω_ref/4).
    inv_o: f64,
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
