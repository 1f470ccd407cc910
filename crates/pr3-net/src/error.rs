//! Errors of the network crate.

use std::path::PathBuf;

/// What can go wrong building, saving, loading or running a model.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// A model folder or one of its files is missing or unreadable.
    #[error("{}: {what}", path.display())]
    Unreadable { path: PathBuf, what: String },
    /// A weights file does not fit the architecture its config describes.
    #[error("{}: {what}", path.display())]
    Mismatch { path: PathBuf, what: String },
    /// A configuration that cannot describe a network.
    #[error("invalid network configuration: {0}")]
    InvalidConfig(String),
    /// libtorch reported an error.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// The model's template (its copy of the annotated view) is missing or bad.
    /// Its message is the template file's path and what is wrong with it; as the
    /// source too, a chain printed whole would say it twice.
    #[error(transparent)]
    Template(#[from] pr3_align::AlignError),
    /// An input the network cannot take (a frame of another size, an empty map).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
}
