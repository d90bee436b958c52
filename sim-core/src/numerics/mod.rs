//! The numerics the model is computed with, apart from the model: packed lanes and how
//! a·b + c is rounded, the ensemble's lanes of scenarios, the compares that give min and max, the cosine series, and which
//! compilation of the run loop the CPU takes.

pub(crate) mod compare;
pub(crate) mod cosine;
pub mod f64s;
pub mod kernel;
pub mod lanes;
