//! The PR3 cell's persistent stores, one trait each, on Postgres or SQLite.
//!
//! - [`ModelRegistry`]: trained model versions with their lineage, and aliases
//!   (`production`) that move between versions;
//! - [`ArtifactStore`]: model folders by content hash ([`LocalArtifacts`]: a folder;
//!   an S3-compatible store can implement the same trait).
//!
//! [`Database::connect`] takes `sqlite:PATH` (the embedded default; the file is
//! created) or `postgres://...`, and applies that backend's migrations
//! (`migrations/postgres`, `migrations/sqlite`, embedded at build time) before it
//! returns: idempotent, so every service can do it at start-up.

pub mod artifacts;
mod database;
pub mod error;
pub mod registry;
mod sql_registry;

pub use artifacts::{ArtifactStore, LocalArtifacts};
pub use database::{Backend, Database};
pub use error::StoreError;
pub use registry::{Alias, Lineage, ModelRegistry, ModelVersion, NewModelVersion, Registered};
