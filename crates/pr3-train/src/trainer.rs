//! Supervised training on synthesis (paper III-A/B), then fine-tuning (III-C), and
//! the atomic write of the model folder.

use crate::batch::Batch;
use crate::calibrate::{calibrate_parallax, template_for, view_dependent_alignment};
use crate::config::TrainConfig;
use crate::finetune::{finetune, load_unlabeled};
use crate::heading::{add_heading, HeadingReport};
use crate::progress::{Hooks, Stage, TrainEvent};
use crate::resume;
use crate::schedule::learning_rate;
use crate::TrainError;
use pr3_align::ParallaxFit;
use pr3_align::BACKGROUND_FILE;
use pr3_net::checkpoint::{save_checkpoint, Checkpoint, TEMPLATE_DIR, TEMPLATE_FILES};
use pr3_net::decode::keypoint_geometry;
use pr3_net::infer::estimate_input_frame;
use pr3_net::loss::{map_loss, pose_loss, spatial_softmax_loss, AdaptiveWeights};
use pr3_net::{NetConfig, Pr3Net};
use pr3_synth::{Dataset, SampleStream, Synthesizer};
use pr3_types::{PoseErrors, PoseMetrics};
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tch::{nn, nn::OptimizerConfig, Device, Tensor};

/// Sample index ranges, kept apart so validation never sees a training sample.
pub const VALIDATION_OFFSET: u64 = 1 << 40;
pub const FINETUNE_OFFSET: u64 = 1 << 41;
/// Samples the synthesis workers may run ahead of the training loop.
const LOOKAHEAD: usize = 64;

/// What a training run measured; written to the model folder as `metrics.json`.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    /// Metrics on the held-back synthetic validation split (448×300 scale).
    pub validation: PoseMetrics,
    pub wall_time_s: f64,
    pub supervised_s: f64,
    pub finetune_s: f64,
    /// The heading stage's labeling, training and scores, if it has one.
    pub heading: Option<HeadingReport>,
    /// Time the training loop spent waiting for synthesis.
    pub data_wait_s: f64,
    pub steps: usize,
    /// Mean supervised loss of each epoch.
    pub epoch_losses: Vec<f64>,
    /// Loss of the last supervised step and the last fine-tuning step.
    pub last_supervised_loss: f64,
    pub last_finetune_loss: Option<f64>,
    /// σ of the adaptive weighted loss at the end (pose, foreground, keypoints).
    pub awl_sigmas: Vec<f64>,
    /// The template's parallax fit on the unlabeled images, when the model aligns.
    pub parallax: Option<ParallaxFit>,
    pub config: TrainConfig,
}

/// The network configuration for a data set: heatmap count, keypoint geometry and
/// symmetry come from its annotation.
pub fn net_config_for(cfg: &TrainConfig, synth: &Synthesizer, symmetry_order: u32) -> Result<NetConfig, TrainError> {
    let reference = synth.annotated_points().to_vec();
    let (offsets, distances) = keypoint_geometry(&reference, synth.annotated_pose().theta_deg);
    let net = NetConfig {
        heatmaps: synth.heatmap_count(),
        symmetry_order,
        keypoint_offsets_deg: offsets,
        keypoint_distances_px: distances,
        ..cfg.net.clone()
    };
    net.validate()?;
    Ok(net)
}

/// The supervised task losses of one batch's outputs: pose (eq. 2), and with the
/// auxiliary branch foreground (eq. 3) and heatmaps (eq. 4).
pub(crate) fn supervised_terms(
    pose: &Tensor,
    maps: Option<&Tensor>,
    batch: &Batch,
    cfg: &TrainConfig,
    symmetry: u32,
) -> Vec<Tensor> {
    let lp = pose_loss(pose, &batch.poses, symmetry);
    let Some(maps) = maps else { return vec![lp] };
    let ls = map_loss(&maps.narrow(1, 0, 1), &batch.masks, 0.0);
    let heatmaps = maps.narrow(1, 1, batch.heatmaps.size()[1]);
    vec![lp, ls, heatmap_loss(&heatmaps, &batch.heatmaps, cfg)]
}

/// The heatmap task's loss (eq. 4, or the spatial softmax's cross-entropy; see
/// `NetConfig::heatmap_softmax`) of `predicted` against `target` maps.
pub(crate) fn heatmap_loss(predicted: &Tensor, target: &Tensor, cfg: &TrainConfig) -> Tensor {
    if cfg.net.heatmap_softmax {
        spatial_softmax_loss(predicted, target)
    } else {
        map_loss(predicted, target, cfg.heatmap_positive_weight) * cfg.heatmap_loss_scale
    }
}

/// Combines task losses by the adaptive weighted loss (eq. 5), or sums them.
pub(crate) fn combine(awl: &AdaptiveWeights, cfg: &TrainConfig, terms: &[Tensor]) -> Tensor {
    if cfg.awl && terms.len() > 1 {
        awl.combine(terms)
    } else {
        terms.iter().fold(Tensor::from(0.0f32).to_device(terms[0].device()), |a, b| a + b)
    }
}

/// The supervised loss of one batch.
pub(crate) fn supervised_loss(net: &Pr3Net, awl: &AdaptiveWeights, batch: &Batch, cfg: &TrainConfig) -> Tensor {
    let out = net.forward(&batch.images, true, net.config().auxiliary);
    combine(awl, cfg, &supervised_terms(&out.pose, out.maps.as_ref(), batch, cfg, net.config().symmetry_order))
}

/// Trains on `dataset` and writes the model folder `out` atomically: everything
/// goes into a temporary sibling folder that is renamed into place at the end,
/// so `out` is never half-written.
///
/// Progress and findings go to `hooks.progress`; `hooks.cancel` stops it at the
/// next step with [`TrainError::Cancelled`], leaving no model folder.
pub fn train(
    dataset: &Dataset,
    cfg: &TrainConfig,
    device: Device,
    out: &Path,
    hooks: Hooks<'_>,
) -> Result<TrainReport, TrainError> {
    run(dataset, cfg, device, out, hooks, None, None)
}

/// [`train`], keeping its state in `checkpoints` after every supervised epoch
/// and, when that folder already holds a state of the same configuration (a
/// training that was stopped), going on after its last epoch (see
/// [`crate::resume`] for what is and is not restored). The folder is left as it
/// is; the caller removes it once the model is stored.
pub fn train_resumable(
    dataset: &Dataset,
    cfg: &TrainConfig,
    device: Device,
    out: &Path,
    hooks: Hooks<'_>,
    checkpoints: &Path,
) -> Result<TrainReport, TrainError> {
    run(dataset, cfg, device, out, hooks, Some(checkpoints), None)
}

/// Where and how often [`train_with_snapshots`] writes the network as it stands
/// during the supervised stage.
#[derive(Clone, Copy, Debug)]
pub struct Snapshots<'a> {
    /// The folder the snapshots go into, one model folder each, named by the
    /// epoch and the training time at which it was taken (`epoch021-t00605s`).
    pub dir: &'a Path,
    /// A snapshot after the first supervised epoch ending at or past each multiple
    /// of this since training began (zero: after every epoch).
    pub every: Duration,
}

/// What a snapshot's `metrics.json` says: when it was taken, and how far the
/// supervised stage had come.
#[derive(Clone, Debug, Serialize)]
pub struct SnapshotReport {
    /// Seconds since training began.
    pub elapsed_s: f64,
    pub epochs_done: usize,
    pub epochs: usize,
    pub steps: usize,
    pub epoch_loss: f64,
    /// The learning rate of the last step (the schedule spans all `epochs`: a
    /// snapshot taken halfway was trained at a higher rate than a shorter training
    /// ending there would have been).
    pub learning_rate: f64,
    pub config: TrainConfig,
}

/// [`train`], also writing the network alone (no alignment, no fine-tuning) into
/// `snapshots.dir` as training goes: the network's own accuracy against training
/// time, from one run. A snapshot is a model folder `pr3 eval` reads.
pub fn train_with_snapshots(
    dataset: &Dataset,
    cfg: &TrainConfig,
    device: Device,
    out: &Path,
    hooks: Hooks<'_>,
    snapshots: Snapshots<'_>,
) -> Result<TrainReport, TrainError> {
    run(dataset, cfg, device, out, hooks, None, Some(snapshots))
}

fn run(
    dataset: &Dataset,
    cfg: &TrainConfig,
    device: Device,
    out: &Path,
    hooks: Hooks<'_>,
    checkpoints: Option<&Path>,
    snapshots: Option<Snapshots<'_>>,
) -> Result<TrainReport, TrainError> {
    let started = Instant::now();
    if cfg.batch_size == 0 || cfg.train_samples < cfg.batch_size as u64 {
        return Err(TrainError::Invalid(format!(
            "{} synthetic samples per epoch cannot fill one batch of {} (raise --samples)",
            cfg.train_samples, cfg.batch_size
        )));
    }
    let synth = Arc::new(Synthesizer::new(dataset, cfg.synthesis.clone(), cfg.seed));
    let net_cfg = net_config_for(cfg, &synth, dataset.meta.symmetry_order)?;
    // Built before training so that a view that cannot be aligned fails at once.
    let align_cfg = match &cfg.align {
        Some(a) => Some(view_dependent_alignment(hooks, dataset, a, cfg.auto_angle_weight, cfg.angle_from_part)?),
        None => None,
    };
    let template = align_cfg.as_ref().map(|a| template_for(dataset, a)).transpose()?;
    // Fail on unreadable unlabeled images now, not after the supervised stage.
    let unlabeled = if cfg.ssf && cfg.finetune_epochs > 0 { load_unlabeled(dataset, &net_cfg)? } else { vec![] };
    if cfg.ssf && cfg.finetune_epochs > 0 && unlabeled.is_empty() {
        return Err(TrainError::Invalid(format!(
            "{}: no unlabeled images for fine-tuning (use --no-ssf to train without)",
            dataset.root.join("unlabeled").display()
        )));
    }
    let (mut vs, net, awl) = {
        // libtorch has one random generator per process: two trainings starting
        // at once (a service's workers, parallel tests) would draw each other's
        // initial weights. Seeding and initialisation hold this lock; nothing after
        // them draws from libtorch's generator.
        static INITIALISING: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _one_at_a_time = INITIALISING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        tch::manual_seed(cfg.seed as i64);
        let vs = nn::VarStore::new(device);
        let net = Pr3Net::new(&vs.root(), &net_cfg);
        let awl = AdaptiveWeights::new(&(vs.root() / "awl"), 3);
        (vs, net, awl)
    };
    let mut opt = nn::Adam::default().build(&vs, cfg.learning_rate)?;

    let steps_per_epoch = (cfg.train_samples / cfg.batch_size as u64) as usize;
    let total_steps = steps_per_epoch * cfg.epochs;
    let mut step = 0;
    let mut data_wait = Duration::ZERO;
    let mut last_loss = f64::NAN;
    let mut epoch_losses = Vec::with_capacity(cfg.epochs);
    // Loaded in place: the optimiser holds the same tensors.
    let resumed = checkpoints.map(|dir| resume::load(dir, &mut vs, cfg)).transpose()?.flatten();
    if let Some(state) = &resumed {
        (step, last_loss, epoch_losses) = (state.step, state.last_loss, state.epoch_losses.clone());
        data_wait = Duration::from_secs_f64(state.data_wait_s);
        hooks.note(format!(
            "resumed after supervised epoch {} of {} (Adam's moments restart from zero)",
            state.epochs_done, cfg.epochs
        ));
    }
    let mut next_snapshot = Duration::ZERO;
    for epoch in resumed.as_ref().map_or(0, |s| s.epochs_done)..cfg.epochs {
        let first = if cfg.fresh_samples { epoch as u64 * cfg.train_samples } else { 0 };
        let mut stream = SampleStream::start(Arc::clone(&synth), first, cfg.train_samples, cfg.workers, LOOKAHEAD);
        let (stage, epochs, steps) = (Stage::Supervised, cfg.epochs, steps_per_epoch as u64);
        hooks.progress.report(TrainEvent::EpochStarted { stage, epoch, epochs, steps });
        let mut running = 0.0;
        for i in 0..steps_per_epoch {
            hooks.cancel.check()?;
            let wait = Instant::now();
            let samples: Vec<_> = stream.by_ref().take(cfg.batch_size).collect();
            data_wait += wait.elapsed();
            let batch = Batch::new(&samples, device);
            opt.set_lr(learning_rate(cfg.learning_rate, step, total_steps, total_steps / 50, 0.05));
            let loss = supervised_loss(&net, &awl, &batch, cfg);
            opt.backward_step(&loss);
            last_loss = loss.double_value(&[]);
            running += last_loss;
            step += 1;
            let mean_loss = running / (i + 1) as f64;
            hooks.progress.report(TrainEvent::Step { stage, epoch, epochs, step: i as u64 + 1, steps, mean_loss });
        }
        epoch_losses.push(running / steps_per_epoch.max(1) as f64);
        let (mean_loss, elapsed_s) = (epoch_losses[epoch], started.elapsed().as_secs_f64());
        if let Some(dir) = checkpoints {
            let state = resume::state(cfg, epoch + 1, step, &epoch_losses, data_wait.as_secs_f64(), last_loss);
            resume::save(dir, &vs, &state)?;
        }
        if let Some(snap) = snapshots.filter(|_| started.elapsed() >= next_snapshot) {
            let elapsed = started.elapsed();
            let report = SnapshotReport {
                elapsed_s: elapsed.as_secs_f64(),
                epochs_done: epoch + 1,
                epochs: cfg.epochs,
                steps: step,
                epoch_loss: mean_loss,
                learning_rate: learning_rate(cfg.learning_rate, step - 1, total_steps, total_steps / 50, 0.05),
                config: cfg.clone(),
            };
            let checkpoint = Checkpoint {
                align: None,
                ..Checkpoint::new(net_cfg.clone(), dataset.meta.name.clone(), dataset.native_size())
            };
            let folder = snap.dir.join(format!("epoch{:03}-t{:05}s", epoch + 1, elapsed.as_secs()));
            write_model_dir(&folder, &checkpoint, &vs, &dataset.root, |_| {
                Ok(serde_json::to_string_pretty(&report).expect("report serialises"))
            })?;
            hooks.note(format!("snapshot after epoch {} written to {}", epoch + 1, folder.display()));
            if !snap.every.is_zero() {
                let periods = (elapsed.as_secs_f64() / snap.every.as_secs_f64()).floor() + 1.0;
                next_snapshot = snap.every.mul_f64(periods);
            }
        }
        hooks.progress.report(TrainEvent::EpochFinished { stage, epoch, epochs, mean_loss, elapsed_s });
    }
    let supervised_s = started.elapsed().as_secs_f64();

    let last_finetune_loss = if cfg.ssf && cfg.finetune_epochs > 0 {
        Some(finetune(hooks, &net, &vs, &awl, &synth, &unlabeled, cfg, device)?)
    } else {
        None
    };
    let finetune_s = started.elapsed().as_secs_f64() - supervised_s;

    hooks.cancel.check()?;
    let validation = validate(&net, &synth, cfg, device)?;
    hooks.progress.report(TrainEvent::Validation(&validation));
    let (align, parallax) = match (&align_cfg, &template) {
        (Some(a), Some(t)) => {
            let (a, fit) = calibrate_parallax(hooks, dataset, t, a, cfg.parallax_images, cfg.reference_offset)?;
            (Some(a), fit)
        }
        _ => (None, None),
    };
    let mut report = TrainReport {
        validation,
        heading: None,
        parallax,
        wall_time_s: started.elapsed().as_secs_f64(),
        supervised_s,
        finetune_s,
        data_wait_s: data_wait.as_secs_f64(),
        steps: step,
        epoch_losses,
        last_supervised_loss: last_loss,
        last_finetune_loss,
        awl_sigmas: awl.sigmas(),
        config: cfg.clone(),
    };
    let checkpoint = Checkpoint { align, ..Checkpoint::new(net_cfg, dataset.meta.name.clone(), dataset.native_size()) };
    write_model_dir(out, &checkpoint, &vs, &dataset.root, |staged| {
        // The heading stage learns from the unlabeled images as the model being
        // written labels them, so it is trained in the staged folder.
        if let Some(h) = &cfg.heading {
            report.heading =
                Some(add_heading(hooks, dataset, staged, h, &cfg.synthesis, cfg.seed, cfg.workers, device)?);
        }
        report.wall_time_s = started.elapsed().as_secs_f64();
        Ok(serde_json::to_string_pretty(&report).expect("report serialises"))
    })?;
    Ok(report)
}

/// Metrics on the held-back synthetic split, at 448×300 scale.
pub fn validate(
    net: &Pr3Net,
    synth: &Arc<Synthesizer>,
    cfg: &TrainConfig,
    device: Device,
) -> Result<PoseMetrics, TrainError> {
    let input = (cfg.net.input_width, cfg.net.input_height);
    let symmetry = net.config().symmetry_order;
    let mut errors = Vec::with_capacity(cfg.val_samples as usize);
    let stream = SampleStream::start(Arc::clone(synth), VALIDATION_OFFSET, cfg.val_samples, cfg.workers, LOOKAHEAD);
    let samples: Vec<_> = stream.collect();
    for chunk in samples.chunks(16) {
        let batch = Batch::new(chunk, device);
        let predicted = estimate_input_frame(net, &batch.images)?;
        for (p, s) in predicted.iter().zip(chunk) {
            errors.push(PoseErrors::measure(p, &s.pose, input, symmetry));
        }
    }
    PoseMetrics::aggregate(&errors).ok_or_else(|| TrainError::Invalid("the validation split is empty".into()))
}

/// Writes the model folder `out` atomically: the checkpoint and template into a
/// temporary sibling, then `complete` on it (anything more the model gets there),
/// whose JSON becomes `metrics.json`, then the rename into place.
fn write_model_dir(
    out: &Path,
    checkpoint: &Checkpoint,
    vs: &nn::VarStore,
    dataset_root: &Path,
    complete: impl FnOnce(&Path) -> Result<String, TrainError>,
) -> Result<(), TrainError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| TrainError::Io { path, source }
    };
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "model".into());
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir_all(&staging).map_err(io(&staging))?;
    let written = (|| {
        save_checkpoint(&staging, checkpoint, vs)?;
        // The annotated view travels with the weights: inference aligns it at the
        // network's estimate, and the model folder must not depend on the data set.
        let template = staging.join(TEMPLATE_DIR);
        std::fs::create_dir_all(&template).map_err(io(&template))?;
        let annotated = dataset_root.join("annotated");
        for file in TEMPLATE_FILES {
            std::fs::copy(annotated.join(file), template.join(file)).map_err(io(&annotated.join(file)))?;
        }
        // The platform without the object, which tells where a pose would leave part
        // of the object on bare platform (`pr3_align::Alignment::bare_share`).
        let background = dataset_root.join(BACKGROUND_FILE);
        std::fs::copy(&background, template.join(BACKGROUND_FILE)).map_err(io(&background))?;
        let metrics = complete(&staging)?;
        std::fs::write(staging.join("metrics.json"), metrics).map_err(io(&staging))?;
        Ok::<_, TrainError>(())
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_dir_all(&staging);
        return Err(e);
    }
    // Replace an earlier model only once the new one is complete.
    let previous = parent.join(format!(".{name}.previous-{}", std::process::id()));
    if out.exists() {
        std::fs::rename(out, &previous).map_err(io(out))?;
    }
    std::fs::rename(&staging, out).map_err(io(out))?;
    let _ = std::fs::remove_dir_all(&previous);
    Ok(())
}
