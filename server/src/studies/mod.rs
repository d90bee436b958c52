//! Studies: families of scenarios, defined by a base, the parameters that vary and a
//! design, judged member by member.

pub mod boundary;
pub mod definition;
pub mod design;
pub mod events;
pub mod local;
pub mod members;
pub mod model;
pub mod path;
pub mod results;
pub mod runner;
pub mod service;
pub mod store;
