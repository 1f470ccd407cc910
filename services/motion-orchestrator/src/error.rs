//! The orchestrator's errors, and their one mapping to gRPC statuses.

use crate::clients::ServiceError;
use crate::robot::RobotError;
use pr3_grpc::status;
use tonic::{Code, Status};

/// What can go wrong. Each variant says what the caller can do.
#[derive(Debug, thiserror::Error)]
pub enum OrchestratorError {
    /// A request field is missing or wrong.
    #[error("{field}: {reason}")]
    InvalidField { field: String, reason: String },
    /// Another run, teach step or calibration holds the arm.
    #[error("the cell is busy: {0} is in progress")]
    Busy(String),
    /// Nothing may move on what was measured (a doubtful reference pose, a bad
    /// calibration fit, a recipe not ready); nothing moved.
    #[error("{0}")]
    NotSafeToMove(String),
    /// No such teach session.
    #[error("teach session {0:?} does not exist (it was committed, cancelled, or the orchestrator restarted)")]
    NoSession(String),
    /// The teach session is done with another recipe's state, or has nothing to commit.
    #[error("{0}")]
    Session(String),
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// The camera, the pose service or the teach store failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
    #[error(transparent)]
    Store(#[from] pr3_store::StoreError),
    /// A blocking task died.
    #[error("{stage} failed: {message}")]
    Worker { stage: &'static str, message: String },
    #[error(transparent)]
    Serve(#[from] pr3_grpc::ServeError),
}

impl OrchestratorError {
    pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidField { field: field.into(), reason: reason.into() }
    }
}

impl From<OrchestratorError> for Status {
    fn from(error: OrchestratorError) -> Self {
        let message = error.to_string();
        match &error {
            OrchestratorError::InvalidField { field, reason } => status::invalid_argument(field, reason.clone()),
            OrchestratorError::Busy(what) => status::failed_precondition("CELL_BUSY", what, message),
            OrchestratorError::NotSafeToMove(_) => status::failed_precondition("NOT_SAFE_TO_MOVE", "", message),
            OrchestratorError::NoSession(id) => status::not_found("teach session", id, "not open"),
            OrchestratorError::Session(_) => status::failed_precondition("TEACH_SESSION", "", message),
            OrchestratorError::Robot(robot) => match robot {
                RobotError::Latched(_) => status::failed_precondition("FAULT_LATCHED", "robot", message),
                RobotError::Refused(_) => status::failed_precondition("MOTION_REFUSED", "robot", message),
                RobotError::Fault(_) => status::failed_precondition("ROBOT_FAULT", "robot", message),
                RobotError::NotNormal(_) => status::failed_precondition("CONTROLLER_NOT_NORMAL", "robot", message),
                RobotError::Stopped => status::aborted(message),
                RobotError::Unavailable { .. } => status::unavailable(message),
            },
            // What the caller can act on keeps its code; a service that is down or
            // failed inside is this call's dependency being unavailable.
            OrchestratorError::Service(ServiceError { status: inner, .. }) => match inner.code() {
                Code::NotFound
                | Code::InvalidArgument
                | Code::FailedPrecondition
                | Code::Aborted
                | Code::AlreadyExists
                | Code::DeadlineExceeded => Status::new(inner.code(), message),
                _ => status::unavailable(message),
            },
            OrchestratorError::Store(store) => status::store(store, "using the run database"),
            OrchestratorError::Worker { .. } | OrchestratorError::Serve(_) => {
                status::internal("running the cell", &error)
            }
        }
    }
}
