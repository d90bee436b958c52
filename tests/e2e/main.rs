//! End-to-end tests: the app on port 0, a temp SQLite file, a real HTTP client. The API
//! suites run the app in this process ([`harness::TestApp`]); lifecycle, durability, the
//! browser and the command line run the real binary ([`harness::TestServer`]).
//! Timeouts in here are hang guards, never speed requirements. `main_postgres.rs` runs
//! the API suites again on PostgreSQL.

/// The database of every test server here.
const BACKEND: harness::Backend = harness::Backend::Sqlite;

mod fixtures;
mod harness;

mod access;
mod admission;
mod browser;
mod browser_accuracy;
mod browser_recordings;
mod browser_studies;
mod cli;
mod connections;
mod durability;
mod durability_tools;
mod errors;
mod jobs;
mod lifecycle;
mod odd_input;
mod openapi;
mod ops;
mod pg_cluster;
mod receipts;
mod recordings;
mod reliability;
mod scenarios;
mod storage;
mod streaming;
mod studies;
