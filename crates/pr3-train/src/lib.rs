//! PR3Net training (paper sections III-B/C): presets, supervised training on
//! one-to-many synthesis, semi-supervised fine-tuning on unlabeled images, and
//! evaluation on a labeled test split. Takes a [`TrainConfig`], not CLI arguments,
//! so the CLI and the training service share it.

pub mod batch;
pub mod calibrate;
pub mod config;
pub mod error;
pub mod evaluate;
pub mod finetune;
pub mod heading;
pub mod progress;
pub mod resume;
pub mod schedule;
pub mod shift;
pub mod trainer;

pub use config::{Ablation, Preset, TrainConfig};
pub use error::TrainError;
pub use evaluate::{evaluate_split, evaluate_test_split, EvalReport};
pub use heading::HeadingTrainConfig;
pub use progress::{silent, CancelToken, Hooks, Progress, Stage, TrainEvent};
pub use trainer::{train, train_resumable, train_with_snapshots, SnapshotReport, Snapshots, TrainReport};
