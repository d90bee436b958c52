//! The command line: `csdlab serve` (the default), `csdlab run`, `csdlab presets`, the
//! account commands and `csdlab backup`.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::cluster::Role;
use crate::db::{Connections, Location};

#[derive(Debug, Parser)]
#[command(
    name = "csdlab",
    version,
    about = "Aircraft constant-speed-drive simulation lab"
)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Without a subcommand, csdlab serves with these flags.
    #[command(flatten)]
    pub serve: ServeConfig,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the HTTP job service (the default).
    Serve(ServeConfig),
    /// Run one scenario and print the result as JSON.
    Run(RunArgs),
    /// Print every preset scenario as JSON.
    Presets,
    /// Add or list users.
    Users(UsersArgs),
    /// Make API tokens.
    Token(TokenArgs),
    /// Print a one-time login URL for a user (valid 15 minutes, single use).
    LoginLink(LoginLinkArgs),
    /// Copy the database consistently, also while a server runs on it and writes.
    Backup(BackupArgs),
    /// Run a study (a family of scenarios) on all cores, without a server, and print its
    /// summary as JSON.
    Study(StudyArgs),
}

#[derive(Debug, Args)]
pub struct StudyArgs {
    /// The study definition, JSON (as `POST /api/v1/studies` takes it).
    pub study: PathBuf,
    /// Also write the members table (one row per member) as CSV to this file.
    #[arg(long)]
    pub table: Option<PathBuf>,
    /// Threads that run members [default: one per CPU].
    #[arg(long)]
    pub workers: Option<usize>,
    /// Most members the study may have.
    #[arg(long, default_value_t = 10_000)]
    pub max_study_members: u32,
    /// Recordings for the study's base document (`base.scenario`).
    #[command(flatten)]
    pub recordings: RecordingArgs,
}

#[derive(Debug, Args)]
pub struct BackupArgs {
    /// The SQLite database file to copy (a running server's, or a stopped one's); a
    /// PostgreSQL database is backed up with `pg_dump`.
    #[arg(long, env = "CSDLAB_DB", default_value = "csdlab.db")]
    pub db: Location,
    /// The copy to write; it must not exist. `csdlab serve --db OUT` restores it.
    #[arg(long)]
    pub to: PathBuf,
}

/// The database the account commands work on.
#[derive(Debug, Clone, Args)]
pub struct DbArg {
    /// SQLite database file (or `sqlite://FILE`), created and migrated if needed, or a
    /// PostgreSQL URL (`postgres://user:password@host:port/database`), migrated if needed.
    #[arg(long, env = "CSDLAB_DB", default_value = "csdlab.db")]
    pub db: Location,
}

#[derive(Debug, Args)]
pub struct UsersArgs {
    #[command(subcommand)]
    pub command: UsersCommand,
}

#[derive(Debug, Subcommand)]
pub enum UsersCommand {
    /// Add a user.
    Add {
        name: String,
        #[arg(long, value_enum)]
        role: crate::accounts::Role,
        /// Read the user's password from the first line of standard input.
        #[arg(long)]
        password_stdin: bool,
        #[command(flatten)]
        db: DbArg,
    },
    /// List the users, one `NAME ROLE` line each.
    List {
        #[command(flatten)]
        db: DbArg,
    },
}

#[derive(Debug, Args)]
pub struct TokenArgs {
    #[command(subcommand)]
    pub command: TokenCommand,
}

#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Make a token for a user (created with --role if absent) and print only the token.
    Create {
        #[arg(long)]
        user: String,
        /// The role of a user this creates.
        #[arg(long, value_enum, default_value = "editor")]
        role: crate::accounts::Role,
        /// What the token is for.
        #[arg(long, default_value = "cli")]
        name: String,
        /// Days until it expires; absent: never.
        #[arg(long)]
        expires_days: Option<u32>,
        #[command(flatten)]
        db: DbArg,
    },
}

#[derive(Debug, Args)]
pub struct LoginLinkArgs {
    #[arg(long)]
    pub user: String,
    /// The server's URL the link starts with.
    #[arg(
        long,
        env = "CSDLAB_PUBLIC_URL",
        default_value = "http://127.0.0.1:8080"
    )]
    pub public_url: String,
    #[command(flatten)]
    pub db: DbArg,
}

/// The most trace samples sim-core keeps of one run.
const MAX_TRACE_SAMPLES: u64 = sim_core::validate::MAX_TRACE_SAMPLES as u64;

/// Settings of `csdlab serve`; every flag also reads an environment variable.
#[derive(Debug, Clone, Args)]
pub struct ServeConfig {
    /// Address to listen on; port 0 picks a free port.
    #[arg(long, env = "CSDLAB_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// SQLite database file (or `sqlite://FILE`), created and migrated on start, or a
    /// PostgreSQL URL (`postgres://user:password@host:port/database`) that any number of
    /// nodes share, migrated on start by the first.
    #[arg(long, env = "CSDLAB_DB", default_value = "csdlab.db")]
    pub db: Location,
    /// SQLite: read-only connections to the database beside its one writer, so that
    /// reads never wait for a write.
    #[arg(long, env = "CSDLAB_READ_CONNECTIONS", default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..))]
    pub read_connections: u32,
    /// PostgreSQL: connections of this node's pool, for requests and workers alike (each
    /// node also holds one for LISTEN). N nodes need N × (this + 1) of the server's
    /// `max_connections`.
    #[arg(long, env = "CSDLAB_DB_POOL", default_value_t = 16, value_parser = clap::value_parser!(u32).range(2..))]
    pub db_pool: u32,
    /// What this node does: `api` serves the HTTP API without workers, `worker` runs
    /// jobs (its HTTP serves only health, readiness and metrics), `all` both. Many nodes
    /// share one PostgreSQL database; a SQLite file has one node.
    #[arg(long, env = "CSDLAB_ROLE", value_enum, default_value_t = Role::All)]
    pub role: Role,
    /// Simulations that run at the same time [default: the CPU count].
    #[arg(long, env = "CSDLAB_WORKERS")]
    pub workers: Option<usize>,
    /// Directory of the browser page, served at `/`.
    #[arg(long, env = "CSDLAB_STATIC_DIR", default_value = "static")]
    pub static_dir: PathBuf,
    /// Queued jobs beyond which a submission is refused with 429.
    #[arg(long, env = "CSDLAB_QUEUE_CAP", default_value_t = 1000)]
    pub queue_cap: u32,
    /// Members one study may have (a boundary search: probes in all).
    #[arg(long, env = "CSDLAB_MAX_STUDY_MEMBERS", default_value_t = 10_000)]
    pub max_study_members: u32,
    /// Simulation steps of queued jobs beyond which a submission is refused with 429
    /// [default: a hundred one-hour missions at the default 10 µs step].
    #[arg(
        long,
        env = "CSDLAB_MAX_QUEUED_STEPS",
        default_value_t = 36_000_000_000
    )]
    pub max_queued_steps: u64,
    /// Simulation steps one run may take: its simulated time over its step, and its
    /// accuracy companion's at half the step [default: a one-hour mission at a given
    /// 10 µs step, 3.6e8 steps and 7.2e8 of its companion].
    #[arg(
        long,
        env = "CSDLAB_MAX_STEPS_PER_RUN",
        default_value_t = 1_080_000_000
    )]
    pub max_steps_per_run: u64,
    /// Trace samples one transient run may keep, 2 to sim-core's bound of 2,000,000.
    #[arg(
        long,
        env = "CSDLAB_MAX_TRACE_SAMPLES",
        default_value_t = MAX_TRACE_SAMPLES,
        value_parser = clap::value_parser!(u64).range(2..=MAX_TRACE_SAMPLES)
    )]
    pub max_trace_samples: u64,
    /// Simulated seconds of one characteristic analysis (input speeds × load torques ×
    /// run_s) [default: as long as a one-hour mission; the preset's is 108 s].
    #[arg(long, env = "CSDLAB_MAX_CHARACTERISTIC_S", default_value_t = 3600.0)]
    pub max_characteristic_s: f64,
    /// Wall time one run may take before it fails, s.
    #[arg(long, env = "CSDLAB_JOB_TIME_CAP_S", default_value_t = 600.0)]
    pub job_time_cap_s: f64,
    /// How requests prove who they are: `session` (sign-in and API tokens) or `none`
    /// (one person on one machine: every request is the local admin; loopback only).
    #[arg(long, env = "CSDLAB_AUTH", value_enum, default_value = "session")]
    pub auth: AuthMode,
    /// The URL users reach this server by (e.g. https://csdlab.example.com): its host is
    /// accepted in `Host` besides the loopback names, and https makes cookies Secure.
    #[arg(long, env = "CSDLAB_PUBLIC_URL")]
    pub public_url: Option<String>,
    /// Requests one principal may make per second (bursts of 4 s worth are let through).
    #[arg(long, env = "CSDLAB_RATE_LIMIT_PER_S", default_value_t = 50)]
    pub rate_limit_per_s: u32,
    /// Largest accepted import file (`POST /api/v1/scenarios/import`), bytes [default: 256
    /// MiB]; every other request body is limited to 8 MiB.
    #[arg(long, env = "CSDLAB_IMPORT_LIMIT_BYTES", default_value_t = 256 << 20, hide_default_value = true)]
    pub import_limit_bytes: usize,
    /// Seconds a client has to send a whole request head, from when the server starts
    /// waiting for it (a new connection's first request, or a head once begun).
    #[arg(long, env = "CSDLAB_HEADER_TIMEOUT_S", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub header_timeout_s: u64,
    /// Seconds a keep-alive connection may wait between a response and the next request.
    #[arg(long, env = "CSDLAB_IDLE_TIMEOUT_S", default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..))]
    pub idle_timeout_s: u64,
    /// Seconds a request body may go without sending anything before it is answered 408.
    #[arg(long, env = "CSDLAB_BODY_TIMEOUT_S", default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..))]
    pub body_timeout_s: u64,
    /// Connections open at once; further ones wait in the listen queue [default: the
    /// open-file limit (raised to its hard limit at start) less 256, at most 65,536].
    #[arg(long, env = "CSDLAB_MAX_CONNECTIONS", value_parser = clap::value_parser!(u64).range(1..))]
    pub max_connections: Option<u64>,
    /// Bytes the database may hold (its pages in use plus its WAL) [default: unlimited];
    /// over it submissions and archive writes get 507 and a run's results are not
    /// stored (the job fails "storage full") until jobs are deleted.
    #[arg(long, env = "CSDLAB_MAX_DB_BYTES", value_parser = clap::value_parser!(u64).range(1..))]
    pub max_db_bytes: Option<u64>,
    /// Days after which a finished job's trace is dropped (its metrics and verdicts
    /// stay) unless the job is pinned [default: kept for ever].
    #[arg(long, env = "CSDLAB_TRACE_RETENTION_DAYS", value_parser = clap::value_parser!(u32).range(1..))]
    pub trace_retention_days: Option<u32>,
    /// Test hook: a job labelled `panic` panics inside its run.
    #[arg(long, env = "CSDLAB_FAULT_INJECTION", hide = true)]
    pub fault_injection: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AuthMode {
    Session,
    None,
}

impl ServeConfig {
    /// The connections to open to the database.
    pub fn connections(&self) -> Connections {
        Connections {
            sqlite_readers: self.read_connections,
            postgres_pool: self.db_pool,
        }
    }

    /// The workers this node runs: none on an `api` node.
    pub fn worker_count(&self) -> usize {
        if self.role.runs_workers() {
            self.parallelism()
        } else {
            0
        }
    }

    /// `--workers`, else the CPU count: the runs a node does at once (what a study's
    /// default probes are sized by, also on an `api` node).
    pub fn parallelism(&self) -> usize {
        self.workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
            .max(1)
    }
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario JSON file (partial: defaults fill the rest).
    #[arg(required_unless_present = "preset", conflicts_with = "preset")]
    pub scenario: Option<PathBuf>,
    /// Run a preset instead of a file.
    #[arg(long)]
    pub preset: Option<String>,
    /// Write the trace as CSV to this file (transient runs).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// What to compute [default: transient, or the preset's own analysis].
    #[arg(long)]
    pub analysis: Option<AnalysisArg>,
    #[command(flatten)]
    pub recordings: RecordingArgs,
}

/// Recorded profiles for a scenario document: each file's text becomes the `csv` (its
/// name the `name`) of the recording at `engine.n2_rpm` / `load.power_kw`, keeping the
/// options the document gives there.
#[derive(Debug, Clone, Args)]
pub struct RecordingArgs {
    /// A CSV of time and N2, read as the scenario's `engine.n2_rpm`.
    #[arg(long, value_name = "FILE")]
    pub n2_csv: Option<PathBuf>,
    /// A CSV of time and electrical load, read as the scenario's `load.power_kw`.
    #[arg(long, value_name = "FILE")]
    pub load_csv: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AnalysisArg {
    Transient,
    Characteristic,
}

impl From<AnalysisArg> for sim_core::Analysis {
    fn from(arg: AnalysisArg) -> Self {
        match arg {
            AnalysisArg::Transient => sim_core::Analysis::Transient,
            AnalysisArg::Characteristic => sim_core::Analysis::Characteristic,
        }
    }
}
