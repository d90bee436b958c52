//! Two-lane packed values for the RK4 step, and how its multiply-adds are rounded.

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

/// How the step computes a·b + c. The step's code is written once, generic over this:
/// with [`Separate`] it is compiled for every x86-64, and with [`Fused`] inside the
/// functions compiled for CPUs that have fused multiply-add, with and without
/// AVX-512's registers (see `sim::run_on`).
pub trait MulAdd: Copy {
    fn mul_add(self, a: f64, b: f64, c: f64) -> f64;
    fn mul_add2(self, a: f64x2, b: f64x2, c: f64x2) -> f64x2;
}

/// a·b rounded, then + c rounded: what the x86-64 baseline computes.
#[derive(Debug, Clone, Copy)]
pub struct Separate;

impl MulAdd for Separate {
    #[inline(always)]
    fn mul_add(self, a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }

    #[inline(always)]
    fn mul_add2(self, a: f64x2, b: f64x2, c: f64x2) -> f64x2 {
        a * b + c
    }
}

/// a·b + c rounded once, by the FMA instruction. Only [`Fused::detect`] makes one, on a
/// CPU that has FMA, and it is meant to be used only inside a function compiled with the
/// `fma` target feature: there each call is one instruction (elsewhere the scalar form
/// would be a slow library call).
#[derive(Debug, Clone, Copy)]
pub struct Fused {
    avx512: bool,
}

impl Fused {
    /// A `Fused` if this CPU executes FMA instructions.
    pub fn detect() -> Option<Fused> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("fma") {
            return Some(Fused {
                avx512: std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512vl"),
            });
        }
        None
    }

    /// Whether this CPU also has AVX-512 (F and VL): the same instructions then have 32
    /// registers instead of 16, which saves spilling values to the stack. The results
    /// are the same to the bit.
    pub fn avx512(self) -> bool {
        self.avx512
    }

    /// This `Fused` kept to 16 registers, as on a CPU without AVX-512.
    pub fn without_avx512(self) -> Fused {
        Fused { avx512: false }
    }
}

impl MulAdd for Fused {
    #[inline(always)]
    fn mul_add(self, a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }

    #[inline(always)]
    fn mul_add2(self, a: f64x2, b: f64x2, c: f64x2) -> f64x2 {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{__m128d, _mm_fmadd_pd};
            let (a, b, c): (__m128d, __m128d, __m128d) = (a.into(), b.into(), c.into());
            // SAFETY: a `Fused` exists only once `detect` has found FMA on this CPU.
            f64x2::from(unsafe { _mm_fmadd_pd(a, b, c) })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let (a, b, c) = (a.to_array(), b.to_array(), c.to_array());
            pair(a[0].mul_add(b[0], c[0]), a[1].mul_add(b[1], c[1]))
        }
    }
}
