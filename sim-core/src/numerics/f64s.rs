//! L values side by side, one per scenario of an ensemble: the ensemble step's number.
//!
//! Every operation is a loop over the L lanes of a fixed-size array, which the compiler
//! turns into vector instructions for the CPU features of the function it is inlined
//! into: 256-bit AVX2 (with FMA) or 512-bit AVX-512 inside the ensemble's
//! `#[target_feature]` functions, 128-bit SSE2 elsewhere (see `sim::ensemble`).
//! `wide`'s types choose their instructions when the crate is compiled (by
//! `cfg(target_feature)`), so inside a function compiled for AVX2 at run time they would
//! still be SSE2 pairs with separate multiplies and adds; plain arrays are not.
//!
//! Lane i of every result is the scalar operation on lane i of the operands, rounded
//! the same way: `a.mul_add(m, b, c)` is [`MulAdd::mul_add`] lane by lane.

use std::ops::{Add, Div, Mul, Neg, Not, Sub};

use super::lanes::MulAdd;

/// L lanes of f64.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(transparent)]
pub struct F64s<const L: usize>(pub [f64; L]);

/// L lanes of a condition: the result of a lane-by-lane compare.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(transparent)]
pub struct Mask<const L: usize>(pub [bool; L]);

impl<const L: usize> F64s<L> {
    pub const ZERO: F64s<L> = F64s([0.0; L]);

    #[inline(always)]
    pub const fn splat(v: f64) -> F64s<L> {
        F64s([v; L])
    }

    /// f applied lane by lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f64) -> f64) -> F64s<L> {
        F64s(std::array::from_fn(|i| f(self.0[i])))
    }

    /// f applied lane by lane to two operands.
    #[inline(always)]
    pub fn zip(self, other: F64s<L>, f: impl Fn(f64, f64) -> f64) -> F64s<L> {
        F64s(std::array::from_fn(|i| f(self.0[i], other.0[i])))
    }

    /// self·b + c, rounded as `m` says.
    #[inline(always)]
    pub fn mul_add<M: MulAdd>(self, m: M, b: F64s<L>, c: F64s<L>) -> F64s<L> {
        F64s(std::array::from_fn(|i| {
            m.mul_add(self.0[i], b.0[i], c.0[i])
        }))
    }

    #[inline(always)]
    pub fn abs(self) -> F64s<L> {
        self.map(f64::abs)
    }

    #[inline(always)]
    pub fn sqrt(self) -> F64s<L> {
        self.map(f64::sqrt)
    }

    /// The sign of `sign` on the magnitude of self, lane by lane.
    #[inline(always)]
    pub fn copysign(self, sign: F64s<L>) -> F64s<L> {
        self.zip(sign, f64::copysign)
    }

    /// The larger lane by lane, by a plain compare (`numerics::compare::larger`).
    #[inline(always)]
    pub fn larger(self, other: F64s<L>) -> F64s<L> {
        self.zip(other, super::compare::larger)
    }

    /// The smaller lane by lane, by a plain compare.
    #[inline(always)]
    pub fn smaller(self, other: F64s<L>) -> F64s<L> {
        self.zip(other, super::compare::smaller)
    }

    /// Clamped to [−bound, bound] lane by lane (`numerics::compare::limit`).
    #[inline(always)]
    pub fn limit(self, bound: F64s<L>) -> F64s<L> {
        self.zip(bound, super::compare::limit)
    }

    #[inline(always)]
    fn compare(self, other: F64s<L>, f: impl Fn(f64, f64) -> bool) -> Mask<L> {
        Mask(std::array::from_fn(|i| f(self.0[i], other.0[i])))
    }

    #[inline(always)]
    pub fn gt(self, other: F64s<L>) -> Mask<L> {
        self.compare(other, |a, b| a > b)
    }

    #[inline(always)]
    pub fn ge(self, other: F64s<L>) -> Mask<L> {
        self.compare(other, |a, b| a >= b)
    }

    #[inline(always)]
    pub fn lt(self, other: F64s<L>) -> Mask<L> {
        self.compare(other, |a, b| a < b)
    }

    #[inline(always)]
    pub fn le(self, other: F64s<L>) -> Mask<L> {
        self.compare(other, |a, b| a <= b)
    }
}

impl<const L: usize> Mask<L> {
    /// `yes` where the lane's condition holds, `no` elsewhere.
    #[inline(always)]
    pub fn select(self, yes: F64s<L>, no: F64s<L>) -> F64s<L> {
        F64s(std::array::from_fn(|i| {
            if self.0[i] { yes.0[i] } else { no.0[i] }
        }))
    }

    /// Whether any lane's condition holds.
    #[inline(always)]
    pub fn any(self) -> bool {
        self.0.iter().fold(false, |any, &b| any | b)
    }

    /// Whether every lane's condition holds.
    #[inline(always)]
    pub fn all(self) -> bool {
        self.0.iter().fold(true, |all, &b| all & b)
    }

    #[inline(always)]
    pub fn and(self, other: Mask<L>) -> Mask<L> {
        Mask(std::array::from_fn(|i| self.0[i] & other.0[i]))
    }

    #[inline(always)]
    pub fn or(self, other: Mask<L>) -> Mask<L> {
        Mask(std::array::from_fn(|i| self.0[i] | other.0[i]))
    }
}

macro_rules! lane_by_lane {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const L: usize> $trait for F64s<L> {
            type Output = F64s<L>;
            #[inline(always)]
            fn $method(self, other: F64s<L>) -> F64s<L> {
                self.zip(other, |a, b| a $op b)
            }
        }

        impl<const L: usize> $trait<f64> for F64s<L> {
            type Output = F64s<L>;
            #[inline(always)]
            fn $method(self, other: f64) -> F64s<L> {
                self.map(|a| a $op other)
            }
        }
    };
}

lane_by_lane!(Add, add, +);
lane_by_lane!(Sub, sub, -);
lane_by_lane!(Mul, mul, *);
lane_by_lane!(Div, div, /);

impl<const L: usize> Not for Mask<L> {
    type Output = Mask<L>;
    /// The condition's negation, lane by lane.
    #[inline(always)]
    fn not(self) -> Mask<L> {
        Mask(self.0.map(|b| !b))
    }
}

impl<const L: usize> Neg for F64s<L> {
    type Output = F64s<L>;
    #[inline(always)]
    fn neg(self) -> F64s<L> {
        self.map(|a| -a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numerics::lanes::Separate;

    #[test]
    fn every_lane_is_the_scalar_operation() {
        let a = F64s([1.5, -2.0, 3.25, f64::NAN]);
        let b = F64s([0.5, 4.0, -1.0, 2.0]);
        let c = F64s([-1.0, 0.25, 8.0, 1.0]);
        for i in 0..3 {
            let (x, y, z) = (a.0[i], b.0[i], c.0[i]);
            assert_eq!((a + b).0[i], x + y);
            assert_eq!((a - b).0[i], x - y);
            assert_eq!((a * b).0[i], x * y);
            assert_eq!((a / b).0[i], x / y);
            assert_eq!((-a).0[i], -x);
            assert_eq!(a.mul_add(Separate, b, c).0[i], x * y + z);
            assert_eq!(a.larger(b).0[i], x.max(y));
            assert_eq!(a.smaller(b).0[i], x.min(y));
            assert_eq!(a.limit(F64s::splat(2.0)).0[i], x.clamp(-2.0, 2.0));
            assert_eq!(b.copysign(a).0[i], y.copysign(x));
            assert_eq!(a.gt(b).0[i], x > y);
            assert_eq!(a.le(b).0[i], x <= y);
            assert_eq!(a.gt(b).select(a, b).0[i], if x > y { x } else { y });
        }
        // A NaN compares false, as the scalar compare does.
        assert!(!a.gt(b).0[3] && !a.le(b).0[3]);
        assert!(a.gt(b).any() && !a.gt(F64s::splat(10.0)).any());
    }
}
