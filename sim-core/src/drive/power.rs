//! The six power flows of MODEL.md §8's energy balance: as one vector for the plain
//! model ([`Plant::derivative`](super::Plant::derivative)), and in the packed pairs the RK4
//! kernel keeps them in.

use nalgebra::SVector;

use crate::numerics::lanes::f64x2;

/// Instantaneous power flows, W, for the energy balance of MODEL.md §8, as one vector
/// so that the RK4 weighting and the integration are packed operations.
pub type Powers = SVector<f64, 6>;

/// The six power flows of [`Powers`] in the packed pairs the step keeps them in:
/// (input, output), (leakage, viscous), (relief, windage). A step returns their RK4
/// sums P1 + 2·P2 + 2·P3 + P4 (W); the run adds up h/6 of those, the energies (J).
#[derive(Debug, Clone, Copy, Default)]
pub struct PowerPairs(pub [f64x2; 3]);

impl PowerPairs {
    /// The six as a [`Powers`] vector.
    pub fn to_powers(self) -> Powers {
        let [[input, output], [leakage, viscous], [relief, windage]] = self.0.map(|p| p.to_array());
        Powers::from([input, output, leakage, relief, viscous, windage])
    }
}

// The entries of [`Powers`].
pub const INPUT: usize = 0;
/// Delivered to the electrical load.
pub const OUTPUT: usize = 1;
pub const LEAKAGE: usize = 2;
pub const RELIEF: usize = 3;
/// Pump and motor viscous losses.
pub const VISCOUS: usize = 4;
pub const WINDAGE: usize = 5;
