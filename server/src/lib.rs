//! csdlab: the command line and the HTTP job service around `sim-core`.
//!
//! Data flows one way: request → validated scenario → job row → worker → `sim_core::run`
//! → trace and metrics → database → response. Imports point one way too: `app` wires
//! `http` → the domain (`jobs`, `archive`, `traces`) → {`db`, sim-core}; nothing below
//! `http` imports it.

pub mod accounts;
pub mod admin;
pub mod app;
pub mod archive;
pub mod audit;
pub mod cli;
pub mod cluster;
pub mod config;
pub mod db;
pub mod gate;
pub mod http;
pub mod input;
pub mod jobs;
pub mod pagination;
pub mod priority;
pub mod receipt;
pub mod run;
pub mod studies;
pub mod telemetry;
pub mod text;
pub mod traces;
pub mod work;

use std::process::ExitCode;

use config::{Cli, Command, ServeConfig};

/// Runs the command line.
pub fn main(cli: Cli) -> ExitCode {
    match cli.command {
        Some(Command::Run(args)) => cli::run(args),
        Some(Command::Presets) => cli::presets(),
        Some(Command::Study(args)) => cli::study(args),
        Some(Command::Serve(config)) => serve(config),
        Some(Command::Users(args)) => admin::users(args.command),
        Some(Command::Token(args)) => admin::token(args.command),
        Some(Command::LoginLink(args)) => admin::login_link(args),
        Some(Command::Backup(args)) => admin::backup(args),
        None => serve(cli.serve),
    }
}

/// `csdlab serve`: prints `csdlab listening on http://IP:PORT` once bound, then serves.
pub fn serve(config: ServeConfig) -> ExitCode {
    telemetry::init_logging();
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(runtime) => runtime,
        Err(error) => {
            tracing::error!(%error, "cannot start the async runtime");
            return ExitCode::FAILURE;
        }
    };
    runtime.block_on(async {
        let app = match app::Application::build(config).await {
            Ok(app) => app,
            Err(error) => {
                tracing::error!(%error, "cannot start");
                return ExitCode::FAILURE;
            }
        };
        println!("csdlab listening on http://{}", app.local_addr());
        if let Some(url) = app.first_login_url() {
            println!("csdlab: sign in as admin at {url}");
        }
        tokio::spawn(app::stop_on_signal(app.shutdown_token()));
        match app.run_until_stopped().await {
            Ok(()) => ExitCode::SUCCESS,
            Err(error) => {
                tracing::error!(%error, "the server failed");
                ExitCode::FAILURE
            }
        }
    })
}
