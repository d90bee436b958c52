//! Traces: how a run's samples are stored (blocks), read back, reduced and written as CSV.

pub mod codec;
pub mod csv;
pub mod formatters;
pub mod json;
pub mod reduce;
pub mod selection;
pub mod service;
pub mod store;

pub use codec::{Block, BlockWriter, TraceBlock};
pub use selection::{Selection, TraceQuery, TraceRequest};
pub use service::{TraceError, TraceService};
