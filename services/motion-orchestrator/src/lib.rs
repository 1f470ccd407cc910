//! The motion orchestrator: teaches recipes and runs inspections on one robot cell
//! (`pr3.v1.MotionOrchestrator`, proto/pr3/v1/orchestrator.proto).
//!
//! An inspection ([`inspect`]): move the camera to P0, measure the object's image
//! pose (pose service), turn it into the object's planar motion since teaching
//! through the recipe's calibration ([`placement`]), adapt every taught viewpoint
//! and check each before anything moves ([`plan`]), then visit and capture, every
//! step in the run's audit record ([`record`]). Teaching ([`teach`]) and the camera
//! calibration ([`calibrate`]) write recipe revisions through the teach store. The
//! arm ([`robot`]) latches every fault: nothing moves until ClearFault.

pub mod calibrate;
pub mod capture;
pub mod cell;
pub mod clients;
pub mod config;
pub mod error;
mod grpc;
pub mod inspect;
pub mod placement;
pub mod plan;
pub mod record;
pub mod robot;
pub mod teach;

pub use config::{Config, OrchestratorArgs};
pub use error::OrchestratorError;

use pr3_grpc::GrpcServer;
use pr3_proto::v1::motion_orchestrator_server::MotionOrchestratorServer;
use pr3_store::{ArtifactStore, Database, LocalArtifacts, RunStore};
use std::future::Future;
use std::sync::Arc;
use tokio::net::TcpListener;
use tonic::server::NamedService;

/// Serves `config` on `listener` until `shutdown` resolves, then stops the arm and
/// drains.
///
/// Before health reports SERVING the run database is migrated and this cell's runs
/// a dead process left RUNNING are marked INTERRUPTED (never resumed: the cell may
/// have changed since). The robot, the camera and the other services are connected
/// on first use, so the orchestrator starts before them.
pub async fn serve(
    config: Config,
    listener: TcpListener,
    shutdown: impl Future<Output = ()>,
) -> Result<(), OrchestratorError> {
    let db = Database::connect(&config.database).await?;
    for id in db.interrupt_runs(&config.cell, "the orchestrator restarted while it ran; it was not resumed").await? {
        tracing::warn!(run = %id, "was running when the orchestrator last stopped: now INTERRUPTED");
    }
    let images: Arc<dyn ArtifactStore> = Arc::new(LocalArtifacts::open(&config.artifacts)?);
    let clients = clients::Clients::new(&config.endpoints).map_err(|e| OrchestratorError::invalid("endpoints", e))?;
    let cell = Arc::new(cell::Cell::new(
        config.cell.clone(),
        robot::Robot::new(config.robot.clone()),
        clients,
        db.clone(),
        images,
        config.limits.clone(),
        ur_kinematics::UR5E,
    ));
    let names = [<MotionOrchestratorServer<grpc::OrchestratorApi> as NamedService>::NAME];
    let server = GrpcServer::new(&names).await;
    let readiness = server.readiness();
    let api = MotionOrchestratorServer::new(grpc::OrchestratorApi { cell: Arc::clone(&cell) })
        .max_decoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES);
    let stop_arm = {
        let cell = Arc::clone(&cell);
        async move {
            shutdown.await;
            // A draining orchestrator stops the arm first: no move outlives it.
            cell.stop();
        }
    };
    let serving = server.serve(|routes| routes.add_service(api), listener, config.server, stop_arm);
    readiness.ready().await;
    serving.await?;
    db.close().await;
    Ok(())
}
