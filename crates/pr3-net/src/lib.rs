//! PR3Net, the 3-DoF pose regression network of the paper (section III-A), with
//! every part switchable for ablation, its losses (eq. 2-5, 7), checkpoints and
//! inference.

pub mod checkpoint;
pub mod config;
pub mod decode;
pub mod error;
pub mod heading;
pub mod infer;
pub mod loss;
pub mod model;
pub mod preprocess;

pub use checkpoint::{load_checkpoint, save_checkpoint, Checkpoint};
pub use config::{NetConfig, PoseHead};
pub use error::NetError;
pub use heading::{Heading, HeadingConfig, HeadingNet};
pub use infer::{Aligner, Estimate, Estimator, Model, Network};
pub use model::{NetOutput, Pr3Net};
