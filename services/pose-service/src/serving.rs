//! What the server serves, kept in step with the model registry (as Triton keeps
//! its model repository): a `--model` folder is checked, stored and registered at
//! start-up; the newest version of every registered name and every version an
//! alias points at are loaded and warmed up; other registered versions load on
//! their first request. A version is always loaded before anything points at it,
//! so a moved alias switches without a restart and without failing a request, and
//! a version that does not load leaves the old one serving.

use crate::batcher::BatchConfig;
use crate::error::PoseError;
use crate::models::{load_folder, ModelRef, ModelSelector, ModelTable, ServedModel};
use pr3_store::artifacts::ArtifactStore;
use pr3_store::{Alias, Database, Lineage, ModelRegistry, ModelVersion, NewModelVersion, Registered, StoreError};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Arc;

/// The served models and the registry behind them.
pub struct Models {
    pub table: ModelTable,
    registry: Database,
    artifacts: Arc<dyn ArtifactStore>,
    batching: BatchConfig,
    // One load at a time: each costs memory and a core for a second or more.
    loading: tokio::sync::Mutex<()>,
}

impl Models {
    pub fn new(registry: Database, artifacts: Arc<dyn ArtifactStore>, batching: BatchConfig) -> Self {
        Self { table: ModelTable::default(), registry, artifacts, batching, loading: tokio::sync::Mutex::new(()) }
    }

    /// The registry database.
    pub fn registry(&self) -> &Database {
        &self.registry
    }

    /// The served model a request's `model` names, loading a registered version
    /// on its first request.
    pub async fn resolve(&self, asked: &str) -> Result<Arc<ServedModel>, PoseError> {
        let selector = ModelSelector::parse(asked)?;
        let name = selector.name().to_owned();
        let not_found = || PoseError::ModelNotFound { asked: asked.into(), served: self.table.describe() };
        let version = match self.table.version_for(&selector) {
            Some(version) => version,
            None => {
                let found = match &selector {
                    ModelSelector::Alias(_, alias) => self.registry.get_alias(&name, alias).await.map(|a| a.version),
                    _ => self.registry.list(Some(&name)).await.and_then(|versions| {
                        versions
                            .last()
                            .map(|v| v.version)
                            .ok_or(StoreError::NotFound { kind: "model", name: name.clone() })
                    }),
                };
                match found {
                    Ok(version) => version,
                    Err(StoreError::NotFound { .. }) => return Err(not_found()),
                    Err(other) => return Err(other.into()),
                }
            }
        };
        if let Some(model) = self.table.get(&name, version) {
            return Ok(model);
        }
        let registered = match self.registry.get(&name, version).await {
            Ok(registered) => registered,
            Err(StoreError::NotFound { .. }) => return Err(not_found()),
            Err(other) => return Err(other.into()),
        };
        tracing::info!(model = %asked, version, "loading a registered version on its first request");
        self.ensure_loaded(&registered).await
    }

    /// Loads a registered version from the artifact store, unless it is loaded.
    async fn ensure_loaded(&self, version: &ModelVersion) -> Result<Arc<ServedModel>, PoseError> {
        let _one_at_a_time = self.loading.lock().await;
        if let Some(model) = self.table.get(&version.name, version.version) {
            return Ok(model);
        }
        let artifacts = Arc::clone(&self.artifacts);
        let sha256 = version.artifact_sha256.clone();
        let dir = tokio::task::spawn_blocking(move || artifacts.model_folder(&sha256))
            .await
            .map_err(|e| PoseError::Worker { stage: "finding a model artifact", message: e.to_string() })??;
        let reference = reference_of(version);
        let served = load_folder(reference, &dir, &self.batching).await?;
        Ok(self.table.insert(served))
    }

    /// `--model NAME=DIR`: registers the folder (see [`Self::register_folder`]) and
    /// makes a bare `NAME` mean that version on this server.
    pub async fn serve_folder(&self, name: &str, dir: &Path) -> Result<Registered, PoseError> {
        let registered = self.register_folder(name, dir).await?;
        self.table.pin(name, registered.version.version);
        Ok(registered)
    }

    /// Checks that the model folder `dir` loads and warms up, stores it in the
    /// artifact store, registers it under `name` (the same weights again: the
    /// version they have) and serves it. A folder that does not load is refused
    /// and nothing is stored or registered.
    pub async fn register_folder(&self, name: &str, dir: &Path) -> Result<Registered, PoseError> {
        pr3_store::registry::validate_name("name", name)?;
        let _one_at_a_time = self.loading.lock().await;
        let provisional = ModelRef { name: name.into(), version: 0, id: String::new() };
        let mut served = load_folder(provisional, dir, &self.batching).await.map_err(|error| match error {
            PoseError::ModelLoad { source, .. } => {
                PoseError::FolderUnloadable { name: name.into(), reason: source.to_string() }
            }
            other => other,
        })?;
        let (artifacts, folder) = (Arc::clone(&self.artifacts), dir.to_owned());
        let (sha256, lineage) = tokio::task::spawn_blocking(move || {
            let sha256 = artifacts.put_model_folder(&folder)?;
            let source = folder.display().to_string();
            Ok::<_, StoreError>((sha256, Lineage::of_model_folder(&folder, &source, env!("CARGO_PKG_VERSION"))?))
        })
        .await
        .map_err(|e| PoseError::Worker { stage: "storing a model artifact", message: e.to_string() })??;
        let registered =
            self.registry.register(NewModelVersion { name: name.into(), artifact_sha256: sha256, lineage }).await?;
        if !self.table.contains(name, registered.version.version) {
            served.reference = reference_of(&registered.version);
            served.source = dir.display().to_string();
            self.table.insert(served);
        }
        tracing::info!(
            model = %reference_of(&registered.version),
            created = registered.created,
            folder = %dir.display(),
            "model registered and served"
        );
        Ok(registered)
    }

    /// Points `name@alias` at `version` once that version is loaded and warm.
    pub async fn set_alias(&self, name: &str, alias: &str, version: u32) -> Result<Alias, PoseError> {
        pr3_store::registry::validate_alias(alias)?;
        let target = self.registry.get(name, version).await?;
        self.ensure_loaded(&target).await.map_err(|error| {
            let previous = self.table.version_for(&ModelSelector::Alias(name.into(), alias.into()));
            PoseError::AliasTargetUnloadable {
                alias: format!("{name}@{alias}"),
                version,
                still: previous.map_or_else(|| "is not set".into(), |v| format!("still points at version {v}")),
                reason: error.to_string(),
            }
        })?;
        let set = self.registry.set_alias(name, alias, version).await?;
        self.table.set_alias(name, alias, version);
        Ok(set)
    }

    /// Removes an alias.
    pub async fn delete_alias(&self, name: &str, alias: &str) -> Result<(), PoseError> {
        self.registry.delete_alias(name, alias).await?;
        self.table.remove_alias(name, alias);
        Ok(())
    }

    /// Removes a version from the registry and stops serving it (requests in
    /// progress finish).
    pub async fn delete(&self, name: &str, version: u32) -> Result<(), PoseError> {
        self.registry.delete(name, version).await?;
        self.table.remove(name, version);
        Ok(())
    }

    /// Brings the served set in step with the registry: loads the newest version of
    /// every name and every alias target (a version that fails is logged and the
    /// old one keeps serving), takes the registry's aliases where their targets are
    /// loaded, and stops serving versions deleted elsewhere.
    pub async fn sync(&self) -> Result<(), PoseError> {
        let versions = self.registry.list(None).await?;
        let aliases = self.registry.list_aliases(None).await?;
        let mut newest: BTreeMap<&str, &ModelVersion> = BTreeMap::new();
        for version in &versions {
            newest.insert(&version.name, version);
        }
        let mut wanted: BTreeSet<(&str, u32)> = newest.values().map(|v| (v.name.as_str(), v.version)).collect();
        wanted.extend(aliases.iter().map(|a| (a.name.as_str(), a.version)));
        for version in versions.iter().filter(|v| wanted.contains(&(v.name.as_str(), v.version))) {
            if let Err(error) = self.ensure_loaded(version).await {
                tracing::warn!(model = %reference_of(version), %error, "a registered version failed to load; not served");
            }
        }
        let mut table = Vec::new();
        for alias in &aliases {
            let selector = ModelSelector::Alias(alias.name.clone(), alias.alias.clone());
            let version = if self.table.contains(&alias.name, alias.version) {
                Some(alias.version)
            } else {
                self.table.version_for(&selector)
            };
            if let Some(version) = version {
                table.push(((alias.name.clone(), alias.alias.clone()), version));
            }
        }
        self.table.set_aliases(table);
        let registered: BTreeSet<(&str, u32)> = versions.iter().map(|v| (v.name.as_str(), v.version)).collect();
        for served in self.table.list() {
            if !registered.contains(&(served.reference.name.as_str(), served.reference.version)) {
                tracing::info!(model = %served.reference, "deleted from the registry; no longer served");
                self.table.remove(&served.reference.name, served.reference.version);
            }
        }
        Ok(())
    }
}

fn reference_of(version: &ModelVersion) -> ModelRef {
    ModelRef { name: version.name.clone(), version: version.version, id: format!("sha256:{}", version.artifact_sha256) }
}
