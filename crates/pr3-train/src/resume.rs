//! Resuming a stopped training: after every supervised epoch the weights (the
//! network and the adaptive loss's σ) and the loop's counters are written to a
//! folder; a training started on that folder with the same configuration goes on
//! after the last epoch written there, instead of from the start.
//!
//! Adam's moment estimates are not in tch's optimizer API, so they restart from
//! zero on resume (the learning-rate schedule does not: it continues at the step
//! reached). A resumed model is as trained as an uninterrupted one but not bit for
//! bit the same.

use crate::config::TrainConfig;
use crate::TrainError;
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::nn::VarStore;

const WEIGHTS: &str = "epoch.safetensors";
const STATE: &str = "epoch.json";

/// Where the supervised loop stood after an epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochState {
    /// The configuration it was trained with, as JSON: a state of another
    /// configuration is not resumed from.
    pub config_json: String,
    /// Supervised epochs finished.
    pub epochs_done: usize,
    /// Optimiser steps taken.
    pub step: usize,
    pub epoch_losses: Vec<f64>,
    pub data_wait_s: f64,
    pub last_loss: f64,
}

fn config_json(cfg: &TrainConfig) -> String {
    serde_json::to_string(cfg).expect("a training configuration serialises")
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io { path: path.to_path_buf(), source }
}

/// Writes the state after an epoch: weights first, then the counters, each
/// replaced in one rename, so a crash leaves the previous epoch's state whole.
pub fn save(dir: &Path, vs: &VarStore, state: &EpochState) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let (weights, partial_weights) = (dir.join(WEIGHTS), dir.join(format!("partial.{WEIGHTS}")));
    vs.save(&partial_weights)?;
    let (json, partial_json) = (dir.join(STATE), dir.join(format!("partial.{STATE}")));
    std::fs::write(&partial_json, serde_json::to_vec_pretty(state).expect("state serialises")).map_err(io(dir))?;
    // The counters name the weights they belong to: drop them before the weights
    // change, so that weights and counters never disagree.
    let _ = std::fs::remove_file(&json);
    std::fs::rename(&partial_weights, &weights).map_err(io(&weights))?;
    std::fs::rename(&partial_json, &json).map_err(io(&json))?;
    Ok(())
}

/// Loads the state in `dir` into `vs` when there is one of `cfg`; `None` when the
/// folder holds none (or one of another configuration, which is left alone).
pub fn load(dir: &Path, vs: &mut VarStore, cfg: &TrainConfig) -> Result<Option<EpochState>, TrainError> {
    let json = dir.join(STATE);
    let text = match std::fs::read_to_string(&json) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io(&json)(e)),
    };
    let state: EpochState = serde_json::from_str(&text)
        .map_err(|e| TrainError::Invalid(format!("{}: not a training state ({e})", json.display())))?;
    if state.config_json != config_json(cfg) || state.epochs_done > cfg.epochs {
        return Ok(None);
    }
    vs.load(dir.join(WEIGHTS))?;
    Ok(Some(state))
}

/// The state to save after `epochs_done` epochs.
pub fn state(
    cfg: &TrainConfig,
    epochs_done: usize,
    step: usize,
    epoch_losses: &[f64],
    data_wait_s: f64,
    last_loss: f64,
) -> EpochState {
    EpochState {
        config_json: config_json(cfg),
        epochs_done,
        step,
        epoch_losses: epoch_losses.to_vec(),
        data_wait_s,
        last_loss,
    }
}
