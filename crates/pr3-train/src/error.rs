//! Training errors.

/// Why training or evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Dataset(#[from] pr3_synth::DatasetError),
    #[error(transparent)]
    Net(#[from] pr3_net::NetError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error("{0}")]
    Invalid(String),
    /// The caller cancelled the training ([`crate::progress::CancelToken`]).
    #[error("training cancelled")]
    Cancelled,
    #[error("{}: {source}", path.display())]
    Io { path: std::path::PathBuf, source: std::io::Error },
}
