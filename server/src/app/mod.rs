//! Wiring: the database, the stores, the services and the workers, the HTTP router over
//! them, and running until stopped. Only this module and `main` see every layer.

pub mod state;

use std::sync::Arc;

use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use self::state::AppState;
use crate::archive::ArchiveService;
use crate::archive::store::ArchiveStore;
use crate::config::ServeConfig;
use crate::db::{Database, OpenError, StoreError};
use crate::jobs::JobService;
use crate::jobs::events::Events;
use crate::jobs::store::JobStore;
use crate::jobs::worker::{WorkerSettings, Workers};
use crate::telemetry::Telemetry;
use crate::traces::TraceService;
use crate::traces::store::TraceStore;

#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    #[error(transparent)]
    Database(#[from] OpenError),
    #[error("cannot return interrupted runs to the queue: {0}")]
    Requeue(#[from] StoreError),
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: std::net::SocketAddr,
        source: std::io::Error,
    },
}

pub struct Application {
    listener: TcpListener,
    state: AppState,
}

/// The services over one database, and the worker pool that runs its jobs.
pub fn services(database: Database, config: ServeConfig) -> AppState {
    let pool = database.pool.clone();
    let shutdown = CancellationToken::new();
    let telemetry = Arc::new(Telemetry::default());
    let events = Events::default();
    let job_store = JobStore::new(pool.clone());
    let workers = Workers::new(
        job_store.clone(),
        events.clone(),
        WorkerSettings {
            count: config.worker_count(),
            time_cap_s: config.job_time_cap_s,
            fault_injection: config.fault_injection,
        },
        Arc::clone(&telemetry),
        shutdown.clone(),
    );
    let archive = ArchiveService::new(ArchiveStore::new(pool.clone()));
    let jobs = JobService::new(
        job_store,
        archive.clone(),
        events,
        workers.clone(),
        config.queue_cap,
    );
    AppState {
        jobs,
        archive,
        traces: TraceService::new(TraceStore::new(pool)),
        workers,
        database,
        config: Arc::new(config),
        shutdown,
        telemetry,
    }
}

impl Application {
    /// Opens the database, returns interrupted runs to the queue, binds the listener.
    pub async fn build(config: ServeConfig) -> Result<Application, StartupError> {
        let database = Database::open(&config.db).await?;
        let requeued = JobStore::new(database.pool.clone())
            .requeue_all_running()
            .await?;
        if requeued > 0 {
            tracing::warn!(requeued, "interrupted runs returned to the queue");
        }
        let listener =
            TcpListener::bind(config.listen)
                .await
                .map_err(|source| StartupError::Bind {
                    addr: config.listen,
                    source,
                })?;
        Ok(Application {
            listener,
            state: services(database, config),
        })
    }

    pub fn local_addr(&self) -> std::net::SocketAddr {
        self.listener
            .local_addr()
            .expect("a bound listener has an address")
    }

    pub fn port(&self) -> u16 {
        self.local_addr().port()
    }

    /// Cancelling this token stops the application as SIGTERM does (in-process tests).
    pub fn shutdown_token(&self) -> CancellationToken {
        self.state.shutdown.clone()
    }

    /// Serves until the shutdown token is cancelled; running jobs go back to the queue
    /// on the way out.
    pub async fn run_until_stopped(self) -> std::io::Result<()> {
        let Application { listener, state } = self;
        tracing::info!(
            workers = state.config.worker_count(),
            db = %state.config.db.display(),
            "starting"
        );
        let workers = state.workers.start();
        let shutdown = state.shutdown.clone();
        let served = axum::serve(listener, crate::http::router(state.clone()))
            .with_graceful_shutdown(async move { shutdown.cancelled().await })
            .await;
        workers.stopped().await;
        state.database.close().await;
        tracing::info!("stopped");
        served
    }
}

/// Cancels `shutdown` on SIGTERM or Ctrl-C: the binary's way to stop, not an in-process
/// test's, whose process-wide signals are not the application's.
pub async fn stop_on_signal(shutdown: CancellationToken) {
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(error) => {
                tracing::error!(%error, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = terminate => {}
        _ = shutdown.cancelled() => return,
    }
    tracing::info!("shutdown requested");
    shutdown.cancel();
}
