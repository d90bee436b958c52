//! Wiring: the database, the stores, the services and the workers, the HTTP router over
//! them, and running until stopped. Only this module and `main` see every layer.

mod serve;
pub mod state;

use std::sync::Arc;

use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use self::serve::ConnectionLimits;
use self::state::AppState;
use crate::accounts::AccountError;
use crate::accounts::AccountService;
use crate::accounts::store::AccountStore;
use crate::archive::ArchiveService;
use crate::archive::store::ArchiveStore;
use crate::audit::Audit;
use crate::cluster::store::NodeStore;
use crate::cluster::{Cluster, Inbox, Node};
use crate::config::{AuthMode, ServeConfig};
use crate::db::{Database, OpenError, StoreError};
use crate::gate::Gate;
use crate::jobs::admission::Limits;
use crate::jobs::events::Events;
use crate::jobs::store::{JobStore, QueueCaps};
use crate::jobs::worker::{WorkerSettings, Workers};
use crate::jobs::{JobError, JobService};
use crate::studies::events::StudyEvents;
use crate::studies::runner::StudyRunner;
use crate::studies::service::{StudyError, StudyLimits, StudyService};
use crate::studies::store::StudyStore;
use crate::telemetry::Telemetry;
use crate::traces::TraceService;
use crate::traces::store::TraceStore;
use crate::work::Relay;

#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    #[error(transparent)]
    Database(#[from] OpenError),
    #[error("cannot return interrupted runs to the queue: {0}")]
    Requeue(#[from] JobError),
    #[error("cannot return interrupted study members to the queue: {0}")]
    RequeueMembers(#[from] StudyError),
    #[error("cannot fill in the archive's name keys: {0}")]
    NameKeys(#[source] StoreError),
    #[error(
        "--auth none is for one person on one machine: it needs a loopback --listen \
         address, not {0}"
    )]
    AuthNoneExposed(std::net::SocketAddr),
    #[error("cannot prepare the first sign-in: {0}")]
    Bootstrap(#[from] AccountError),
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: std::net::SocketAddr,
        source: std::io::Error,
    },
}

pub struct Application {
    listener: TcpListener,
    state: AppState,
    connection_limits: ConnectionLimits,
    /// On a database that had no user: the one-time sign-in link of the `admin` made.
    first_login: Option<String>,
}

/// The services over one database, and the worker pool that runs its jobs.
pub fn services(database: Database, config: ServeConfig) -> AppState {
    let shutdown = CancellationToken::new();
    let telemetry = Arc::new(Telemetry::default());
    let events = Events::default();
    let audit = Audit::new(&database);
    let accounts = AccountService::new(AccountStore::new(&database), audit.clone());
    let job_store = JobStore::new(&database);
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
    let archive = ArchiveService::new(
        ArchiveStore::new(&database),
        accounts.clone(),
        audit.clone(),
    );
    let limits = Limits {
        queue: QueueCaps {
            jobs: config.queue_cap,
            steps: config.max_queued_steps,
        },
        max_steps_per_run: config.max_steps_per_run,
        max_trace_samples: config.max_trace_samples,
        max_characteristic_s: config.max_characteristic_s,
    };
    let jobs = JobService::new(
        job_store.clone(),
        archive.clone(),
        events.clone(),
        workers.clone(),
        audit.clone(),
        limits,
    );
    let cluster = Cluster::new(
        NodeStore::new(&database),
        job_store.clone(),
        Node {
            id: workers.node_id().to_string(),
            role: config.role,
            host: crate::cluster::host_name(),
            workers: config.worker_count(),
        },
    );
    let relay: Arc<dyn Relay> = Arc::new(cluster.clone());
    events.relay_to(Arc::clone(&relay));
    workers.wake_handle().relay_to(Arc::clone(&relay));
    let study_events = StudyEvents::default();
    study_events.relay_to(relay);
    let study_runner = StudyRunner::new(
        StudyStore::new(&database),
        study_events.clone(),
        workers.wake_handle(),
        shutdown.clone(),
        config.max_study_members,
        config.parallelism(),
    );
    workers.run_also(Arc::new(study_runner.clone()));
    cluster.deliver_to(Inbox {
        events,
        wake: workers.wake_handle(),
        study_events,
        jobs: job_store.clone(),
        workers: workers.clone(),
    });
    let studies = StudyService::new(
        study_runner,
        archive.clone(),
        audit.clone(),
        limits,
        StudyLimits {
            max_members: config.max_study_members,
            default_probes: config.parallelism() as u32,
        },
    );
    let gate = Gate::new(
        config.auth,
        config.public_url.as_deref(),
        config.rate_limit_per_s,
    );
    AppState {
        accounts,
        audit,
        jobs,
        studies,
        archive,
        traces: TraceService::new(TraceStore::new(&database)),
        workers,
        cluster,
        database,
        config: Arc::new(config),
        shutdown,
        telemetry,
        gate: Arc::new(gate),
    }
}

impl Application {
    /// Opens the database, returns interrupted runs to the queue, binds the listener.
    pub async fn build(config: ServeConfig) -> Result<Application, StartupError> {
        if config.auth == AuthMode::None && !config.listen.ip().is_loopback() {
            return Err(StartupError::AuthNoneExposed(config.listen));
        }
        let open_files = serve::raise_open_file_limit();
        let connection_limits = ConnectionLimits::new(&config, open_files);
        let database = Database::open(&config.db, config.connections())
            .await?
            .with_max_bytes(config.max_db_bytes);
        let clashes = ArchiveStore::new(&database)
            .fill_name_keys()
            .await
            .map_err(StartupError::NameKeys)?;
        for (name, other) in clashes {
            tracing::warn!(
                name,
                other,
                "two archived names clash ignoring Unicode form, case and look-alike \
                 letters; rename one"
            );
        }
        let listener =
            TcpListener::bind(config.listen)
                .await
                .map_err(|source| StartupError::Bind {
                    addr: config.listen,
                    source,
                })?;
        let state = services(database, config);
        let recovered = state.jobs.recover_interrupted().await?;
        state.studies.recover_interrupted().await?;
        if recovered.requeued > 0 {
            tracing::warn!(
                requeued = recovered.requeued,
                "interrupted runs returned to the queue"
            );
        }
        let first_login = match state.config.auth {
            AuthMode::Session => state.accounts.bootstrap().await?,
            AuthMode::None => None,
        };
        Ok(Application {
            listener,
            state,
            connection_limits,
            first_login,
        })
    }

    /// The URL of this server as users reach it: `--public-url`, else the bound address.
    pub fn base_url(&self) -> String {
        match &self.state.config.public_url {
            Some(url) => url.trim_end_matches('/').to_string(),
            None => format!("http://{}", self.local_addr()),
        }
    }

    /// On a database that had no user: the one-time URL that signs its new `admin` in.
    pub fn first_login_url(&self) -> Option<String> {
        self.first_login
            .as_ref()
            .map(|secret| format!("{}/login?once={secret}", self.base_url()))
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
        let Application {
            listener,
            state,
            connection_limits,
            ..
        } = self;
        tracing::info!(
            node = %state.cluster.node().id,
            role = state.config.role.as_str(),
            workers = state.config.worker_count(),
            db = %state.config.db,
            backend = state.database.backend_name(),
            max_connections = connection_limits.max_connections,
            "starting"
        );
        let node_tasks = match state.cluster.start(state.shutdown.clone()).await {
            Ok(tasks) => tasks,
            Err(error) => {
                tracing::error!(%error, "cannot register this node");
                Vec::new()
            }
        };
        let workers = state.workers.start();
        if let Some(days) = state.config.trace_retention_days {
            tokio::spawn(drop_expired_traces(state.clone(), days));
        }
        let router = crate::http::router(state.clone());
        serve::serve(listener, router, connection_limits, state.shutdown.clone()).await;
        workers.stopped().await;
        for task in node_tasks {
            let _ = task.await;
        }
        state.database.close().await;
        tracing::info!("stopped");
        Ok(())
    }
}

/// How often the trace retention looks for expired traces (and once at start).
const RETENTION_PERIOD: std::time::Duration = std::time::Duration::from_secs(3600);

/// `--trace-retention-days`: drops the traces of unpinned jobs finished more than
/// `days` days ago, at start and then every [`RETENTION_PERIOD`], until shutdown.
async fn drop_expired_traces(state: AppState, days: u32) {
    let mut tick = tokio::time::interval(RETENTION_PERIOD);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = state.shutdown.cancelled() => return,
        }
        match state.jobs.drop_expired_traces(days).await {
            Ok(0) => {}
            Ok(dropped) => tracing::info!(dropped, days, "trace retention dropped traces"),
            Err(error) => tracing::warn!(%error, "trace retention failed; retrying later"),
        }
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
