//! Test helpers shared by the crates and services: a complete model folder in
//! seconds, for tests that need one to load, serve or predict with; real service
//! processes and the real grpcurl ([`process`]).

pub mod process;

use std::path::Path;

/// Trains a complete model folder for the toy data set at `data` into `out` with no
/// training steps (the quick preset at 64×48: synthesis set-up, calibration,
/// template, weights; no heading stage). Its network is untrained, but its
/// template alignment finds the toy object; another `seed` gives other weights.
pub fn untrained_toy_model(data: &Path, seed: u64, out: &Path) {
    let mut cfg = untrained_toy_config(pr3_train::Ablation::default(), seed);
    cfg.heading = None;
    train_toy(data, &cfg, out);
}

/// [`untrained_toy_model`] without template alignment and with an untrained
/// heading stage: the network's pose is the answer, the stage's look at it
/// included (what `pr3 predict --no-align` and the pose service then give).
pub fn untrained_unaligned_toy_model_with_heading(data: &Path, seed: u64, out: &Path) {
    let mut cfg = untrained_toy_config(pr3_train::Ablation { no_align: true, ..pr3_train::Ablation::default() }, seed);
    cfg.heading = Some(pr3_train::HeadingTrainConfig { steps: 0, ..pr3_train::HeadingTrainConfig::quick() });
    train_toy(data, &cfg, out);
}

/// The quick preset at the toy's 64×48 input with no training step.
fn untrained_toy_config(ablation: pr3_train::Ablation, seed: u64) -> pr3_train::TrainConfig {
    let mut cfg = pr3_train::TrainConfig::preset(pr3_train::Preset::Quick, ablation, seed);
    cfg.net.input_width = 64;
    cfg.net.input_height = 48;
    cfg.synthesis = pr3_synth::SynthConfig::extended(64, 48);
    cfg.epochs = 0;
    cfg.ssf = false;
    cfg.val_samples = 4;
    cfg
}

fn train_toy(data: &Path, cfg: &pr3_train::TrainConfig, out: &Path) {
    let dataset = pr3_synth::Dataset::load(data).expect("the toy data set loads");
    pr3_train::train(&dataset, cfg, tch::Device::Cpu, out, pr3_train::silent()).expect("the toy model trains");
}
