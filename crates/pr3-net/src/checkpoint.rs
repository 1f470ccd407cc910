//! Model folders: `model.safetensors` (weights), `config.json` (the [`NetConfig`]
//! it was built from) and `template/` (the annotated view that inference aligns).
//! Loading checks every tensor's name and shape against the architecture the config
//! describes before copying anything, so a file made for another architecture or input size is refused with a message
//! that names the first difference.

use crate::heading::HeadingConfig;
use crate::{NetConfig, NetError, Pr3Net};
use pr3_align::AlignConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use tch::{nn, Device};

/// File names inside a model folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The heading stage's weights, where the model has one (`Checkpoint::heading`).
pub const HEADING_WEIGHTS_FILE: &str = "heading.safetensors";
pub const CONFIG_FILE: &str = "config.json";
/// Sub-folder with a copy of the data set's `annotated/` view (image, mask,
/// label), the template that inference aligns at the network's estimate.
pub const TEMPLATE_DIR: &str = "template";
pub const TEMPLATE_FILES: [&str; 3] = ["image.png", "mask.png", "label.json"];
const FORMAT: &str = "pr3net/1";

/// The content of `config.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Format tag, to refuse foreign or future files.
    pub format: String,
    pub net: NetConfig,
    /// Name of the data set (object type) it was trained for.
    pub dataset: String,
    /// Native image size (width, height) of that data set's images.
    pub native_size: (u32, u32),
    /// How inference aligns the template at the network's estimate; `null` for the
    /// network's pose alone. Configs written before this field existed align.
    #[serde(default = "default_align")]
    pub align: Option<AlignConfig>,
    /// The heading stage that looks again at a window around the network's
    /// position (`crate::heading`), if the model has one; configs written before
    /// it existed have none.
    #[serde(default)]
    pub heading: Option<HeadingConfig>,
}

fn default_align() -> Option<AlignConfig> {
    Some(AlignConfig::default())
}

impl Checkpoint {
    /// A checkpoint description for `net`.
    pub fn new(net: NetConfig, dataset: String, native_size: (u32, u32)) -> Self {
        Self { format: FORMAT.into(), net, dataset, native_size, align: default_align(), heading: None }
    }
}

/// Writes `config.json` and `model.safetensors` into `dir` (which must exist).
pub fn save_checkpoint(dir: &Path, checkpoint: &Checkpoint, vs: &nn::VarStore) -> Result<(), NetError> {
    write_config(dir, checkpoint)?;
    vs.save(dir.join(WEIGHTS_FILE))?;
    Ok(())
}

/// Writes `config.json` of `dir` through a temporary file and a rename, so a reader
/// never sees half a config.
pub fn write_config(dir: &Path, checkpoint: &Checkpoint) -> Result<(), NetError> {
    let path = dir.join(CONFIG_FILE);
    let tmp = dir.join(format!("{CONFIG_FILE}.partial"));
    let json = serde_json::to_string_pretty(checkpoint).expect("config serialises");
    std::fs::write(&tmp, json).map_err(|source| NetError::Io { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, &path).map_err(|source| NetError::Io { path, source })
}

/// Reads `config.json` of a model folder.
pub fn read_checkpoint(dir: &Path) -> Result<Checkpoint, NetError> {
    if !dir.is_dir() {
        return Err(NetError::Unreadable { path: dir.into(), what: "model folder not found".into() });
    }
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| NetError::Unreadable { path: path.clone(), what: format!("cannot read model config ({e})") })?;
    let checkpoint: Checkpoint = serde_json::from_str(&text)
        .map_err(|e| NetError::Unreadable { path: path.clone(), what: format!("not a PR3Net model config ({e})") })?;
    if checkpoint.format != FORMAT {
        return Err(NetError::Mismatch { path, what: format!("format {:?}, expected {FORMAT:?}", checkpoint.format) });
    }
    checkpoint.net.validate()?;
    if let Some(heading) = &checkpoint.heading {
        heading.validate()?;
    }
    Ok(checkpoint)
}

/// Loads a model folder onto `device`: config, network, then the checked weights.
pub fn load_checkpoint(dir: &Path, device: Device) -> Result<(Checkpoint, nn::VarStore, Pr3Net), NetError> {
    let checkpoint = read_checkpoint(dir)?;
    let mut vs = nn::VarStore::new(device);
    let net = Pr3Net::new(&vs.root(), &checkpoint.net);
    load_weights(&mut vs, &dir.join(WEIGHTS_FILE))?;
    Ok((checkpoint, vs, net))
}

/// Checks a safetensors file against the variables of `vs` (names and shapes; the
/// file may hold training-only extras such as loss weights) and loads it.
pub fn load_weights(vs: &mut nn::VarStore, path: &Path) -> Result<(), NetError> {
    let mismatch = |what: String| NetError::Mismatch { path: PathBuf::from(path), what };
    let bytes = std::fs::read(path)
        .map_err(|e| NetError::Unreadable { path: path.into(), what: format!("cannot read weights ({e})") })?;
    let (_, metadata) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| NetError::Unreadable { path: path.into(), what: format!("not a safetensors file ({e:?})") })?;
    let stored = metadata.tensors();
    let mut expected: Vec<(String, Vec<i64>)> = vs.variables().into_iter().map(|(k, t)| (k, t.size())).collect();
    expected.sort();
    for (name, shape) in &expected {
        let Some(info) = stored.get(name) else {
            return Err(mismatch(format!(
                "weights lack tensor {name} that this config's architecture needs (file made for another architecture)"
            )));
        };
        let file_shape: Vec<i64> = info.shape.iter().map(|&d| d as i64).collect();
        if &file_shape != shape {
            return Err(mismatch(format!(
                "tensor {name} has shape {file_shape:?} but this config's architecture expects {shape:?} \
                 (file made for another architecture or input size)"
            )));
        }
    }
    drop(bytes);
    // Only the variables that exist here are copied; checked above, so this
    // cannot fail on a missing name.
    let missing = vs.load_partial(path)?;
    if !missing.is_empty() {
        return Err(mismatch(format!("weights lack tensors {missing:?}")));
    }
    Ok(())
}
