//! Errors of building a template.

use std::path::PathBuf;

/// What can be wrong with a template's files.
#[derive(Debug, thiserror::Error)]
pub enum AlignError {
    #[error("{}: {what}", path.display())]
    Unreadable { path: PathBuf, what: String },
    #[error("{}: {what}", path.display())]
    Invalid { path: PathBuf, what: String },
}
