//! The models this server answers for: loaded from folders, each version with its
//! own inference thread, looked up by `NAME` (newest version) or `NAME@VERSION`.

use crate::batcher::{BatchConfig, Batcher};
use crate::config::ModelArg;
use crate::error::PoseError;
use pr3_net::checkpoint::WEIGHTS_FILE;
use pr3_net::{Aligner, Model, NetConfig};
use sha2::{Digest, Sha256};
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
}

impl ServedModel {
    /// The object's rotational symmetry order (1: none).
    pub fn symmetry_order(&self) -> u32 {
        self.net_config.symmetry_order
    }
}

/// Every served model, by name and version.
#[derive(Default)]
pub struct ModelTable {
    models: RwLock<BTreeMap<String, BTreeMap<u32, Arc<ServedModel>>>>,
}

impl ModelTable {
    /// Adds a model; a second model under the same name and version is refused.
    pub fn insert(&self, model: ServedModel) -> Result<(), PoseError> {
        let mut models = self.models.write().unwrap_or_else(|poisoned| poisoned.into_inner());
        let versions = models.entry(model.reference.name.clone()).or_default();
        if versions.contains_key(&model.reference.version) {
            return Err(PoseError::DuplicateModel { reference: model.reference.to_string() });
        }
        versions.insert(model.reference.version, Arc::new(model));
        Ok(())
    }

    /// The model `asked` names: `NAME` (its newest version) or `NAME@VERSION`.
    pub fn resolve(&self, asked: &str) -> Result<Arc<ServedModel>, PoseError> {
        let models = self.models.read().unwrap_or_else(|poisoned| poisoned.into_inner());
        let (name, version) = match asked.split_once('@') {
            None => (asked, None),
            Some((name, version)) => match version.parse::<u32>() {
                Ok(v) => (name, Some(v)),
                Err(_) => {
                    return Err(PoseError::InvalidField {
                        field: "model",
                        reason: format!("{asked:?}: the version after '@' must be a whole number"),
                    })
                }
            },
        };
        let found = models.get(name).and_then(|versions| match version {
            None => versions.values().next_back(),
            Some(v) => versions.get(&v),
        });
        found.cloned().ok_or_else(|| PoseError::ModelNotFound { asked: asked.into(), served: describe(&models) })
    }

    /// Every served model, by name then version.
    pub fn list(&self) -> Vec<Arc<ServedModel>> {
        let models = self.models.read().unwrap_or_else(|poisoned| poisoned.into_inner());
        models.values().flat_map(|versions| versions.values().cloned()).collect()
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

/// Loads a `pr3 train` model folder as version 1 of its name, warms its network up
/// and starts its inference thread; off the async threads.
pub async fn load_folder(spec: &ModelArg, batching: &BatchConfig) -> Result<ServedModel, PoseError> {
    let spec = spec.clone();
    let batching = *batching;
    tokio::task::spawn_blocking(move || {
        let load_error = |source| PoseError::ModelLoad { name: spec.name.clone(), dir: spec.dir.clone(), source };
        let model = Model::load(&spec.dir, tch::Device::Cpu).map_err(load_error)?;
        model.network.warm_up().map_err(load_error)?;
        let weights = spec.dir.join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights).map_err(|source| PoseError::Io { path: weights.clone(), source })?;
        let id = format!("sha256:{:x}", Sha256::digest(&bytes));
        let reference = ModelRef { name: spec.name.clone(), version: 1, id };
        let Model { checkpoint, network, aligner } = model;
        let batcher = Batcher::start(reference.to_string(), network, batching)?;
        Ok(ServedModel {
            reference,
            object: checkpoint.dataset.clone(),
            native_size: checkpoint.native_size,
            source: spec.dir.display().to_string(),
            net_config: checkpoint.net,
            batcher,
            aligner: aligner.map(Arc::new),
        })
    })
    .await
    .map_err(|e| PoseError::Worker { stage: "loading a model", message: e.to_string() })?
}
