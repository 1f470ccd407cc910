//! The teach store: recipes per object type with immutable revisions over gRPC
//! (`pr3.v1.TeachStore`, proto/pr3/v1/teach.proto).
//!
//! A recipe holds what the cell was taught once (camera calibration, P0, the model
//! and its acceptance rules, the reference pose, the taught viewpoints); the
//! recipes live in the database (`pr3_store::RecipeStore`, Postgres or SQLite), the
//! images they name in the artifact store, by content. The motion orchestrator
//! reads and writes recipes through this service; integrators can with grpcurl.

pub mod config;
pub mod convert;
pub mod error;
mod grpc;

pub use config::{Config, TeachStoreArgs};
pub use error::TeachError;

use pr3_grpc::GrpcServer;
use pr3_proto::v1::teach_store_server::TeachStoreServer;
use pr3_store::{ArtifactStore, Database, LocalArtifacts};
use std::future::Future;
use std::sync::Arc;
use tokio::net::TcpListener;
use tonic::server::NamedService;

/// Serves `config` on `listener` until `shutdown` resolves, then drains: health
/// says NOT_SERVING, calls in progress finish (every write is one transaction, so
/// none is left half-done).
///
/// The database is connected and migrated before health reports SERVING.
pub async fn serve(
    config: Config,
    listener: TcpListener,
    shutdown: impl Future<Output = ()>,
) -> Result<(), TeachError> {
    let db = Database::connect(&config.database).await?;
    let artifacts: Arc<dyn ArtifactStore> = Arc::new(LocalArtifacts::open(&config.artifacts)?);
    let names = [<TeachStoreServer<grpc::TeachApi> as NamedService>::NAME];
    let server = GrpcServer::new(&names).await;
    let readiness = server.readiness();
    let api = TeachStoreServer::new(grpc::TeachApi { db: db.clone(), artifacts })
        .max_decoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES);
    let serving = server.serve(|routes| routes.add_service(api), listener, config.limits, shutdown);
    readiness.ready().await;
    serving.await?;
    db.close().await;
    Ok(())
}
