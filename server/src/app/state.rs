//! What every handler shares: the domain services, wired once by [`super::Application`].

use std::sync::Arc;

use tokio_util::sync::CancellationToken;

use crate::accounts::AccountService;
use crate::archive::ArchiveService;
use crate::audit::Audit;
use crate::cluster::Cluster;
use crate::config::ServeConfig;
use crate::db::Database;
use crate::gate::Gate;
use crate::jobs::JobService;
use crate::jobs::worker::Workers;
use crate::studies::service::StudyService;
use crate::telemetry::Telemetry;
use crate::traces::TraceService;

#[derive(Clone)]
pub struct AppState {
    pub accounts: AccountService,
    pub audit: Audit,
    pub jobs: JobService,
    pub studies: StudyService,
    pub archive: ArchiveService,
    pub traces: TraceService,
    pub workers: Workers,
    /// This node among those that share the database.
    pub cluster: Cluster,
    pub database: Database,
    pub config: Arc<ServeConfig>,
    pub shutdown: CancellationToken,
    pub telemetry: Arc<Telemetry>,
    /// Who may in, and how often.
    pub gate: Arc<Gate>,
}
