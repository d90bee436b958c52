//! Maximum, minimum and clamp by a plain compare, for the per-step paths. `f64::max`,
//! `min` and `clamp` also define their result for a NaN operand, which costs five
//! instructions a call on the x86-64 baseline; in the step loop a NaN is caught as a
//! non-finite state at the end of the step (MODEL.md §6) whatever these return.

#[inline(always)]
pub(crate) fn larger(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

#[inline(always)]
pub(crate) fn smaller(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// v clamped to [−bound, bound].
#[inline(always)]
pub(crate) fn limit(v: f64, bound: f64) -> f64 {
    larger(smaller(v, bound), -bound)
}
