//! Inspection runs: the motion orchestrator's audit records. A run is written when
//! it starts (RUNNING), as it goes, and when it ends; it is never deleted. A run
//! that was RUNNING when its orchestrator died is found at that orchestrator's next
//! start and marked INTERRUPTED: it is never resumed, because the cell may have
//! changed in between.

use crate::StoreError;

/// Where a run is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RunState {
    Running,
    Succeeded,
    /// Refused before any viewpoint motion (doubtful pose, outside the window, a
    /// viewpoint check failed).
    Refused,
    /// A fault ended it; the arm was stopped.
    Failed,
    /// An operator stopped it.
    Stopped,
    /// Its orchestrator restarted while it ran.
    Interrupted,
}

impl RunState {
    pub const ALL: [Self; 6] =
        [Self::Running, Self::Succeeded, Self::Refused, Self::Failed, Self::Stopped, Self::Interrupted];

    /// The name stored in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Running => "RUNNING",
            Self::Succeeded => "SUCCEEDED",
            Self::Refused => "REFUSED",
            Self::Failed => "FAILED",
            Self::Stopped => "STOPPED",
            Self::Interrupted => "INTERRUPTED",
        }
    }

    pub(crate) fn parse(text: &str) -> Result<Self, StoreError> {
        Self::ALL.into_iter().find(|s| s.as_str() == text).ok_or_else(|| StoreError::Internal {
            context: "reading an inspection run".into(),
            source: format!("unknown run state {text:?} in the database").into(),
        })
    }
}

/// A run to record as started.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NewRun {
    /// The orchestrator's cell name.
    pub cell: String,
    pub recipe: String,
    pub revision: u32,
    /// The model that measures the pose (filled in when known).
    pub model_id: String,
    /// The run's record so far, as JSON (the orchestrator's own document).
    pub record_json: String,
}

/// A run as stored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunRecord {
    /// "run-" and 16 hex digits.
    pub id: String,
    pub cell: String,
    pub recipe: String,
    pub revision: u32,
    pub model_id: String,
    pub state: RunState,
    /// Why it ended as it did ("" while running and when it succeeded).
    pub error: String,
    pub record_json: String,
    /// Milliseconds since the Unix epoch.
    pub started_at_ms: i64,
    pub finished_at_ms: Option<i64>,
}

/// The audit records' operations, on any backend.
#[async_trait::async_trait]
pub trait RunStore: Send + Sync {
    /// Records a new run, RUNNING.
    async fn start_run(&self, new: NewRun) -> Result<RunRecord, StoreError>;
    /// Replaces a running run's record (and model id); refused once it has ended,
    /// so an ended run's record is final.
    async fn save_run(&self, id: &str, model_id: &str, record_json: &str) -> Result<(), StoreError>;
    /// Ends a running run as `state` with `error` and its final record; refused
    /// (FailedPrecondition) when it is not running.
    async fn finish_run(
        &self,
        id: &str,
        state: RunState,
        error: &str,
        record_json: &str,
    ) -> Result<RunRecord, StoreError>;
    async fn run(&self, id: &str) -> Result<RunRecord, StoreError>;
    /// Runs, newest first: of one recipe or all, at most `limit`.
    async fn list_runs(&self, recipe: Option<&str>, limit: u32) -> Result<Vec<RunRecord>, StoreError>;
    /// Marks `cell`'s RUNNING runs INTERRUPTED with `reason`; returns their ids.
    async fn interrupt_runs(&self, cell: &str, reason: &str) -> Result<Vec<String>, StoreError>;
}
