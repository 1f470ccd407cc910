//! The PR3 cell's persistent stores, one trait each, on Postgres or SQLite.
//!
//! - [`ModelRegistry`]: trained model versions with their lineage, and aliases
//!   (`production`) that move between versions;
//! - [`DatasetStore`]: training data sets and their immutable revisions;
//! - [`JobStore`]: training jobs, which outlive the process that runs them;
//! - [`RecipeStore`]: the teach store's recipes and their immutable revisions;
//! - [`RunStore`]: the motion orchestrator's inspection runs, its audit records;
//! - [`ArtifactStore`]: model folders and images by content hash ([`LocalArtifacts`]: a folder;
//!   an S3-compatible store can implement the same trait).
//!
//! [`Database::connect`] takes `sqlite:PATH` (the embedded default; the file is
//! created) or `postgres://...`, and applies that backend's migrations
//! (`migrations/postgres`, `migrations/sqlite`, embedded at build time) before it
//! returns: idempotent, so every service can do it at start-up.

pub mod artifacts;
mod database;
pub mod datasets;
pub mod error;
pub mod jobs;
pub mod recipes;
pub mod registry;
pub mod runs;
mod sql_datasets;
mod sql_jobs;
mod sql_recipes;
mod sql_registry;
mod sql_runs;
pub mod state;
#[cfg(feature = "testing")]
pub mod testing;

pub use artifacts::{ArtifactStore, LocalArtifacts};
pub use database::{Backend, Database};
pub use datasets::{DatasetContents, DatasetRevision, DatasetStore, NewRevision};
pub use error::StoreError;
pub use jobs::{JobRecord, JobState, JobStore, JobUpdate, NewJob, Submitted};
pub use recipes::{Recipe, RecipeRevision, RecipeStore};
pub use registry::{Alias, Lineage, ModelRegistry, ModelVersion, NewModelVersion, Registered};
pub use runs::{NewRun, RunRecord, RunState, RunStore};
