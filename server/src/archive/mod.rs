//! The team-shared scenario archive: named scenarios, each a line of immutable versions.

pub mod diff;
pub mod model;
pub mod service;
pub mod store;
pub mod transfer;

pub use service::{ArchiveError, ArchiveService};
