//! Simulation jobs: the durable queue, the workers, and their HTTP resources.

pub mod events;
pub mod model;
pub mod routes;
pub mod store;
pub mod traces;
pub mod worker;

pub use routes::router;
