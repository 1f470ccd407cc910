//! The model registry: every trained model version with where it came from, and
//! aliases that say which version a line runs.

use crate::artifacts::{CONFIG_FILE, METRICS_FILE};
use crate::StoreError;
use std::path::Path;

/// Where a model version came from: enough to tell two versions apart and to
/// train the same one again.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Lineage {
    /// The object type (data set name) it was trained for.
    pub object: String,
    /// The data set revision it was trained on ("" when trained outside the
    /// training service, from a folder).
    pub dataset_revision: String,
    /// The model's `config.json` as written by training.
    pub config_json: String,
    /// The model's `metrics.json` ("{}" when absent).
    pub metrics_json: String,
    /// The version of the code that trained it.
    pub code_version: String,
    /// Where it was registered from: a training job id or a folder path.
    pub source: String,
}

impl Lineage {
    /// What a model folder written by `pr3 train` says about where it came from
    /// (its `config.json` and `metrics.json`); `source` is the job id or the folder,
    /// `code_version` the registering program's version.
    pub fn of_model_folder(folder: &Path, source: &str, code_version: &str) -> Result<Self, StoreError> {
        let read = |file: &str| -> Result<Option<String>, StoreError> {
            let path = folder.join(file);
            match std::fs::read_to_string(&path) {
                Ok(text) => Ok(Some(text)),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
                Err(e) => Err(StoreError::Internal { context: path.display().to_string(), source: Box::new(e) }),
            }
        };
        let config_json = read(CONFIG_FILE)?.unwrap_or_default();
        let object = serde_json::from_str::<serde_json::Value>(&config_json)
            .ok()
            .and_then(|config| config["dataset"].as_str().map(str::to_owned))
            .unwrap_or_default();
        Ok(Self {
            object,
            dataset_revision: String::new(),
            config_json,
            metrics_json: read(METRICS_FILE)?.unwrap_or_else(|| "{}".into()),
            code_version: code_version.into(),
            source: source.into(),
        })
    }
}

/// A version to register.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NewModelVersion {
    pub name: String,
    /// Hex SHA-256 of the model's weights file: the artifact's content id.
    pub artifact_sha256: String,
    pub lineage: Lineage,
}

/// A registered version. Immutable: a retrained model is a new version.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelVersion {
    pub name: String,
    /// From 1 per name, never reused (not even after a delete).
    pub version: u32,
    pub artifact_sha256: String,
    pub lineage: Lineage,
    /// Milliseconds since the Unix epoch.
    pub created_at_ms: i64,
}

/// The outcome of [`ModelRegistry::register`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Registered {
    pub version: ModelVersion,
    /// False when the same artifact was already registered under the name: the
    /// existing version is returned, none is added.
    pub created: bool,
}

/// An alias: `name@alias` names `version` until it is moved.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Alias {
    pub name: String,
    pub alias: String,
    pub version: u32,
    pub updated_at_ms: i64,
}

/// The model registry's operations, on any backend.
#[async_trait::async_trait]
pub trait ModelRegistry: Send + Sync {
    /// Registers `new` as the name's next version, or returns the version that
    /// already holds the same artifact (idempotent: a retried registration adds
    /// nothing).
    async fn register(&self, new: NewModelVersion) -> Result<Registered, StoreError>;
    /// One version.
    async fn get(&self, name: &str, version: u32) -> Result<ModelVersion, StoreError>;
    /// Every version of `name` (all names when `None`), by name then version.
    async fn list(&self, name: Option<&str>) -> Result<Vec<ModelVersion>, StoreError>;
    /// Removes a version; refused while an alias points at it.
    async fn delete(&self, name: &str, version: u32) -> Result<(), StoreError>;
    /// Points `name@alias` at `version` (creating or moving the alias).
    async fn set_alias(&self, name: &str, alias: &str, version: u32) -> Result<Alias, StoreError>;
    /// Where `name@alias` points.
    async fn get_alias(&self, name: &str, alias: &str) -> Result<Alias, StoreError>;
    /// Every alias of `name` (all names when `None`).
    async fn list_aliases(&self, name: Option<&str>) -> Result<Vec<Alias>, StoreError>;
    /// Removes an alias.
    async fn delete_alias(&self, name: &str, alias: &str) -> Result<(), StoreError>;
}

/// A model or alias name: letters, digits, '_', '-' and '.', starting with a
/// letter or digit (so `name@version` and `name@alias` parse unambiguously).
pub fn validate_name(field: &'static str, name: &str) -> Result<(), StoreError> {
    let invalid = |reason: String| StoreError::Invalid { field, reason };
    let valid_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    match name.chars().next() {
        None => Err(invalid("is empty".into())),
        Some(first) if !first.is_ascii_alphanumeric() => {
            Err(invalid(format!("{name:?} must start with a letter or digit")))
        }
        _ if !name.chars().all(valid_char) => {
            Err(invalid(format!("{name:?} may hold only letters, digits, '_', '-' and '.'")))
        }
        _ if name.len() > 128 => Err(invalid(format!("{name:?} is longer than 128 characters"))),
        _ => Ok(()),
    }
}

/// An alias must not read as a version number.
pub fn validate_alias(alias: &str) -> Result<(), StoreError> {
    validate_name("alias", alias)?;
    if alias.chars().all(|c| c.is_ascii_digit()) {
        return Err(StoreError::Invalid {
            field: "alias",
            reason: format!("{alias:?} is a number: it would read as a version"),
        });
    }
    Ok(())
}
