//! The training service's errors, and their one mapping to gRPC statuses.

use pr3_grpc::status;
use tonic::Status;

/// What can go wrong. Each variant says what the caller can do.
#[derive(Debug, thiserror::Error)]
pub enum TrainingError {
    /// A request field is missing or wrong: the caller must change the request.
    #[error("{field}: {reason}")]
    InvalidField { field: &'static str, reason: String },
    /// The data set revision cannot be trained on yet.
    #[error("{dataset}@{revision} cannot be trained on yet: it lacks {}", missing.join("; "))]
    Incomplete { dataset: String, revision: u32, missing: Vec<String> },
    /// A file the caller sent already exists in the data set.
    #[error("{0}")]
    AlreadyExists(String),
    /// Training failed (the job's error says why).
    #[error("training failed: {0}")]
    Training(String),
    /// The job was cancelled while it trained.
    #[error("cancelled")]
    Cancelled,
    /// The store refused or failed.
    #[error(transparent)]
    Store(#[from] pr3_store::StoreError),
    /// A file of the artifact folder could not be read or written.
    #[error("{context}: {source}")]
    Io { context: String, source: std::io::Error },
    /// A blocking task died.
    #[error("{stage} failed: {message}")]
    Worker { stage: &'static str, message: String },
    /// The gRPC server failed.
    #[error(transparent)]
    Serve(#[from] pr3_grpc::ServeError),
}

impl TrainingError {
    pub(crate) fn invalid(field: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidField { field, reason: reason.into() }
    }

    pub(crate) fn io(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> Self {
        let context = context.into();
        move |source| Self::Io { context, source }
    }
}

impl From<TrainingError> for Status {
    fn from(error: TrainingError) -> Self {
        match &error {
            TrainingError::InvalidField { field, reason } => status::invalid_argument(field, reason.clone()),
            TrainingError::Incomplete { dataset, revision, .. } => {
                status::failed_precondition("DATASET_INCOMPLETE", &format!("{dataset}@{revision}"), error.to_string())
            }
            TrainingError::AlreadyExists(message) => Status::already_exists(message.clone()),
            TrainingError::Training(message) => status::failed_precondition("TRAINING_FAILED", "", message.clone()),
            TrainingError::Cancelled => Status::cancelled(error.to_string()),
            TrainingError::Store(store) => status::store(store, "using the training database"),
            TrainingError::Io { .. } | TrainingError::Worker { .. } | TrainingError::Serve(_) => {
                status::internal("handling a training request", &error)
            }
        }
    }
}
