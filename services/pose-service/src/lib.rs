//! The pose service: trained PR3Net models served over gRPC
//! (`pr3.v1.PoseService`, proto/pr3/v1/pose.proto).
//!
//! A request's image is decoded and checked on the blocking pool, its network
//! frame queued to the model's inference thread ([`batcher`]: one thread owns the
//! network, batching whatever is queued), and the template alignment, the costly
//! half, runs back on the blocking pool so that it uses the other cores (and its
//! search, within it, on rayon's pool of all of them). The
//! answer is the same pose as `pr3 predict` prints for the same model and image,
//! with an [`outcome::Outcome`] that agrees with its doubt.

pub mod batcher;
pub mod config;
mod convert;
pub mod error;
mod grpc;
mod grpc_registry;
pub mod models;
pub mod outcome;
pub mod pipeline;
pub mod serving;

pub use config::{Config, ModelArg, PoseServiceArgs};
pub use error::PoseError;

use pr3_grpc::GrpcServer;
use pr3_proto::v1::model_registry_server::ModelRegistryServer;
use pr3_proto::v1::pose_service_server::PoseServiceServer;
use pr3_store::{Database, LocalArtifacts};
use std::future::Future;
use std::sync::Arc;
use tokio::net::TcpListener;
use tonic::server::NamedService;

/// Serves `config` on `listener` until `shutdown` resolves, then drains.
///
/// The registry database is connected and migrated first. Health answers
/// NOT_SERVING from the start until every `--model` folder is registered, loaded
/// and warmed up and the registry's models are loaded; a `--model` that fails ends
/// the service with that error (a broken registry entry is logged and skipped).
pub async fn serve(config: Config, listener: TcpListener, shutdown: impl Future<Output = ()>) -> Result<(), PoseError> {
    if tch::get_num_threads() != config.torch_threads as i32 {
        tch::set_num_threads(config.torch_threads as i32);
    }
    let registry = Database::connect(&config.database).await?;
    let artifacts = Arc::new(LocalArtifacts::open(&config.artifacts)?);
    let models = Arc::new(serving::Models::new(registry, artifacts, config.batching));
    let names = [
        <PoseServiceServer<grpc::PoseApi> as NamedService>::NAME,
        <ModelRegistryServer<grpc_registry::Registry> as NamedService>::NAME,
    ];
    let server = GrpcServer::new(&names).await;
    let readiness = server.readiness();
    let pipeline = Arc::new(pipeline::Pipeline::new(config.cpu_workers));
    let pose = PoseServiceServer::new(grpc::PoseApi::new(Arc::clone(&models), pipeline))
        .max_decoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES);
    let registry_api = ModelRegistryServer::new(grpc_registry::Registry::new(Arc::clone(&models)));
    let serving =
        server.serve(|routes| routes.add_service(pose).add_service(registry_api), listener, config.limits, shutdown);
    let loading = async {
        for spec in &config.models {
            let registered = models.serve_folder(&spec.name, &spec.dir).await?;
            tracing::info!(
                model = %spec.name,
                version = registered.version.version,
                dir = %spec.dir.display(),
                "--model registered, loaded and warmed up"
            );
        }
        models.sync().await?;
        readiness.ready().await;
        Ok::<(), PoseError>(())
    };
    tokio::pin!(serving);
    tokio::select! {
        served = &mut serving => return served.map_err(PoseError::from),
        loaded = loading => loaded?,
    }
    let refresh = async {
        let mut every = tokio::time::interval(config.registry_refresh);
        every.tick().await;
        loop {
            every.tick().await;
            if let Err(error) = models.sync().await {
                tracing::warn!(%error, "reading the model registry failed; serving what is loaded");
            }
        }
    };
    tokio::select! {
        served = serving => served.map_err(PoseError::from),
        () = refresh => unreachable!("the refresh loop never ends"),
    }
}
