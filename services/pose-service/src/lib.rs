//! The pose service: trained PR3Net models served over gRPC
//! (`pr3.v1.PoseService`, proto/pr3/v1/pose.proto).
//!
//! A request's image is decoded and checked on the blocking pool, its network
//! frame queued to the model's inference thread ([`batcher`]: one thread owns the
//! network, batching whatever is queued), and the template alignment, the costly
//! half, runs back on the blocking pool so that it uses the other cores. The
//! answer is the same pose as `pr3 predict` prints for the same model and image,
//! with an [`outcome::Outcome`] that agrees with its doubt.

pub mod batcher;
pub mod config;
mod convert;
pub mod error;
mod grpc;
pub mod models;
pub mod outcome;
pub mod pipeline;

pub use config::{Config, ModelArg, PoseServiceArgs};
pub use error::PoseError;

use pr3_grpc::GrpcServer;
use pr3_proto::v1::pose_service_server::PoseServiceServer;
use std::future::Future;
use std::sync::Arc;
use tokio::net::TcpListener;
use tonic::server::NamedService;

/// Serves `config` on `listener` until `shutdown` resolves, then drains.
///
/// Health answers NOT_SERVING from the start until every `--model` is loaded and
/// warmed up; a model that fails to load ends the service with that error.
pub async fn serve(config: Config, listener: TcpListener, shutdown: impl Future<Output = ()>) -> Result<(), PoseError> {
    if tch::get_num_threads() != config.torch_threads as i32 {
        tch::set_num_threads(config.torch_threads as i32);
    }
    let names = [<PoseServiceServer<grpc::PoseApi> as NamedService>::NAME];
    let server = GrpcServer::new(&names).await;
    let readiness = server.readiness();
    let pipeline = Arc::new(pipeline::Pipeline::new(config.cpu_workers));
    let table = Arc::new(models::ModelTable::default());
    let api = grpc::PoseApi::new(Arc::clone(&table), Arc::clone(&pipeline));
    let pose = PoseServiceServer::new(api)
        .max_decoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(pr3_grpc::MAX_MESSAGE_BYTES);
    let serving = server.serve(|routes| routes.add_service(pose), listener, config.limits, shutdown);
    let loading = async {
        for spec in &config.models {
            let model = models::load_folder(spec, &config.batching).await?;
            tracing::info!(model = %model.reference, dir = %spec.dir.display(), "model loaded and warmed up");
            table.insert(model)?;
        }
        readiness.ready().await;
        Ok::<(), PoseError>(())
    };
    tokio::pin!(serving);
    tokio::select! {
        served = &mut serving => return served.map_err(PoseError::from),
        loaded = loading => loaded?,
    }
    serving.await.map_err(PoseError::from)
}
