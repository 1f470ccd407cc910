//! The training service: data sets with immutable revisions and PR3Net training
//! jobs over gRPC (`pr3.v1.TrainingService`, proto/pr3/v1/training.proto).
//!
//! A data set revision is a folder in the layout `pr3 train --data` reads, kept in
//! the artifact store; a job trains on one revision with `pr3_train::train` (the
//! code and configuration `pr3 train` uses, so the same inputs, seed and machine
//! give the same weights), then stores the model folder by content and registers
//! it in the model registry the pose service serves from. Jobs live in the
//! database and outlive the process.

pub mod config;
pub mod convert;
pub mod dataset_files;
pub mod edits;
pub mod error;
mod grpc;
pub mod jobs;
pub mod progress;
pub mod request;

pub use config::{Config, TrainingServiceArgs};
pub use error::TrainingError;

use pr3_grpc::GrpcServer;
use pr3_proto::v1::training_service_server::TrainingServiceServer;
use pr3_store::{ArtifactStore, Database, LocalArtifacts};
use std::future::Future;
use std::sync::Arc;
use tokio::net::TcpListener;
use tonic::server::NamedService;

/// Serves `config` on `listener` until `shutdown` resolves, then drains.
///
/// The database is connected and migrated first, and the jobs a dead process left
/// RUNNING are marked INTERRUPTED before health reports SERVING. On shutdown a
/// running training stops at its next step and is left INTERRUPTED, to be resumed.
pub async fn serve(
    config: Config,
    listener: TcpListener,
    shutdown: impl Future<Output = ()>,
) -> Result<(), TrainingError> {
    let db = Database::connect(&config.database).await?;
    let artifacts: Arc<dyn ArtifactStore> = Arc::new(LocalArtifacts::open(&config.artifacts)?);
    let datasets = Arc::new(dataset_files::DatasetFiles::new(db.clone(), Arc::clone(&artifacts)));
    let jobs = Arc::new(jobs::Jobs::new(
        db.clone(),
        artifacts,
        Arc::clone(&datasets),
        config.device,
        config.progress_interval,
        config.work_dir.clone(),
    ));
    for id in jobs.recover().await? {
        tracing::warn!(job = %id, "was running when the service last stopped: now INTERRUPTED");
    }
    let names = [<TrainingServiceServer<grpc::TrainingApi> as NamedService>::NAME];
    let server = GrpcServer::new(&names).await;
    let readiness = server.readiness();
    let api = TrainingServiceServer::new(grpc::TrainingApi { datasets, jobs: Arc::clone(&jobs), db })
        .max_decoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES);
    let stop_jobs = {
        let jobs = Arc::clone(&jobs);
        async move {
            shutdown.await;
            jobs.stop();
        }
    };
    let serving = server.serve(|routes| routes.add_service(api), listener, config.limits, stop_jobs);
    readiness.ready().await;
    let (served, ()) = tokio::join!(serving, jobs.run_workers(config.workers));
    Ok(served?)
}
