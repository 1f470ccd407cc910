//! The models this server answers for: loaded from folders, each version with its
//! own inference thread, looked up by `NAME` (newest version) or `NAME@VERSION`.

use crate::batcher::{BatchConfig, Batcher};
use crate::error::PoseError;
use pr3_net::{Aligner, Model, NetConfig};
use std::collections::BTreeMap;
use std::fmt;
use std::sync::{Arc, RwLock};

/// Which model: name, version (from 1 per name) and content id.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelRef {
    pub name: String,
    pub version: u32,
    /// `sha256:` and the hex SHA-256 of the weights file.
    pub id: String,
}

impl fmt::Display for ModelRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}", self.name, self.version)
    }
}

/// A model ready to answer: its network behind an inference thread, its aligner
/// shared by the workers.
pub struct ServedModel {
    pub reference: ModelRef,
    /// The object type (data set name) it was trained for.
    pub object: String,
    /// The image size (width, height) it takes: its training images'.
    pub native_size: (u32, u32),
    /// Where it was loaded from.
    pub source: String,
    pub net_config: NetConfig,
    pub batcher: Batcher,
    pub aligner: Option<Arc<Aligner>>,
    /// For a model that does not align but has a heading stage: the size the
    /// image is resized to for the stage's windows (the network's pose is then
    /// the answer, and the stage gives its angle, as `pr3 predict --no-align`).
    pub heading_source: Option<(u32, u32)>,
}

impl ServedModel {
    /// The object's rotational symmetry order (1: none).
    pub fn symmetry_order(&self) -> u32 {
        self.net_config.symmetry_order
    }
}

/// Every served model, by name and version, and what the bare name and the
/// aliases point at.
#[derive(Default)]
pub struct ModelTable {
    models: RwLock<BTreeMap<String, BTreeMap<u32, Arc<ServedModel>>>>,
    /// `NAME@ALIAS` → version, as the registry said at the last sync.
    aliases: RwLock<BTreeMap<(String, String), u32>>,
    /// The version a bare `NAME` means on this server (`--model NAME=DIR`);
    /// without a pin, the newest served version.
    pins: RwLock<BTreeMap<String, u32>>,
}

/// What a request's `model` names.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ModelSelector {
    /// `NAME`: the pinned or newest version.
    Newest(String),
    /// `NAME@VERSION`.
    Version(String, u32),
    /// `NAME@ALIAS`.
    Alias(String, String),
}

impl ModelSelector {
    /// Parses `NAME`, `NAME@VERSION` or `NAME@ALIAS`.
    pub fn parse(asked: &str) -> Result<Self, PoseError> {
        let invalid = |reason: String| PoseError::InvalidField { field: "model", reason };
        // The store's rule, in its words without its field name (ours is `model`).
        let rule = |error: pr3_store::StoreError| match error {
            pr3_store::StoreError::Invalid { reason, .. } => reason,
            other => other.to_string(),
        };
        let (name, suffix) = match asked.split_once('@') {
            None => (asked, None),
            Some((name, suffix)) => (name, Some(suffix)),
        };
        pr3_store::registry::validate_name("model", name)
            .map_err(|e| invalid(format!("{asked:?}: the name {}", rule(e))))?;
        Ok(match suffix {
            None => Self::Newest(name.into()),
            Some(s) if !s.is_empty() && s.chars().all(|c| c.is_ascii_digit()) => match s.parse() {
                Ok(version) => Self::Version(name.into(), version),
                Err(_) => return Err(invalid(format!("{asked:?}: version {s} is out of range"))),
            },
            Some(alias) => {
                pr3_store::registry::validate_alias(alias)
                    .map_err(|e| invalid(format!("{asked:?}: the alias {}", rule(e))))?;
                Self::Alias(name.into(), alias.into())
            }
        })
    }

    /// The model name.
    pub fn name(&self) -> &str {
        match self {
            Self::Newest(name) | Self::Version(name, _) | Self::Alias(name, _) => name,
        }
    }
}

fn read<T>(lock: &RwLock<T>) -> std::sync::RwLockReadGuard<'_, T> {
    lock.read().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn write<T>(lock: &RwLock<T>) -> std::sync::RwLockWriteGuard<'_, T> {
    lock.write().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl ModelTable {
    /// Adds a model (replacing nothing: a version already served stays).
    pub fn insert(&self, model: ServedModel) -> Arc<ServedModel> {
        let mut models = write(&self.models);
        let versions = models.entry(model.reference.name.clone()).or_default();
        Arc::clone(versions.entry(model.reference.version).or_insert_with(|| Arc::new(model)))
    }

    /// Stops serving a version (requests holding it finish).
    pub fn remove(&self, name: &str, version: u32) {
        let mut models = write(&self.models);
        if let Some(versions) = models.get_mut(name) {
            versions.remove(&version);
            if versions.is_empty() {
                models.remove(name);
            }
        }
    }

    /// Whether `name@version` is loaded.
    pub fn contains(&self, name: &str, version: u32) -> bool {
        read(&self.models).get(name).is_some_and(|v| v.contains_key(&version))
    }

    /// Makes a bare `name` mean `version` on this server.
    pub fn pin(&self, name: &str, version: u32) {
        write(&self.pins).insert(name.into(), version);
    }

    /// Replaces the alias map with the registry's.
    pub fn set_aliases(&self, aliases: impl IntoIterator<Item = ((String, String), u32)>) {
        *write(&self.aliases) = aliases.into_iter().collect();
    }

    /// Points one alias at `version`.
    pub fn set_alias(&self, name: &str, alias: &str, version: u32) {
        write(&self.aliases).insert((name.into(), alias.into()), version);
    }

    /// Forgets one alias.
    pub fn remove_alias(&self, name: &str, alias: &str) {
        write(&self.aliases).remove(&(name.to_owned(), alias.to_owned()));
    }

    /// The version `selector` means now, if this server knows one.
    pub fn version_for(&self, selector: &ModelSelector) -> Option<u32> {
        match selector {
            ModelSelector::Version(_, version) => Some(*version),
            ModelSelector::Alias(name, alias) => read(&self.aliases).get(&(name.clone(), alias.clone())).copied(),
            ModelSelector::Newest(name) => read(&self.pins)
                .get(name)
                .copied()
                .or_else(|| read(&self.models).get(name).and_then(|v| v.keys().next_back().copied())),
        }
    }

    /// The served model `name@version`.
    pub fn get(&self, name: &str, version: u32) -> Option<Arc<ServedModel>> {
        read(&self.models).get(name).and_then(|v| v.get(&version)).cloned()
    }

    /// Every served model, by name then version.
    pub fn list(&self) -> Vec<Arc<ServedModel>> {
        read(&self.models).values().flat_map(|versions| versions.values().cloned()).collect()
    }

    /// What is served, in words, for a NOT_FOUND's message.
    pub fn describe(&self) -> String {
        describe(&read(&self.models))
    }
}

fn describe(models: &BTreeMap<String, BTreeMap<u32, Arc<ServedModel>>>) -> String {
    if models.is_empty() {
        return "none".into();
    }
    let names: Vec<String> = models
        .iter()
        .map(|(name, versions)| {
            let versions: Vec<String> = versions.keys().map(u32::to_string).collect();
            format!("{name}@{}", versions.join(","))
        })
        .collect();
    names.join(", ")
}

/// Loads the model folder `dir` as `reference`, warms its network up and starts
/// its inference thread; off the async threads. Nothing is served when any step
/// fails.
pub async fn load_folder(
    reference: ModelRef,
    dir: &std::path::Path,
    batching: &BatchConfig,
) -> Result<ServedModel, PoseError> {
    let dir = dir.to_owned();
    let batching = *batching;
    tokio::task::spawn_blocking(move || {
        let load_error = |source| PoseError::ModelLoad { name: reference.to_string(), dir: dir.clone(), source };
        let model = Model::load(&dir, tch::Device::Cpu).map_err(load_error)?;
        model.network.warm_up().map_err(load_error)?;
        let Model { checkpoint, network, aligner } = model;
        let heading_source = match (&aligner, network.heading()) {
            (None, Some(h)) => Some((h.source_width, h.source_height)),
            _ => None,
        };
        let batcher = Batcher::start(reference.to_string(), network, batching)?;
        Ok(ServedModel {
            reference,
            object: checkpoint.dataset.clone(),
            native_size: checkpoint.native_size,
            source: dir.display().to_string(),
            net_config: checkpoint.net,
            batcher,
            aligner: aligner.map(Arc::new),
            heading_source,
        })
    })
    .await
    .map_err(|e| PoseError::Worker { stage: "loading a model", message: e.to_string() })?
}
