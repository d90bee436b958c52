//! The team-shared scenario archive: named scenarios, each a line of immutable versions.

pub mod diff;
pub mod model;
pub mod routes;
pub mod store;

pub use routes::router;
