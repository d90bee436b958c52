//! The two axial-piston units, the loop between them and its losses (paper eqs. (1)–(8)).

use std::f64::consts::PI;

use crate::numerics::cosine::{COS_TAYLOR, cos_small, floor};
use crate::numerics::f64s::F64s;
use crate::numerics::lanes::{MulAdd, f64x2, pair};
use crate::scenario::Hydraulics;

/// The N-piston flow and torque pulsation, eq. (8) normalised to mean 1:
/// r(θ) = (π/N)·Σ max(0, sin(θ + 2πi/N)).
///
/// The sum of the positive sines of equally spaced angles is one cosine arc per
/// sub-period (a geometric sum), so r needs no trigonometry at run time:
/// r(θ) = amplitude·cos(u), u = (θ mod period) − period/2, with period π/N for odd N
/// (2N pulses a revolution) and 2π/N for even N.
#[derive(Debug, Clone, Copy)]
pub struct Ripple {
    enabled: bool,
    period: f64,
    inv_period: f64,
    half_period: f64,
    amplitude: f64,
    /// The packed evaluation's polynomial in z = u², in both lanes (so that it reads
    /// them as they are): see [`Series`].
    coefficients: [f64x2; 9],
    series: Series,
}

/// How many terms the packed evaluation of amplitude·cos(u) takes, |u| ≤ period/2.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Series {
    /// Five: the series to z^5 with its z^5 term traded for the shifted Chebyshev
    /// polynomial T*₅(z/Z) it leads (Z = (period/2)²), which moves its error to
    /// 1/512 of that term, spread evenly over [0, Z]. Where that and the terms after
    /// it come below 2^-54 of the amplitude (odd N ≥ 9, even N ≥ 16).
    Economised,
    /// Six, the series to z^5 = u^10, where the terms after it come below 2^-53 of
    /// the amplitude (N = 7 and N = 14 besides those above).
    Short,
    /// Nine, to u^16: below 1e-15 for |u| ≤ π/3, every N ≥ 3.
    Full,
}

impl Ripple {
    pub fn new(pistons: u32, enabled: bool) -> Ripple {
        let n = f64::from(pistons);
        // Odd N: the count of pistons under pressure alternates between (N±1)/2 every π/N.
        // Even N: it is always N/2 and the arc repeats every 2π/N.
        let (period, amplitude) = if pistons % 2 == 1 {
            (PI / n, (PI / n) / (2.0 * (PI / (2.0 * n)).sin()))
        } else {
            (2.0 * PI / n, (PI / n) / (PI / n).sin())
        };
        let z_max = (0.5 * period).powi(2);
        let mut coefficients = COS_TAYLOR.map(|c| amplitude * c);
        // The error of the series to z^5 is below its first term left out, z^6/12!.
        let tail = z_max.powi(6) / 479_001_600.0;
        let economised = COS_TAYLOR[5].abs() * z_max.powi(5) / 512.0 + tail;
        let series = if economised < f64::EPSILON / 4.0 {
            // a5·z^5 ≈ a5·z^5 − a5·Z^5·T*₅(z/Z)/512, whose z^5 terms cancel; T*₅(x) =
            // 512x^5 − 1280x^4 + 1120x^3 − 400x^2 + 50x − 1.
            const T5: [f64; 5] = [-1.0, 50.0, -400.0, 1120.0, -1280.0];
            let a5 = coefficients[5];
            for (k, t) in T5.iter().enumerate() {
                coefficients[k] -= a5 * z_max.powi(5 - k as i32) * t / 512.0;
            }
            coefficients[5..].fill(0.0);
            Series::Economised
        } else if tail < f64::EPSILON / 2.0 {
            Series::Short
        } else {
            Series::Full
        };
        Ripple {
            enabled,
            period,
            inv_period: 1.0 / period,
            half_period: 0.5 * period,
            amplitude,
            coefficients: coefficients.map(f64x2::splat),
            series,
        }
    }

    /// The angle after which r repeats, rad.
    #[cfg(test)]
    pub fn period(&self) -> f64 {
        self.period
    }

    /// r(θ) for any shaft angle θ (rad).
    #[inline]
    pub fn factor(&self, theta: f64) -> f64 {
        if !self.enabled {
            return 1.0;
        }
        let phase = theta - floor(theta * self.inv_period) * self.period;
        self.amplitude * cos_small(phase - self.half_period)
    }

    /// θ modulo the period, in [0, period): the angle the RK4 step keeps for each unit,
    /// since r depends on nothing else. One compare when θ is within a period of that
    /// range, as it is after a step.
    #[inline(always)]
    pub fn wrap(&self, theta: f64) -> f64 {
        let p = self.period;
        if theta >= p {
            if theta - p < p {
                return theta - p;
            }
        } else if theta >= 0.0 {
            return theta;
        } else if theta + p >= 0.0 {
            return theta + p;
        }
        self.reduce(theta)
    }

    #[inline(always)]
    fn reduce(&self, theta: f64) -> f64 {
        let phase = theta - floor(theta * self.inv_period) * self.period;
        if phase < self.period { phase } else { 0.0 }
    }

    /// r at two angles at once, as packed (SIMD) operations; cheapest for angles within
    /// a period of [0, period), which is where the step evaluates it.
    #[cfg(test)]
    #[inline(always)]
    pub fn factors<M: MulAdd>(&self, m: M, theta: f64x2) -> f64x2 {
        self.factors_centred(m, theta - f64x2::splat(self.half_period))
    }

    /// When, within a step of length h, an angle θ ∈ [0, period) turning at ω + α·τ
    /// reaches r's next cusp (θ = period going forward, θ = 0 going back), as the time τ
    /// from the step's start; h when it does not within (ε·h, (1 − ε)·h), ε = 1e-6.
    ///
    /// r(θ) is one cosine arc per period, continuous, whose slope jumps at each end
    /// (MODEL.md §3: a piston crossing into the pressure half). RK4 across such a kink
    /// errs by O(h²) a step; a step split at it errs by O(h⁵) on each side, so the run
    /// keeps RK4's fourth order (issue 19: a step of 1e-4 s is then accurate to about
    /// 1e-6 Hz, where without the split it errs by 2e-2 Hz). τ solves
    /// ω·τ + ½·α·τ² = d by Newton from τ = d/ω, twice: exact for the pump (ω_p is the
    /// input's, linear in t on a segment), and for the motor (α = 0) the crossing of
    /// its start speed, a location error of O(h²) that costs O(h³) per cusp.
    #[inline(always)]
    pub fn cusp_within(&self, theta: f64, omega: f64, alpha: f64, h: f64) -> f64 {
        const EPSILON: f64 = 1e-6;
        // Where the angle is at the step's end: in range, no cusp (θ is quadratic in τ,
        // so it leaves the range within the step only if it ends outside it).
        let reach = theta + h * (omega + 0.5 * alpha * h);
        if !self.enabled || (reach < self.period && reach >= 0.0) {
            return h;
        }
        self.crossing(theta, omega, alpha, h, EPSILON)
    }

    #[inline(never)]
    fn crossing(&self, theta: f64, omega: f64, alpha: f64, h: f64, epsilon: f64) -> f64 {
        let distance = if omega > 0.0 {
            self.period - theta
        } else {
            -theta
        };
        let mut tau = distance / omega;
        for _ in 0..2 {
            let rate = omega + alpha * tau;
            if rate == 0.0 {
                break;
            }
            tau -= (omega * tau + 0.5 * alpha * tau * tau - distance) / rate;
        }
        if tau > epsilon * h && tau < (1.0 - epsilon) * h {
            tau
        } else {
            h
        }
    }

    /// Half the period, rad: [`Ripple::factors_centred`] takes θ − period/2.
    pub fn half_period(&self) -> f64 {
        self.half_period
    }

    /// [`Ripple::factors`] at θ = u + period/2, given u: the step forms u directly,
    /// from its angles at the step's start less half the period.
    #[inline(always)]
    pub fn factors_centred<M: MulAdd>(&self, m: M, u: f64x2) -> f64x2 {
        if !self.enabled {
            return f64x2::ONE;
        }
        let half = f64x2::splat(self.half_period);
        let mut u = u;
        if (u.simd_ge(half) | u.simd_lt(-half)).any() {
            u = self.centred(u + half);
        }
        let c = &self.coefficients;
        let z = u * u;
        let z2 = z * z;
        let low = m.mul_add2(c[1], z, c[0]);
        let z23 = m.mul_add2(c[3], z, c[2]);
        if self.series == Series::Economised {
            return m.mul_add2(z2, m.mul_add2(z2, c[4], z23), low);
        }
        let low = m.mul_add2(z2, z23, low);
        let z4 = z2 * z2;
        let mid = m.mul_add2(c[5], z, c[4]);
        if self.series == Series::Short {
            m.mul_add2(z4, mid, low)
        } else {
            let high = m.mul_add2(z4, c[8], m.mul_add2(z2, m.mul_add2(c[7], z, c[6]), mid));
            m.mul_add2(z4, high, low)
        }
    }

    /// θ − period/2 reduced to [−period/2, period/2), lane by lane.
    #[inline(always)]
    fn centred(&self, theta: f64x2) -> f64x2 {
        let [a, b] = theta.to_array();
        pair(self.reduce(a), self.reduce(b)) - f64x2::splat(self.half_period)
    }

    /// [`Ripple::factors_centred`] for L pairs (a, b) at once, one pair per scenario of
    /// an ensemble: lane by lane the same operations, the reduction included (both of a
    /// pair's angles are reduced when either is out of range, as there).
    #[inline(always)]
    pub fn factors_centred_lanes<M: MulAdd, const L: usize>(
        &self,
        m: M,
        a: F64s<L>,
        b: F64s<L>,
    ) -> (F64s<L>, F64s<L>) {
        if !self.enabled {
            let one = F64s::splat(1.0);
            return (one, one);
        }
        let half = F64s::splat(self.half_period);
        let out = |u: F64s<L>| u.ge(half).or(u.lt(-half));
        let reduce = out(a).or(out(b));
        let (a, b) = if reduce.any() {
            let centred = |u: F64s<L>| (u + half).map(|theta| self.reduce(theta)) - half;
            (reduce.select(centred(a), a), reduce.select(centred(b), b))
        } else {
            (a, b)
        };
        (self.series_lanes(m, a), self.series_lanes(m, b))
    }

    /// The packed evaluation's polynomial of [`Ripple::factors_centred`] in every lane.
    #[inline(always)]
    fn series_lanes<M: MulAdd, const L: usize>(&self, m: M, u: F64s<L>) -> F64s<L> {
        let c = self.coefficients.map(|c| F64s::splat(c.to_array()[0]));
        let z = u * u;
        let z2 = z * z;
        let low = c[1].mul_add(m, z, c[0]);
        let z23 = c[3].mul_add(m, z, c[2]);
        if self.series == Series::Economised {
            return z2.mul_add(m, z2.mul_add(m, c[4], z23), low);
        }
        let low = z2.mul_add(m, z23, low);
        let z4 = z2 * z2;
        let mid = c[5].mul_add(m, z, c[4]);
        if self.series == Series::Short {
            z4.mul_add(m, mid, low)
        } else {
            let high = z4.mul_add(m, c[8], z2.mul_add(m, c[7].mul_add(m, z, c[6]), mid));
            z4.mul_add(m, high, low)
        }
    }

    /// [`Ripple::wrap`] for L angles at once: the same result lane by lane, its branches
    /// as selects (the floor only when some lane needs it).
    #[inline(always)]
    pub fn wrap_lanes<const L: usize>(&self, theta: F64s<L>) -> F64s<L> {
        let p = F64s::splat(self.period);
        let zero = F64s::ZERO;
        let (less, more) = (theta - p, theta + p);
        let above = theta.ge(p);
        let one_above = above.and(less.lt(p));
        let in_range = (!above).and(theta.ge(zero));
        let one_below = (!above).and(!theta.ge(zero)).and(more.ge(zero));
        let near = one_above.or(in_range).or(one_below);
        let wrapped = one_above.select(less, in_range.select(theta, more));
        if near.all() {
            wrapped
        } else {
            near.select(wrapped, theta.map(|theta| self.reduce(theta)))
        }
    }

    /// The direct sum of eq. (8), for tests and as the definition.
    #[cfg(test)]
    pub fn factor_by_sum(pistons: u32, theta: f64) -> f64 {
        let n = f64::from(pistons);
        let sum: f64 = (0..pistons)
            .map(|i| (theta + 2.0 * PI * f64::from(i) / n).sin().max(0.0))
            .sum();
        PI / n * sum
    }
}

/// The constants of the loop, derived once from the scenario (MODEL.md §2 "Derived").
#[derive(Debug, Clone, Copy)]
pub struct Loop {
    /// Displacement coefficient c = N·S·R/π, m³/rad per unit tan γ (eqs. (1)–(3) in SI).
    pub displacement_coefficient: f64,
    /// Motor displacement D_m = c·tan γ_m, m³/rad.
    pub motor_displacement: f64,
    /// Hydraulic capacitance C_h = V/β, m³/Pa.
    pub capacitance: f64,
    pub leakage_coefficient: f64,
    pub relief_pressure: f64,
    pub relief_coefficient: f64,
    pub pump_viscous: f64,
    pub motor_viscous: f64,
}

impl Loop {
    pub fn new(h: &Hydraulics) -> Loop {
        let c = f64::from(h.pistons) * h.piston_area_m2 * h.pitch_radius_m / PI;
        Loop {
            displacement_coefficient: c,
            motor_displacement: c * h.motor_angle_deg.to_radians().tan(),
            capacitance: h.loop_volume_m3 / h.bulk_modulus_pa,
            leakage_coefficient: h.leakage_coefficient,
            relief_pressure: h.relief_pressure_pa,
            relief_coefficient: h.relief_coefficient,
            pump_viscous: h.pump_viscous_nms,
            motor_viscous: h.motor_viscous_nms,
        }
    }

    /// Cross-port relief flow Q_r, m³/s, signed with p.
    #[inline]
    pub fn relief_flow(&self, p: f64) -> f64 {
        // |p| > p_r exactly when |p| − p_r > 0: the subtract waits for the rare case.
        if p.abs() > self.relief_pressure {
            self.relief_coefficient * (p.abs() - self.relief_pressure) * p.signum()
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numerics::lanes::Separate;
    use approx::assert_abs_diff_eq;

    #[test]
    fn closed_form_equals_the_sum_of_eq_8() {
        for pistons in [3, 5, 7, 8, 9, 11] {
            let r = Ripple::new(pistons, true);
            for k in 0..2000 {
                let theta = -7.0 + f64::from(k) * 0.0071;
                assert_abs_diff_eq!(
                    r.factor(theta),
                    Ripple::factor_by_sum(pistons, theta),
                    epsilon = 1e-13
                );
            }
        }
    }

    #[test]
    fn packed_factors_equal_the_sum_of_eq_8() {
        for pistons in [3, 4, 5, 6, 7, 8, 9, 11, 13, 14] {
            let r = Ripple::new(pistons, true);
            for k in 0..2000 {
                // Angles in [0, period) and up to a period outside, as the step uses them,
                // and far outside.
                let theta =
                    -1.5 * r.period + f64::from(k) * 0.0011 + if k > 1900 { 40.0 } else { 0.0 };
                let [a, b] = r.factors(Separate, pair(theta, theta + 0.003)).to_array();
                assert_abs_diff_eq!(a, Ripple::factor_by_sum(pistons, theta), epsilon = 1e-13);
                assert_abs_diff_eq!(
                    b,
                    Ripple::factor_by_sum(pistons, theta + 0.003),
                    epsilon = 1e-13
                );
                // Packed and scalar agree to rounding, the short series included.
                assert_abs_diff_eq!(a, r.factor(theta), epsilon = 1e-15);
            }
        }
    }

    #[test]
    fn the_shorter_series_are_the_full_one_to_rounding() {
        // Economised for 9, 11, 13 and 16 pistons, short for 7 and 14: each within a
        // few units in the last place (4.5e-16) of the full series, over the period
        // and a little beyond it on both sides, where the step evaluates it.
        for (pistons, series) in [
            (7, Series::Short),
            (9, Series::Economised),
            (11, Series::Economised),
            (13, Series::Economised),
            (14, Series::Short),
            (16, Series::Economised),
            (8, Series::Full),
        ] {
            let r = Ripple::new(pistons, true);
            assert_eq!(r.series, series, "{pistons} pistons");
            for k in 0..=4000 {
                let theta = r.period * (-0.01 + 1.02 * f64::from(k) / 4000.0);
                let [packed, _] = r.factors(Separate, pair(theta, theta)).to_array();
                let full = r.factor(theta);
                assert!(
                    (packed - full).abs() <= 4.5e-16,
                    "{pistons}: {packed} against {full}"
                );
            }
        }
    }

    #[test]
    fn nine_pistons_span_the_published_band() {
        // MODEL.md §3: 0.98983 to 1.00510, minimum at θ = 0.
        let r = Ripple::new(9, true);
        assert_abs_diff_eq!(r.factor(0.0), 0.98983, epsilon = 5e-6);
        assert_abs_diff_eq!(r.factor(PI / 18.0), 1.00510, epsilon = 5e-6);
        let mean: f64 = (0..36000)
            .map(|k| r.factor(f64::from(k) * 2.0 * PI / 36000.0))
            .sum::<f64>()
            / 36000.0;
        // Mean 1 exactly; the 36000-point sampling of its kinks errs by about 3e-9.
        assert_abs_diff_eq!(mean, 1.0, epsilon = 1e-8);
    }

    #[test]
    fn ripple_off_is_one() {
        assert_eq!(Ripple::new(9, false).factor(1.234), 1.0);
    }

    #[test]
    fn default_motor_displaces_21_cm3_per_rev() {
        let l = Loop::new(&Hydraulics::default());
        let cm3_per_rev = l.motor_displacement * 2.0 * PI * 1e6;
        assert_abs_diff_eq!(cm3_per_rev, 21.2, epsilon = 0.1);
    }
}
