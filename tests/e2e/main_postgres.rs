//! The end-to-end API suites of `main.rs` again, on PostgreSQL: each test's servers on a
//! fresh database of their own in a throwaway cluster this process starts
//! ([`harness::postgres`]). Left out: the browser, the command line without a server
//! and the OpenAPI fuzzing, none of which depends on the backend; the tests about SQLite
//! itself skip here and say why ([`harness::sqlite_only`]).

/// The database of every test server here.
const BACKEND: harness::Backend = harness::Backend::Postgres;

mod fixtures;
mod harness;

mod access;
mod admission;
mod cluster;
mod connections;
mod durability;
mod durability_tools;
mod errors;
mod jobs;
mod lifecycle;
mod odd_input;
mod ops;
mod pg_cluster;
mod receipts;
mod recordings;
mod reliability;
mod scenarios;
mod storage;
mod streaming;
mod studies;
