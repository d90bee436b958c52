//! The cosine and the floor the ripple series is evaluated with, in the fewest
//! instructions the x86-64 baseline has.

/// (−1)^k/(2k)!, k = 0..8.
pub(crate) const COS_TAYLOR: [f64; 9] = [
    1.0,
    -1.0 / 2.0,
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40320.0,
    -1.0 / 3628800.0,
    1.0 / 479001600.0,
    -1.0 / 87178291200.0,
    1.0 / 20922789888000.0,
];

/// cos(u) for |u| ≤ π/3 by its Taylor series to u^16: error below 1e-15 there.
#[inline]
pub(crate) fn cos_small(u: f64) -> f64 {
    let z = u * u;
    // Σ (−1)^k z^k/(2k)!, k = 0..8, in Estrin's form: short dependency chains, because
    // this is the innermost operation of the run. Plain multiply-adds: `mul_add` is a
    // libm call on the x86-64 baseline without FMA.
    const C: [f64; 9] = COS_TAYLOR;
    let z2 = z * z;
    let z4 = z2 * z2;
    let low = (C[0] + C[1] * z) + z2 * (C[2] + C[3] * z);
    let high = (C[4] + C[5] * z) + z2 * (C[6] + C[7] * z);
    low + z4 * (high + z4 * C[8])
}

/// floor(q) for |q| < 2^51: `f64::floor` is a libm call on the x86-64 baseline (no
/// SSE4.1) and `as i64` saturates with extra compares; adding and taking away 1.5·2^52
/// rounds to the nearest integer in two instructions.
#[inline]
pub(crate) fn floor(q: f64) -> f64 {
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let r = (q + ROUND) - ROUND;
    if r > q { r - 1.0 } else { r }
}
