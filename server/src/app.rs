//! Building and running the service: database, state, router, workers, shutdown.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use tokio::net::TcpListener;
use tokio::sync::{Notify, broadcast};
use tokio_util::sync::CancellationToken;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::services::ServeDir;
use tower_http::trace::TraceLayer;

use crate::config::ServeConfig;
use crate::error::AppError;
use crate::jobs::events::{EVENT_BUFFER, JobEvent};
use crate::jobs::worker::{self, RunControl, StopReason};
use crate::telemetry::Telemetry;

/// Largest accepted request body.
pub const BODY_LIMIT_BYTES: usize = 1 << 20;
/// How long a writer waits for SQLite's lock before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    #[error("cannot open the database {path}: {source}")]
    Database { path: String, source: sqlx::Error },
    #[error("cannot migrate the database: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: std::net::SocketAddr,
        source: std::io::Error,
    },
}

/// Everything a handler or a worker shares.
#[derive(Clone)]
pub struct AppState {
    pub db: SqlitePool,
    pub config: Arc<ServeConfig>,
    /// Names this process's workers in the lease column.
    pub instance_id: Arc<str>,
    pub events: broadcast::Sender<JobEvent>,
    /// Wakes an idle worker when a job is queued.
    pub queue: Arc<Notify>,
    pub shutdown: CancellationToken,
    pub telemetry: Arc<Telemetry>,
    runs: Arc<Mutex<HashMap<String, Arc<RunControl>>>>,
    workers: Arc<AtomicUsize>,
}

impl AppState {
    pub fn publish(&self, event: JobEvent) {
        // No subscriber is not an error.
        let _ = self.events.send(event);
    }

    fn runs(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<RunControl>>> {
        self.runs
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    pub fn register_run(&self, id: &str, control: &Arc<RunControl>) {
        self.runs().insert(id.to_string(), Arc::clone(control));
    }

    pub fn unregister_run(&self, id: &str) {
        self.runs().remove(id);
    }

    /// Asks the run of job `id`, if one is in this process, to stop.
    pub fn stop_run(&self, id: &str, reason: StopReason) {
        if let Some(control) = self.runs().get(id) {
            control.stop(reason);
        }
    }

    pub fn workers_running(&self) -> usize {
        self.workers.load(Ordering::SeqCst)
    }
}

/// Opens (creating it if needed) and migrates the database: WAL, a busy timeout, and a
/// full sync at commit so that an accepted job survives a crash, even of the machine.
///
/// One connection: SQLite has one writer anyway, and waiting in the pool's fair async
/// queue beats SQLite's busy handler, whose sleeps gave POST a 1 s tail under load.
/// Nothing may hold a transaction while it queries the pool.
pub async fn connect(config: &ServeConfig) -> Result<SqlitePool, StartupError> {
    let options = SqliteConnectOptions::new()
        .filename(&config.db)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Full)
        .busy_timeout(BUSY_TIMEOUT)
        .foreign_keys(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .map_err(|source| StartupError::Database {
            path: config.db.display().to_string(),
            source,
        })?;
    sqlx::migrate!("../migrations").run(&pool).await?;
    Ok(pool)
}

pub struct Application {
    listener: TcpListener,
    state: AppState,
}

impl Application {
    /// Opens the database, returns interrupted runs to the queue, binds the listener.
    pub async fn build(config: ServeConfig) -> Result<Application, StartupError> {
        let db = connect(&config).await?;
        let requeued = crate::jobs::store::requeue_all_running(&db)
            .await
            .map_err(|source| StartupError::Database {
                path: config.db.display().to_string(),
                source,
            })?;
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
        let state = AppState {
            db,
            config: Arc::new(config),
            instance_id: uuid::Uuid::now_v7().to_string().into(),
            events: broadcast::channel(EVENT_BUFFER).0,
            queue: Arc::new(Notify::new()),
            shutdown: CancellationToken::new(),
            telemetry: Arc::new(Telemetry::default()),
            runs: Arc::default(),
            workers: Arc::default(),
        };
        Ok(Application { listener, state })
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

    /// Serves until SIGTERM or Ctrl-C; running jobs go back to the queue on the way out.
    pub async fn run_until_stopped(self) -> std::io::Result<()> {
        let Application { listener, state } = self;
        let count = state.config.worker_count();
        tracing::info!(workers = count, db = %state.config.db.display(), "starting");
        let workers = worker::spawn(&state, count);
        state.workers.store(count, Ordering::SeqCst);
        tokio::spawn(stop_on_signal(state.shutdown.clone()));
        let shutdown = state.shutdown.clone();
        let served = axum::serve(listener, router(state.clone()))
            .with_graceful_shutdown(async move { shutdown.cancelled().await })
            .await;
        for handle in workers {
            let _ = handle.await;
        }
        state.workers.store(0, Ordering::SeqCst);
        state.db.close().await;
        tracing::info!("stopped");
        served
    }
}

async fn stop_on_signal(shutdown: CancellationToken) {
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
    }
    tracing::info!("shutdown requested");
    shutdown.cancel();
}

/// The whole service: the API, the operations endpoints, the page at `/`.
pub fn router(state: AppState) -> Router {
    let api = crate::jobs::router()
        .merge(crate::scenarios::router())
        .merge(crate::ops::api_router())
        .fallback(not_found);
    Router::new()
        .nest("/api/v1", api)
        .merge(crate::ops::router())
        .fallback_service(ServeDir::new(&state.config.static_dir))
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(BODY_LIMIT_BYTES))
        .layer(CatchPanicLayer::custom(panic_response))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            count_requests,
        ))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

async fn not_found() -> AppError {
    AppError::NotFound("no such resource".to_string())
}

async fn method_not_allowed() -> AppError {
    AppError::MethodNotAllowed
}

/// A panicking handler answers a logged 500 problem, never a dropped connection.
fn panic_response(panic: Box<dyn std::any::Any + Send>) -> Response {
    let message = crate::error::panic_message(panic.as_ref());
    AppError::Internal(format!("a handler panicked: {message}")).into_response()
}

async fn count_requests(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let method = request.method().to_string();
    let response = next.run(request).await;
    state
        .telemetry
        .count_request(&method, response.status().as_u16());
    response
}
