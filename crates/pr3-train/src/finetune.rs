//! Semi-supervised fine-tuning (paper III-C, eq. 7-8): each step mixes labeled
//! synthetic samples with unlabeled real images and their translated copies.
//!
//! With the regression head this is the paper's method exactly: L_P on the
//! synthetic part plus λ·L_C, the auxiliary branch off. With the heatmap head the
//! auxiliary branch is what makes the pose, so it stays on: the synthetic part
//! keeps its full supervised loss, and the consistency also asks the heatmaps of
//! the translated image to be the (fixed) heatmaps of the original, moved by Δ.

use crate::batch::Batch;
use crate::config::TrainConfig;
use crate::progress::{Hooks, Stage, TrainEvent};
use crate::schedule::learning_rate;
use crate::shift::translate;
use crate::trainer::{combine, heatmap_loss, supervised_terms, FINETUNE_OFFSET};
use crate::TrainError;
use pr3_net::loss::{consistency_loss, pose_loss, AdaptiveWeights};
use pr3_net::preprocess::{frame_for, frames_to_tensor};
use pr3_net::{NetConfig, PoseHead, Pr3Net};
use pr3_synth::dataset::read_image;
use pr3_synth::{Dataset, SampleStream, Synthesizer};
use pr3_types::GrayFrame;
use rand::{Rng, SeedableRng};
use std::sync::Arc;
use tch::{nn, nn::OptimizerConfig, Device, Tensor};

/// Reads every unlabeled image of the data set at network input size.
pub fn load_unlabeled(dataset: &Dataset, net: &NetConfig) -> Result<Vec<GrayFrame>, TrainError> {
    dataset.unlabeled.iter().map(|path| Ok(frame_for(net, &read_image(path)?))).collect()
}

/// Runs the fine-tuning epochs; returns the last step's loss.
#[allow(clippy::too_many_arguments)] // the training state, passed down from train()
pub fn finetune(
    hooks: Hooks<'_>,
    net: &Pr3Net,
    vs: &nn::VarStore,
    awl: &AdaptiveWeights,
    synth: &Arc<Synthesizer>,
    unlabeled: &[GrayFrame],
    cfg: &TrainConfig,
    device: Device,
) -> Result<f64, TrainError> {
    let mut opt = nn::Adam::default().build(vs, cfg.finetune_learning_rate)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x55f);
    let steps_per_epoch = (cfg.finetune_samples / cfg.batch_size as u64).max(1) as usize;
    let total = steps_per_epoch * cfg.finetune_epochs;
    let started = std::time::Instant::now();
    let heatmap_head = net.config().head == PoseHead::Heatmap;
    let symmetry = net.config().symmetry_order;
    let max_shift =
        ((cfg.max_shift * cfg.net.input_width as f64) as i64, (cfg.max_shift * cfg.net.input_height as f64) as i64);
    let mut step = 0;
    let mut last = f64::NAN;
    for epoch in 0..cfg.finetune_epochs {
        let first = FINETUNE_OFFSET + epoch as u64 * cfg.finetune_samples;
        let mut stream = SampleStream::start(Arc::clone(synth), first, cfg.finetune_samples, cfg.workers, 64);
        let (stage, epochs, steps) = (Stage::FineTuning, cfg.finetune_epochs, steps_per_epoch as u64);
        hooks.progress.report(TrainEvent::EpochStarted { stage, epoch, epochs, steps });
        let mut running = 0.0;
        for i in 0..steps_per_epoch {
            hooks.cancel.check()?;
            let samples: Vec<_> = stream.by_ref().take(cfg.batch_size).collect();
            let labeled = Batch::new(&samples, device);
            let picked: Vec<&GrayFrame> =
                (0..cfg.batch_size).map(|_| &unlabeled[rng.gen_range(0..unlabeled.len())]).collect();
            let original = frames_to_tensor(&picked, device);
            let shifts: Vec<(i64, i64)> = (0..cfg.batch_size)
                .map(|_| (rng.gen_range(-max_shift.0..=max_shift.0), rng.gen_range(-max_shift.1..=max_shift.1)))
                .collect();
            let shifted = translate(&original, &shifts);
            let shift_t =
                Tensor::from_slice(&shifts.iter().flat_map(|&(u, v)| [u as f32, v as f32]).collect::<Vec<_>>())
                    .view([cfg.batch_size as i64, 2])
                    .to_device(device);
            opt.set_lr(learning_rate(cfg.finetune_learning_rate, step, total, 0, 0.1));

            // One forward over labeled, original and translated images, so batch
            // norm sees them together (the paper mixes them in each batch).
            let n = cfg.batch_size as i64;
            let all = Tensor::cat(&[&labeled.images, &original, &shifted], 0);
            let out = net.forward(&all, true, heatmap_head);
            let pose = |k: i64| out.pose.narrow(0, k * n, n);
            let lc = consistency_loss(&pose(1), &pose(2), &shift_t, symmetry);
            let loss = match &out.maps {
                Some(maps) => {
                    let labeled_maps = maps.narrow(0, 0, n);
                    let supervised =
                        combine(awl, cfg, &supervised_terms(&pose(0), Some(&labeled_maps), &labeled, cfg, symmetry));
                    // The target: the original image's heatmaps (their distributions,
                    // for spatial-softmax heatmaps), held fixed, moved by Δ.
                    let k = maps.size()[1] - 1;
                    let original = net.readable_maps(&maps.narrow(0, n, n).detach()).narrow(1, 1, k);
                    let target = translate(&original, &shifts);
                    let lh = heatmap_loss(&maps.narrow(0, 2 * n, n).narrow(1, 1, k), &target, cfg);
                    // Each consistency term weighs like its supervised task (eq. 5's σ).
                    let (lc, lh) = if cfg.awl { (awl.scale(0, &lc), awl.scale(2, &lh)) } else { (lc, lh) };
                    supervised + (lc + lh) * cfg.consistency_weight
                }
                // The paper (eq. 8): L_P on the labeled part plus λ·L_C, auxiliary branch off.
                None => pose_loss(&pose(0), &labeled.poses, symmetry) + lc * cfg.consistency_weight,
            };
            opt.backward_step(&loss);
            last = loss.double_value(&[]);
            running += last;
            step += 1;
            let mean_loss = running / (i + 1) as f64;
            hooks.progress.report(TrainEvent::Step { stage, epoch, epochs, step: i as u64 + 1, steps, mean_loss });
        }
        let (mean_loss, elapsed_s) = (running / steps_per_epoch as f64, started.elapsed().as_secs_f64());
        hooks.progress.report(TrainEvent::EpochFinished { stage, epoch, epochs, mean_loss, elapsed_s });
    }
    Ok(last)
}
