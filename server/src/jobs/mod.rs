//! Simulation jobs: the durable queue, its rules, and the workers that run it.

pub mod admission;
pub mod events;
pub mod model;
pub mod service;
pub mod store;
pub mod verify;
pub mod worker;

pub use service::{JobError, JobService};
