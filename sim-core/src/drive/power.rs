//! The six power flows of MODEL.md §8's energy balance: named, for the plain model
//! ([`Plant::derivative`](super::Plant::derivative)) and the energies, and in the packed
//! pairs the RK4 kernel keeps them in.

use std::ops::{Add, Mul};

use crate::numerics::lanes::{f64x2, pair};

/// Instantaneous power flows, W (or, summed over a run, energies, J).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PowerFlows {
    /// Into the drive from the gearbox: T_in·ω_in.
    pub input: f64,
    /// Delivered to the electrical load: T_L·ω_out.
    pub output: f64,
    /// Lost to the laminar leakage: Q_leak·p.
    pub leakage: f64,
    /// Lost through the relief valve: Q_relief·p.
    pub relief: f64,
    /// Pump and motor viscous losses: B_p·ω_p² + B_m·ω_m².
    pub viscous: f64,
    /// The generator's windage: k_w·ω_out².
    pub windage: f64,
}

impl PowerFlows {
    /// Every loss: leakage, relief, viscous and windage.
    pub fn losses(&self) -> f64 {
        self.leakage + self.relief + self.viscous + self.windage
    }

    /// The six in declaration order.
    #[cfg(test)]
    pub fn to_array(self) -> [f64; 6] {
        [
            self.input,
            self.output,
            self.leakage,
            self.relief,
            self.viscous,
            self.windage,
        ]
    }

    fn map2(self, other: PowerFlows, f: impl Fn(f64, f64) -> f64) -> PowerFlows {
        PowerFlows {
            input: f(self.input, other.input),
            output: f(self.output, other.output),
            leakage: f(self.leakage, other.leakage),
            relief: f(self.relief, other.relief),
            viscous: f(self.viscous, other.viscous),
            windage: f(self.windage, other.windage),
        }
    }
}

impl Add for PowerFlows {
    type Output = PowerFlows;
    fn add(self, other: PowerFlows) -> PowerFlows {
        self.map2(other, |a, b| a + b)
    }
}

impl Mul<f64> for PowerFlows {
    type Output = PowerFlows;
    fn mul(self, k: f64) -> PowerFlows {
        self.map2(self, |a, _| a * k)
    }
}

/// The six power flows in the packed pairs the step keeps them in: (input, output),
/// (leakage, viscous), (relief, windage). A step returns their RK4 sums
/// P1 + 2·P2 + 2·P3 + P4 (W); the run adds up h/6 of those, the energies (J).
#[derive(Debug, Clone, Copy, Default)]
pub struct PowerPairs(pub [f64x2; 3]);

impl From<PowerFlows> for PowerPairs {
    #[inline(always)]
    fn from(f: PowerFlows) -> PowerPairs {
        PowerPairs([
            pair(f.input, f.output),
            pair(f.leakage, f.viscous),
            pair(f.relief, f.windage),
        ])
    }
}

impl PowerPairs {
    /// The six, named.
    pub fn to_flows(self) -> PowerFlows {
        let [[input, output], [leakage, viscous], [relief, windage]] = self.0.map(|p| p.to_array());
        PowerFlows {
            input,
            output,
            leakage,
            relief,
            viscous,
            windage,
        }
    }
}
