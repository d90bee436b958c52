//! The swash-plate servo: a rate-limited first-order lag on the GCU's command, with
//! mechanical stops at ±stroke; the plate angle is γ = asin(x/arm) (paper Table 1 col. 5).

use crate::compare::limit;
use crate::lanes::{MulAdd, f64x2, pair};
use crate::scenario::Actuator;

#[derive(Debug, Clone, Copy)]
pub struct Servo {
    pub arm: f64,
    inv_arm: f64,
    pub stroke: f64,
    inv_time_constant: f64,
    max_rate: f64,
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

    /// The four RK4 stage positions and rates over a step of length h from x1, with the
    /// held commands at the step's start, middle and end. dx/dt depends only on x and the
    /// command, so the actuator's stages run apart from the rest of the state.
    #[inline(always)]
    pub fn stages<M: MulAdd>(
        &self,
        m: M,
        x1: f64,
        command: [f64; 3],
        h: f64,
    ) -> ([f64; 4], [f64; 4]) {
        let free = |x: f64, command: f64| (command - x) * self.inv_time_constant;
        let (x, v) = Self::walk(m, x1, command, h, free);
        // Away from the rate limit and the stops `rate` is exactly the free lag (the same
        // operations, so the same bits), and the four checks are cheaper than its limits.
        let stroke = f64x2::splat(self.stroke);
        let max_rate = f64x2::splat(self.max_rate);
        let inside = pair(x[0], x[1]).abs().simd_lt(stroke)
            & pair(x[2], x[3]).abs().simd_lt(stroke)
            & pair(v[0], v[1]).abs().simd_le(max_rate)
            & pair(v[2], v[3]).abs().simd_le(max_rate);
        if inside.all() {
            (x, v)
        } else {
            self.limited(m, x1, command, h)
        }
    }

    /// The stages with [`Servo::rate`]'s limit and stops.
    #[inline(always)]
    fn limited<M: MulAdd>(&self, m: M, x1: f64, command: [f64; 3], h: f64) -> ([f64; 4], [f64; 4]) {
        Self::walk(m, x1, command, h, |x, command| self.rate(x, command))
    }

    /// RK4's four stage positions from x1 and the rates there, for a rate law.
    #[inline(always)]
    fn walk<M: MulAdd>(
        m: M,
        x1: f64,
        command: [f64; 3],
        h: f64,
        rate: impl Fn(f64, f64) -> f64,
    ) -> ([f64; 4], [f64; 4]) {
        let half = 0.5 * h;
        let v1 = rate(x1, command[0]);
        let x2 = m.mul_add(half, v1, x1);
        let v2 = rate(x2, command[1]);
        let x3 = m.mul_add(half, v2, x1);
        let v3 = rate(x3, command[1]);
        let x4 = m.mul_add(h, v3, x1);
        let v4 = rate(x4, command[2]);
        ([x1, x2, x3, x4], [v1, v2, v3, v4])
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
    use crate::lanes::Separate;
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
    fn stages_are_the_rate_limited_stages_bit_for_bit() {
        let s = Servo::new(&Actuator::default());
        let h = 1e-5;
        // Free lag, rate-limited, at a stop pushing on, at a stop pulling off.
        for (x1, command) in [
            (1e-3, 1.2e-3),
            (0.0, 6e-3),
            (s.stroke, 0.01),
            (s.stroke, 0.0),
        ] {
            let command = [command, command, command * 1.01];
            let (x, v) = s.stages(Separate, x1, command, h);
            let (x_ref, v_ref) = s.limited(Separate, x1, command, h);
            assert_eq!(x.map(f64::to_bits), x_ref.map(f64::to_bits));
            assert_eq!(v.map(f64::to_bits), v_ref.map(f64::to_bits));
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
