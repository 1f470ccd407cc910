//! What a store can answer besides success; services map these to gRPC codes.

/// A store's error: what the caller can do about it.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The thing asked for does not exist.
    #[error("{kind} {name:?} not found")]
    NotFound { kind: &'static str, name: String },
    /// A different thing already exists under that key.
    #[error("{kind} {name:?} already exists: {detail}")]
    AlreadyExists { kind: &'static str, name: String, detail: String },
    /// The change would break something that depends on the current state.
    #[error("{0}")]
    FailedPrecondition(String),
    /// Another writer changed the thing first: read it again and retry.
    #[error("{0}")]
    Conflict(String),
    /// A value the store cannot take (a bad name, a malformed URL).
    #[error("{field}: {reason}")]
    Invalid { field: &'static str, reason: String },
    /// The same, for a field whose path is only known at run time
    /// (`viewpoints[2].speed`).
    #[error("{path}: {reason}")]
    InvalidPath { path: String, reason: String },
    /// The database cannot be reached or went away; retry later.
    #[error("database unavailable: {0}")]
    Unavailable(String),
    /// Anything else from the database or the file system.
    #[error("{context}: {source}")]
    Internal { context: String, source: Box<dyn std::error::Error + Send + Sync> },
}

impl StoreError {
    /// Wraps a sqlx error, telling a lost database (retryable) from the rest.
    pub(crate) fn from_sqlx(context: &str, error: sqlx::Error) -> Self {
        match error {
            sqlx::Error::Io(_) | sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed | sqlx::Error::Tls(_) => {
                Self::Unavailable(format!("{context}: {error}"))
            }
            other => Self::Internal { context: context.into(), source: Box::new(other) },
        }
    }

    /// Whether a sqlx error is a unique-constraint violation (SQLSTATE 23505 on
    /// Postgres, SQLITE_CONSTRAINT_UNIQUE / PRIMARYKEY on SQLite).
    pub(crate) fn is_unique_violation(error: &sqlx::Error) -> bool {
        matches!(error, sqlx::Error::Database(e) if e.kind() == sqlx::error::ErrorKind::UniqueViolation)
    }
}
