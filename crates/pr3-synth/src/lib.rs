//! Data set reading and one-to-many sample synthesis for PR3Net (paper section III-B).
//!
//! Everything here works on plain grayscale frames and `nalgebra` transforms and has
//! no tch dependency, so it builds and tests fast; the training crate turns samples
//! into tensors.

pub mod augment;
pub mod dataset;
pub mod error;
pub mod heatmap;
pub mod mask;
pub mod similarity;
pub mod stream;
pub mod synthesizer;
pub mod toy;
pub mod warp;
pub mod write;

pub use dataset::{Dataset, DatasetCamera, DatasetMeta, Split, TestItem};
pub use error::DatasetError;
pub use mask::{derive_mask, MaskError};
pub use similarity::Similarity;
pub use stream::SampleStream;
pub use synthesizer::{SynthConfig, Synthesizer, SyntheticSample};
