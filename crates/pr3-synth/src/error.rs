//! Errors of data set reading: each names the file and what is wrong with it.

use std::path::PathBuf;

/// A data set file that is missing, unreadable or inconsistent.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file could not be opened or decoded.
    #[error("{}: {what}", path.display())]
    Unreadable { path: PathBuf, what: String },
    /// A file was read but its content breaks a rule of the layout.
    #[error("{}: {what}", path.display())]
    Invalid { path: PathBuf, what: String },
}

impl DatasetError {
    pub(crate) fn unreadable(path: impl Into<PathBuf>, what: impl std::fmt::Display) -> Self {
        Self::Unreadable { path: path.into(), what: what.to_string() }
    }

    pub(crate) fn invalid(path: impl Into<PathBuf>, what: impl std::fmt::Display) -> Self {
        Self::Invalid { path: path.into(), what: what.to_string() }
    }
}
