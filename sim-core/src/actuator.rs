//! The swash-plate servo: a rate-limited first-order lag on the GCU's command, with
//! mechanical stops at ±stroke; the plate angle is γ = asin(x/arm) (paper Table 1 col. 5).

use crate::numerics::compare::limit;
use crate::numerics::lanes::{MulAdd, f64x2, pair};
use crate::scenario::Actuator;

/// RK4's free-lag stages for one step length h: (β_1, β_2), (β_3, β_4) and the step's
/// gain (see [`Servo::stages`]), computed once per run.
#[derive(Debug, Clone, Copy)]
pub struct FreeLag {
    h: f64,
    b12: f64x2,
    b34: f64x2,
    gain: f64,
}

impl FreeLag {
    /// (β_2, β_3, β_4, the step's gain): the closed form's coefficients (see
    /// [`Servo::stages`]).
    pub(crate) fn coefficients(&self) -> [f64; 4] {
        let [_, b2] = self.b12.to_array();
        let [b3, b4] = self.b34.to_array();
        [b2, b3, b4, self.gain]
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Servo {
    pub arm: f64,
    pub(crate) inv_arm: f64,
    pub stroke: f64,
    pub(crate) inv_time_constant: f64,
    pub(crate) max_rate: f64,
}

impl Servo {
    pub fn new(a: &Actuator) -> Servo {
        Servo {
            arm: a.arm_m,
            inv_arm: 1.0 / a.arm_m,
            stroke: a.stroke_m,
            inv_time_constant: 1.0 / a.time_constant_s,
            max_rate: a.max_rate_m_s,
        }
    }

    /// dx/dt: the lag towards the command, rate-limited, and 0 into a stop.
    #[inline]
    pub fn rate(&self, x: f64, command: f64) -> f64 {
        let rate = limit((command - x) * self.inv_time_constant, self.max_rate);
        if (x >= self.stroke && rate > 0.0) || (x <= -self.stroke && rate < 0.0) {
            0.0
        } else {
            rate
        }
    }

    /// Keeps the position inside the stops (applied after each step).
    #[inline]
    pub fn clamp(&self, x: f64) -> f64 {
        limit(x, self.stroke)
    }

    /// tan γ for actuator position x: sin γ/cos γ, written as √w·(s/w) with w = cos² γ so
    /// that the square root and the division run side by side (this is in the RK4 stages).
    #[inline]
    pub fn tan_angle(&self, x: f64) -> f64 {
        let s = limit(x * self.inv_arm, 1.0);
        let w = 1.0 - s * s;
        w.sqrt() * (s / w)
    }

    /// RK4's four stage positions over a step of length h from x1, as the pairs
    /// (x1, x2) and (x3, x4), and the step's end (before [`Servo::clamp`]), with the
    /// held commands at the step's start, middle and end. dx/dt depends only on x and
    /// the command, so the actuator's stages run apart from the rest of the state.
    ///
    /// Away from the rate limit and the stops, under one command c (the GCU holds its
    /// command over a step), dx/dt = (c − x)/τ is linear and RK4's stages are
    /// x_k = x1 + β_k·(c − x1), with β_1 = 0, β_2 = q/2, β_3 = (q/2)(1 − q/2) and
    /// β_4 = q(1 − β_3) for q = h/τ; the step adds (h/6τ)·Σ w_k(1 − β_k)·(c − x1). The
    /// stages lie between x1 and c and their rates are at most |c − x1|/τ, so three
    /// checks say whether that holds; elsewhere the stages walk [`Servo::rate`].
    #[inline(always)]
    pub fn stages<M: MulAdd>(
        &self,
        m: M,
        x1: f64,
        command: [f64; 3],
        lag: &FreeLag,
    ) -> ([f64x2; 2], f64) {
        let c = command[0];
        let d = c - x1;
        let free = (command[1] == c)
            & (command[2] == c)
            & ((d * self.inv_time_constant).abs() <= self.max_rate)
            & pair(x1, c).abs().simd_lt(f64x2::splat(self.stroke)).all();
        if free {
            let (d2, x2) = (f64x2::splat(d), f64x2::splat(x1));
            (
                [m.mul_add2(lag.b12, d2, x2), m.mul_add2(lag.b34, d2, x2)],
                m.mul_add(lag.gain, d, x1),
            )
        } else {
            self.walk(m, x1, command, lag.h)
        }
    }

    /// The closed form's coefficients for steps of length h (see [`Servo::stages`]).
    #[inline(always)]
    pub fn free_lag(&self, h: f64) -> FreeLag {
        let q = h * self.inv_time_constant;
        let b2 = 0.5 * q;
        let b3 = b2 * (1.0 - b2);
        let b4 = q * (1.0 - b3);
        FreeLag {
            h,
            b12: pair(0.0, b2),
            b34: pair(b3, b4),
            gain: h / 6.0
                * self.inv_time_constant
                * ((1.0 + (1.0 - b4)) + 2.0 * ((1.0 - b2) + (1.0 - b3))),
        }
    }

    /// [`Servo::stages`] by RK4's walk on [`Servo::rate`], with its limit and stops.
    #[inline(always)]
    fn walk<M: MulAdd>(&self, m: M, x1: f64, command: [f64; 3], h: f64) -> ([f64x2; 2], f64) {
        let half = 0.5 * h;
        let v1 = self.rate(x1, command[0]);
        let x2 = m.mul_add(half, v1, x1);
        let v2 = self.rate(x2, command[1]);
        let x3 = m.mul_add(half, v2, x1);
        let v3 = self.rate(x3, command[1]);
        let x4 = m.mul_add(h, v3, x1);
        let v4 = self.rate(x4, command[2]);
        let end = m.mul_add(h / 6.0, m.mul_add(2.0, v2 + v3, v1 + v4), x1);
        ([pair(x1, x2), pair(x3, x4)], end)
    }

    /// tan γ at two positions at once, as packed operations: [`Servo::tan_angle`] lane by
    /// lane.
    #[inline(always)]
    pub fn tan_angles<M: MulAdd>(&self, m: M, x: f64x2) -> f64x2 {
        let one = f64x2::ONE;
        let s = (x * f64x2::splat(self.inv_arm))
            .fast_min(one)
            .fast_max(-one);
        let w = m.mul_add2(-s, s, one);
        w.sqrt() * (s / w)
    }

    /// γ in degrees for actuator position x.
    pub fn angle_deg(&self, x: f64) -> f64 {
        (x / self.arm).clamp(-1.0, 1.0).asin().to_degrees()
    }

    /// The position that sets tan γ: x = arm·sin(atan(tan γ)).
    pub fn position_for_tan(&self, tan_gamma: f64) -> f64 {
        self.arm * tan_gamma.atan().sin()
    }

    /// Whether x rests on a stop (within 1 µm, MODEL.md §8).
    #[inline]
    pub fn at_stop(&self, x: f64) -> bool {
        x.abs() >= self.stroke - 1e-6
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numerics::lanes::Separate;
    use approx::assert_abs_diff_eq;

    #[test]
    fn table_1_positions_give_table_1_angles() {
        // Paper Table 1: −0.001326682 m on the 0.032 m arm is −2.37° (printed truncated:
        // asin gives −2.376°).
        let s = Servo::new(&Actuator::default());
        assert_abs_diff_eq!(s.angle_deg(-0.001326682), -2.37, epsilon = 0.01);
        let tan = s.tan_angle(-0.001326682);
        assert_abs_diff_eq!(s.position_for_tan(tan), -0.001326682, epsilon = 1e-15);
    }

    #[test]
    fn stages_are_the_walk_on_the_rate() {
        let s = Servo::new(&Actuator::default());
        let h = 1e-5;
        // The free lag towards a command above and below, and just inside the rate
        // limit; then where the walk itself applies: beyond the rate limit, a command at
        // a stop, at a stop pushing on and pulling off, and a command that changes
        // within the step. Taking the closed form where it does not hold errs by far
        // more than the tolerance.
        let just_inside = s.max_rate * 0.02 * (1.0 - 1e-9);
        for (x1, command) in [
            (1e-3, [1.2e-3; 3]),
            (-2e-3, [-1.5e-3; 3]),
            (5e-3, [4.9e-3; 3]),
            (1e-3, [1e-3 + just_inside; 3]),
            (1e-3, [1e-3 - just_inside; 3]),
            (0.0, [6e-3; 3]),
            (7.9e-3, [s.stroke; 3]),
            (s.stroke, [0.01; 3]),
            (s.stroke, [0.0; 3]),
            (1e-3, [1e-3, 1e-3, 1.01e-3]),
        ] {
            let (x, end) = s.stages(Separate, x1, command, &s.free_lag(h));
            let (x_walk, end_walk) = s.walk(Separate, x1, command, h);
            // The closed form rounds differently from the walk: to 1e-18 m, a few
            // units in the last place of a millimetre.
            let lanes = |p: [f64x2; 2]| [p[0].to_array(), p[1].to_array()].concat();
            for (a, b) in lanes(x).iter().zip(lanes(x_walk)) {
                assert!((a - b).abs() <= 1e-18, "{x1}, {command:?}: {a} against {b}");
            }
            assert!(
                (end - end_walk).abs() <= 1e-18,
                "{x1}: {end} against {end_walk}"
            );
        }
    }

    #[test]
    fn rate_is_limited_and_stops_hold() {
        let s = Servo::new(&Actuator::default());
        assert_eq!(s.rate(0.0, 0.008), 0.05);
        assert_abs_diff_eq!(s.rate(0.0, 1e-4), 1e-4 / 0.02, epsilon = 1e-15);
        assert_eq!(s.rate(0.008, 0.01), 0.0);
        assert!(s.rate(0.008, 0.0) < 0.0);
    }
}
