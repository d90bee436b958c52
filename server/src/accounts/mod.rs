//! Accounts: users with org-wide roles, how a request proves who it is (a session, an
//! API token, or nobody under `--auth none`), and the principal every service acts for.

pub mod model;
pub mod secrets;
pub mod service;
pub mod store;

pub use model::{Principal, Role};
pub use service::{AccountError, AccountService};
