//! Training jobs: queued, run by a worker, ended. They live in the database so that
//! they outlive the process: a job that was running when its process died is found
//! RUNNING at the next start and marked INTERRUPTED.

use crate::StoreError;

/// Where a job is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum JobState {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
    Interrupted,
}

impl JobState {
    pub const ALL: [Self; 6] =
        [Self::Queued, Self::Running, Self::Succeeded, Self::Failed, Self::Cancelled, Self::Interrupted];

    /// The name stored in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "QUEUED",
            Self::Running => "RUNNING",
            Self::Succeeded => "SUCCEEDED",
            Self::Failed => "FAILED",
            Self::Cancelled => "CANCELLED",
            Self::Interrupted => "INTERRUPTED",
        }
    }

    fn parse(text: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == text)
    }

    /// Whether the job has ended for good (INTERRUPTED has not: it can resume).
    pub fn is_final(self) -> bool {
        matches!(self, Self::Succeeded | Self::Failed | Self::Cancelled)
    }
}

/// A job to queue.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NewJob {
    pub idempotency_key: Option<String>,
    /// The request as canonical JSON: a retry under the same key must match it.
    pub request_json: String,
    pub dataset: String,
    pub revision: u32,
    pub model_name: String,
}

/// A job as stored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JobRecord {
    /// "job-" and 16 hex digits.
    pub id: String,
    pub idempotency_key: Option<String>,
    pub request_json: String,
    pub dataset: String,
    pub revision: u32,
    pub model_name: String,
    pub state: JobState,
    /// The last progress the worker saved, as JSON ("{}" before it started).
    pub progress_json: String,
    /// The validation metrics, as JSON ("{}" until measured).
    pub validation_json: String,
    /// Why it failed or was interrupted ("" otherwise).
    pub error: String,
    /// "NAME@VERSION" once it registered its model ("" before).
    pub model: String,
    /// How often a worker started it.
    pub attempts: u32,
    /// Milliseconds since the Unix epoch.
    pub created_at_ms: i64,
    pub started_at_ms: Option<i64>,
    pub finished_at_ms: Option<i64>,
}

/// What a state change writes besides the state (None: left as it is).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct JobUpdate {
    pub error: Option<String>,
    pub model: Option<String>,
    pub progress_json: Option<String>,
    pub validation_json: Option<String>,
}

/// The outcome of [`JobStore::submit`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Submitted {
    pub job: JobRecord,
    /// False when the idempotency key had made this job already.
    pub created: bool,
}

/// The job table's operations, on any backend.
#[async_trait::async_trait]
pub trait JobStore: Send + Sync {
    /// Queues `new`, or returns the job its idempotency key already made. The same
    /// key with a different request is refused ([`StoreError::AlreadyExists`]).
    async fn submit(&self, new: NewJob) -> Result<Submitted, StoreError>;
    async fn job(&self, id: &str) -> Result<JobRecord, StoreError>;
    /// Newest first; only `dataset`'s when given.
    async fn list_jobs(&self, dataset: Option<&str>) -> Result<Vec<JobRecord>, StoreError>;
    /// The oldest QUEUED job, now RUNNING with one more attempt; `None` when none
    /// waits.
    async fn claim_next(&self) -> Result<Option<JobRecord>, StoreError>;
    /// Moves job `id` from one of `from` to `to`, writing `update`; a final `to`
    /// stamps the finish time. Refused with [`StoreError::FailedPrecondition`] when
    /// the job is in another state (someone else moved it first).
    async fn transition(
        &self,
        id: &str,
        from: &[JobState],
        to: JobState,
        update: JobUpdate,
    ) -> Result<JobRecord, StoreError>;
    /// Saves a running job's progress (a no-op for a job no longer RUNNING).
    async fn save_progress(&self, id: &str, progress_json: &str) -> Result<(), StoreError>;
    /// Marks every RUNNING job INTERRUPTED with `reason`: what a starting service
    /// does, the process that ran them being gone. Returns their ids.
    async fn interrupt_running(&self, reason: &str) -> Result<Vec<String>, StoreError>;
}

pub(crate) fn parse_state(text: &str) -> Result<JobState, StoreError> {
    JobState::parse(text).ok_or_else(|| StoreError::Internal {
        context: "reading a training job".into(),
        source: format!("unknown job state {text:?} in the database").into(),
    })
}
