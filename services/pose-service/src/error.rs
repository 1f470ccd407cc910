//! The pose service's errors, and their one mapping to gRPC statuses.

use pr3_grpc::status;
use std::path::PathBuf;
use tonic::Status;

/// What can go wrong serving poses. Each variant says what the caller can do.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// A request field is missing or wrong: the caller must change the request.
    #[error("{field}: {reason}")]
    InvalidField { field: &'static str, reason: String },
    /// No served model answers to the name asked for.
    #[error("model {asked:?} is not served (served: {served})")]
    ModelNotFound { asked: String, served: String },
    /// The model's queue is full: retry later, or elsewhere.
    #[error("model {model}: {capacity} requests are already waiting for the network; retry later")]
    QueueFull { model: String, capacity: usize },
    /// The caller's deadline passed while its request waited for the network.
    #[error("model {model}: the deadline passed while the request waited for the network")]
    DeadlineInQueue { model: String },
    /// The model's inference thread has stopped (the service is shutting down).
    #[error("model {model}: its inference thread has stopped")]
    InferenceStopped { model: String },
    /// The network failed on a batch.
    #[error("model {model}: inference failed: {message}")]
    Inference { model: String, message: String },
    /// A `--model` folder could not be loaded or warmed up.
    #[error("cannot serve model {name} from {}: {source}", dir.display())]
    ModelLoad { name: String, dir: PathBuf, source: pr3_net::NetError },
    /// A folder to register does not load or warm up: nothing was registered.
    #[error("cannot serve model {name}: {reason}")]
    FolderUnloadable { name: String, reason: String },
    /// The version an alias was to point at does not load: the alias did not move.
    #[error("{alias} {still}: version {version} does not load: {reason}")]
    AliasTargetUnloadable { alias: String, version: u32, still: String, reason: String },
    /// The registry or artifact store refused or failed.
    #[error(transparent)]
    Store(#[from] pr3_store::StoreError),
    /// A thread could not be started.
    #[error("cannot start the inference thread of model {model}: {source}")]
    Thread { model: String, source: std::io::Error },
    /// A blocking task died (a panic in decoding or alignment).
    #[error("{stage} failed: {message}")]
    Worker { stage: &'static str, message: String },
    /// The gRPC server failed.
    #[error(transparent)]
    Serve(#[from] pr3_grpc::ServeError),
}

impl From<PoseError> for Status {
    fn from(error: PoseError) -> Self {
        match &error {
            PoseError::InvalidField { field, reason } => status::invalid_argument(field, reason.clone()),
            PoseError::ModelNotFound { asked, served } => {
                status::not_found("model", asked, format!("served models: {served}"))
            }
            PoseError::QueueFull { .. } => status::resource_exhausted(error.to_string()),
            PoseError::DeadlineInQueue { .. } => status::deadline_exceeded(error.to_string()),
            PoseError::InferenceStopped { .. } => status::unavailable(error.to_string()),
            PoseError::FolderUnloadable { reason, .. } => {
                status::invalid_argument("folder", format!("not a servable model folder: {reason}"))
            }
            PoseError::AliasTargetUnloadable { alias, .. } => {
                status::failed_precondition("MODEL_DOES_NOT_LOAD", alias, error.to_string())
            }
            PoseError::Store(store) => status::store(store, "using the model registry"),
            PoseError::Inference { .. }
            | PoseError::ModelLoad { .. }
            | PoseError::Thread { .. }
            | PoseError::Worker { .. }
            | PoseError::Serve(_) => status::internal("estimating a pose", &error),
        }
    }
}
