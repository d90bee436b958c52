//! Two-lane packed values for the RK4 step.

pub use wide::f64x2;

/// The lanes (a, b), built in registers. `f64x2::new` goes through memory in the step
/// loop (two 8-byte stores read back by one 16-byte load, which the CPU cannot forward:
/// a stall that cost more than the packed arithmetic saved).
#[inline(always)]
pub fn pair(a: f64, b: f64) -> f64x2 {
    #[cfg(target_arch = "x86_64")]
    {
        f64x2::from(safe_arch::set_m128d(b, a).0)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        f64x2::new([a, b])
    }
}
