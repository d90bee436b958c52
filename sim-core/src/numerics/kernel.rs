//! Which compilation of the run loop this CPU takes: FMA (with AVX-512's registers where
//! there are), or the portable one.

use super::lanes::Fused;

/// Which compilation of the run this CPU takes.
#[derive(Debug, Clone, Copy)]
pub enum Kernel {
    /// Every x86-64: separate multiplies and adds.
    Separate,
    /// Fused multiply-add.
    Fused(Fused),
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub fn detect() -> Kernel {
        Fused::detect().map_or(Kernel::Separate, Kernel::Fused)
    }

    /// The kernel's name in a reproducibility receipt: `"fused"` or `"portable"` (the
    /// separate multiplies and adds every x86-64 has).
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Separate => "portable",
            Kernel::Fused(_) => "fused",
        }
    }
}

/// The name of the kernel `sim::run` and `sim::run_many` take on this CPU (see
/// [`Kernel::name`]): the ensemble's lanes give the single run's results to the bit.
pub fn kernel_name() -> &'static str {
    Kernel::detect().name()
}
