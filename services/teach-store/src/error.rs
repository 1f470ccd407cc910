//! The teach store's errors, and their one mapping to gRPC statuses.

use pr3_grpc::status;
use pr3_store::StoreError;
use tonic::Status;

/// What can go wrong. Each variant says what the caller can do.
#[derive(Debug, thiserror::Error)]
pub enum TeachError {
    /// A request field is missing or wrong; `field` is its path in the request
    /// (`recipe.viewpoints[2].joints`).
    #[error("{field}: {reason}")]
    InvalidField { field: String, reason: String },
    /// The recipe names an image nobody stored.
    #[error("{field}: image {sha256} is not in the store: send it with PutImage first")]
    ImageNotStored { field: String, sha256: String },
    /// The store refused or failed; a refused recipe field is named as the
    /// request's `recipe.` field.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A blocking task died.
    #[error("{stage} failed: {message}")]
    Worker { stage: &'static str, message: String },
    /// The gRPC server failed.
    #[error(transparent)]
    Serve(#[from] pr3_grpc::ServeError),
}

impl TeachError {
    pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidField { field: field.into(), reason: reason.into() }
    }

    /// A store error about the recipe in a request's `recipe` field: its field
    /// paths are relative to the recipe.
    pub(crate) fn in_recipe(error: StoreError) -> Self {
        match error {
            StoreError::InvalidPath { path, reason } => Self::invalid(format!("recipe.{path}"), reason),
            StoreError::Invalid { field, reason } if field != "name" && field != "change" => {
                Self::invalid(format!("recipe.{field}"), reason)
            }
            other => Self::Store(other),
        }
    }
}

impl From<TeachError> for Status {
    fn from(error: TeachError) -> Self {
        match &error {
            TeachError::InvalidField { field, reason } => status::invalid_argument(field, reason.clone()),
            TeachError::ImageNotStored { sha256, .. } => {
                status::failed_precondition("IMAGE_NOT_STORED", sha256, error.to_string())
            }
            TeachError::Store(store) => status::store(store, "using the recipe database"),
            TeachError::Worker { .. } | TeachError::Serve(_) => status::internal("handling a recipe request", &error),
        }
    }
}
