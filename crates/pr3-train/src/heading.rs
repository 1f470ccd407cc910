//! Training the heading stage (`pr3_net::heading`) on windows of the same
//! one-to-many synthesis PR3Net learns from, at the window's scale, and windows
//! of the unlabeled images at the model's own accepted poses.

use crate::progress::{Hooks, Stage, TrainEvent};
use crate::schedule::learning_rate;
use crate::TrainError;
use pr3_net::checkpoint::{read_checkpoint, write_config, HEADING_WEIGHTS_FILE};
use pr3_net::heading::{heading_loss, HeadingConfig, HeadingNet};
use pr3_net::preprocess::frames_to_tensor;
use pr3_net::Estimator;
use pr3_synth::augment::AugmentConfig;
use pr3_synth::dataset::read_image;
use pr3_synth::synthesizer::mask_radius;
use pr3_synth::{Dataset, SampleStream, SynthConfig, Synthesizer, SyntheticSample};
use pr3_types::{angle_error_deg, wrap_deg_360, GrayFrame, ImagePose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;
use tch::{nn, nn::OptimizerConfig, Device, Tensor};

/// Where the heading stage's samples are drawn from: apart from PR3Net's
/// training, validation and fine-tuning ranges (`crate::trainer`).
pub const HEADING_OFFSET: u64 = 1 << 42;

/// How the heading stage is trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadingTrainConfig {
    /// Side of the square window, pixels (a multiple of 16).
    pub window: u32,
    /// Largest offset of the object's reference point from the window's centre,
    /// in object radii (each axis): the position error of PR3Net it is to
    /// correct.
    pub jitter: f64,
    pub widths: [i64; 4],
    pub fc_hidden: i64,
    /// Angle bins over a whole turn (divided by the symmetry order).
    pub bins_per_turn: usize,
    pub steps: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    /// Windows cut per image at inference (`HeadingConfig::passes`).
    pub passes: u32,
    /// Share of each batch cut from the unlabeled images, at the poses the
    /// model's own alignment found and accepted there (where it aligns); the
    /// rest is synthesis.
    #[serde(default)]
    pub unlabeled_share: f64,
}

impl HeadingTrainConfig {
    /// The quick preset's stage: 48-px windows, the object's radius 16 px.
    pub fn quick() -> Self {
        Self {
            window: 48,
            jitter: 0.5,
            widths: [16, 32, 64, 128],
            fc_hidden: 256,
            bins_per_turn: 72,
            steps: 2000,
            batch_size: 32,
            learning_rate: 1e-3,
            passes: 2,
            unlabeled_share: 0.5,
        }
    }

    /// The object's radius in the window: a third of its side, so that with the
    /// largest jitter the object's far end still lies inside.
    pub fn object_radius_px(&self) -> f64 {
        self.window as f64 / 3.0
    }
}

/// The inference configuration of the stage for `dataset`: the source size that
/// gives its annotated object the window's radius.
pub fn heading_config_for(dataset: &Dataset, cfg: &HeadingTrainConfig) -> Result<HeadingConfig, TrainError> {
    let (w, h) = dataset.native_size();
    let mask = GrayFrame::from_image(&image::DynamicImage::ImageLuma8(dataset.mask.clone()), w, h);
    let pose = dataset.annotated_pose();
    let native_radius = mask_radius(&mask, (pose.u, pose.v));
    let scale = cfg.object_radius_px() / native_radius;
    let symmetry_order = dataset.meta.symmetry_order.max(1);
    let config = HeadingConfig {
        window: cfg.window,
        source_width: ((w as f64 * scale).round() as u32).max(1),
        source_height: ((h as f64 * scale).round() as u32).max(1),
        object_radius_px: cfg.object_radius_px(),
        widths: cfg.widths,
        fc_hidden: cfg.fc_hidden,
        bins: cfg.bins_per_turn / symmetry_order as usize,
        symmetry_order,
        annotated_theta_deg: pose.theta_deg,
        passes: cfg.passes,
    };
    config.validate()?;
    Ok(config)
}

/// The synthesis of windows: PR3Net's nuisances (`base`'s augmentations, which
/// are sized by the object's radius), the object's reference point within
/// `jitter` radii of the window's centre.
fn window_synthesis(base: &SynthConfig, cfg: &HeadingTrainConfig) -> SynthConfig {
    let reach = cfg.jitter * cfg.object_radius_px() / cfg.window as f64;
    SynthConfig {
        width: cfg.window,
        height: cfg.window,
        center_u: (0.5 - reach, 0.5 + reach),
        center_v: (0.5 - reach, 0.5 + reach),
        heatmap_sigma: 1.5,
        ..base.clone()
    }
}

/// The stage's configuration for `dataset` and the synthesis of its training
/// windows (what `pr3 synth --heading` writes).
pub fn window_synthesizer(
    dataset: &Dataset,
    cfg: &HeadingTrainConfig,
    base: &SynthConfig,
    seed: u64,
) -> Result<(HeadingConfig, Synthesizer), TrainError> {
    let config = heading_config_for(dataset, cfg)?;
    let source = (config.source_width, config.source_height);
    let synth = Synthesizer::with_source(dataset, window_synthesis(base, cfg), seed, source);
    Ok((config, synth))
}

/// An unlabeled image labeled by the model's own inference: the image at the
/// stage's source size and the pose found there (source pixels).
pub struct LabeledImage {
    pub gray: GrayFrame,
    pub pose: ImagePose,
}

/// Every `HELD_OUT`-th labeled image is kept out of training to score the stage
/// on real windows.
const HELD_OUT: usize = 8;

/// Labels the unlabeled images of `dataset` by `estimator`, a model with its
/// template alignment (the one the stage is trained for): the poses its
/// acceptance takes; a doubtful pose is left out, so a window is never taught a
/// pose the cell would not act on.
///
/// Why: the windows of the synthesis turn the annotated view rigidly, its
/// shading and highlights with it, while in the cell the light stays where it
/// is; on the mug, where the handle is faint in grey, a stage trained on
/// synthesis alone learnt the highlight's direction and was at chance on real
/// images (bench/RESULTS.md, session 27). The unlabeled images show the real
/// light, occluders and neighbours; the alignment knows their poses to a
/// fraction of a pixel.
pub fn label_unlabeled(
    hooks: Hooks<'_>,
    dataset: &Dataset,
    estimator: &Estimator,
    config: &HeadingConfig,
) -> Result<Vec<LabeledImage>, TrainError> {
    let paths = &dataset.unlabeled;
    let started = std::time::Instant::now();
    let mut labeled = Vec::with_capacity(paths.len());
    let source = (config.source_width, config.source_height);
    for (i, path) in paths.iter().enumerate() {
        hooks.cancel.check()?;
        let image = read_image(path)?;
        let estimate = estimator.estimate_one(&image)?;
        if estimate.alignment.is_some() && estimate.doubt.is_none() {
            let gray = GrayFrame::from_image(&image, source.0, source.1);
            labeled.push(LabeledImage { gray, pose: estimate.pose.rescaled((image.width(), image.height()), source) });
        }
        hooks.progress.report(TrainEvent::Labeling { done: i + 1, total: paths.len() });
    }
    hooks.note(format!(
        "heading stage: {} of {} unlabeled images labeled by the model's alignment ({} doubtful, left out), {:.0} s",
        labeled.len(),
        paths.len(),
        paths.len() - labeled.len(),
        started.elapsed().as_secs_f64()
    ));
    Ok(labeled)
}

/// A window of a labeled image, its reference point within `jitter` radii of the
/// window's centre, with the synthesis's photometric changes: a sample of the
/// same form as the synthesis's.
fn real_window(
    image: &LabeledImage,
    config: &HeadingConfig,
    jitter: f64,
    augment: &AugmentConfig,
    rng: &mut impl Rng,
) -> SyntheticSample {
    let reach = jitter * config.object_radius_px;
    let (du, dv) = (rng.gen_range(-reach..=reach), rng.gen_range(-reach..=reach));
    let mut window = image.gray.window((image.pose.u - du, image.pose.v - dv), config.window);
    pr3_synth::augment::photometric(&mut window, augment, rng);
    let centre = config.window as f64 / 2.0;
    SyntheticSample {
        mask: GrayFrame::filled(0, 0, 0.0),
        heatmaps: Vec::new(),
        points: Vec::new(),
        pose: ImagePose::new(centre + du, centre + dv, image.pose.theta_deg),
        image: window,
    }
}

/// Held-back windows the trained stage is scored on.
const VALIDATION_WINDOWS: u64 = 256;
/// Where they are drawn from, past any training run's windows.
const VALIDATION_OFFSET: u64 = HEADING_OFFSET + (1 << 40);

/// How the trained stage does on held-back synthetic windows (one pass, the
/// window cut at the jittered position it was trained for).
#[derive(Clone, Debug, Serialize)]
pub struct HeadingValidation {
    pub windows: u64,
    /// Share of windows whose angle is within 10° (one symmetry period).
    pub within_10deg: f64,
    pub mean_angle_error_deg: f64,
    /// Mean distance of the corrected reference point from the true one, and of
    /// the window's centre from it (what the correction started from), pixels of
    /// the window.
    pub mean_position_error_px: f64,
    pub mean_start_error_px: f64,
}

impl HeadingValidation {
    /// A line for the training log.
    fn describe(&self, what: &str) -> String {
        format!(
            "heading stage, {} {what}: {:.1} % within 10°, mean angle error {:.2}°, \
             position {:.2} px from a start {:.2} px off (window pixels)",
            self.windows,
            100.0 * self.within_10deg,
            self.mean_angle_error_deg,
            self.mean_position_error_px,
            self.mean_start_error_px
        )
    }
}

/// What training a heading stage measured (in the model's `metrics.json`).
#[derive(Clone, Debug, Serialize)]
pub struct HeadingReport {
    /// Unlabeled images the model's alignment labeled and accepted.
    pub labeled_images: usize,
    pub synthetic: HeadingValidation,
    pub unlabeled: Option<HeadingValidation>,
    /// Labeling and training, seconds.
    pub wall_time_s: f64,
}

/// A trained heading stage: its configuration, weights and scores.
pub struct TrainedHeading {
    pub config: HeadingConfig,
    pub weights: nn::VarStore,
    /// On held-back synthetic windows.
    pub validation: HeadingValidation,
    /// On windows of held-back labeled unlabeled images, where there were some.
    pub unlabeled: Option<HeadingValidation>,
}

/// The targets of a batch of windows: each turn from the annotated angle
/// (degrees), and the reference point's offset from the window's centre (object
/// radii).
fn targets(samples: &[SyntheticSample], annotated: f64, config: &HeadingConfig, device: Device) -> (Tensor, Tensor) {
    let centre = config.window as f64 / 2.0;
    let radius = config.object_radius_px;
    let turns: Vec<f32> = samples.iter().map(|s| wrap_deg_360(s.pose.theta_deg - annotated) as f32).collect();
    let offsets: Vec<f32> = samples
        .iter()
        .flat_map(|s| [((s.pose.u - centre) / radius) as f32, ((s.pose.v - centre) / radius) as f32])
        .collect();
    (Tensor::from_slice(&turns).to_device(device), Tensor::from_slice(&offsets).view([-1, 2]).to_device(device))
}

fn windows_of(samples: &[SyntheticSample], device: Device) -> Tensor {
    frames_to_tensor(&samples.iter().map(|s| &s.image).collect::<Vec<_>>(), device)
}

/// Scores `net` on held-back windows.
fn validate(
    net: &HeadingNet,
    samples: &[SyntheticSample],
    annotated: f64,
    device: Device,
) -> Result<HeadingValidation, TrainError> {
    let config = net.config();
    let (mut within, mut angle, mut position, mut start) = (0usize, 0.0, 0.0, 0.0);
    let centre = config.window as f64 / 2.0;
    for chunk in samples.chunks(64) {
        let out = tch::no_grad(|| net.forward(&windows_of(chunk, device), false));
        for (s, reading) in chunk.iter().zip(out.readings(config)?) {
            let theta = annotated + reading.turn_deg;
            let error = angle_error_deg(theta, s.pose.theta_deg, config.symmetry_order);
            within += usize::from(error < 10.0);
            angle += error;
            let r = config.object_radius_px;
            let found = (centre + reading.offset.0 * r, centre + reading.offset.1 * r);
            position += (found.0 - s.pose.u).hypot(found.1 - s.pose.v);
            start += (centre - s.pose.u).hypot(centre - s.pose.v);
        }
    }
    let n = samples.len().max(1) as f64;
    Ok(HeadingValidation {
        windows: samples.len() as u64,
        within_10deg: within as f64 / n,
        mean_angle_error_deg: angle / n,
        mean_position_error_px: position / n,
        mean_start_error_px: start / n,
    })
}

/// Trains the heading stage for `dataset` on synthetic windows and, where given,
/// windows of `real` labeled images (`HeadingTrainConfig::unlabeled_share` of each
/// batch; every `HELD_OUT`-th held back to score it); returns its configuration,
/// weights and scores.
#[allow(clippy::too_many_arguments)]
pub fn train_heading(
    hooks: Hooks<'_>,
    dataset: &Dataset,
    cfg: &HeadingTrainConfig,
    base: &SynthConfig,
    seed: u64,
    workers: usize,
    device: Device,
    real: &[LabeledImage],
) -> Result<TrainedHeading, TrainError> {
    if cfg.batch_size == 0 {
        return Err(TrainError::Invalid("the heading stage's batch size must be at least 1".into()));
    }
    let (config, synth) = window_synthesizer(dataset, cfg, base, seed)?;
    let synth = Arc::new(synth);
    let (held_out, training): (Vec<_>, Vec<_>) =
        real.iter().enumerate().partition(|(i, _)| i % HELD_OUT == HELD_OUT - 1);
    let training: Vec<&LabeledImage> = training.into_iter().map(|(_, l)| l).collect();
    let real_per_batch = if training.is_empty() {
        0
    } else {
        ((cfg.batch_size as f64 * cfg.unlabeled_share).round() as usize).min(cfg.batch_size)
    };
    let synthetic_per_batch = cfg.batch_size - real_per_batch;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5245_414c);
    let (vs, net) = {
        // The same one-at-a-time initialisation as PR3Net's (`crate::trainer`).
        static INITIALISING: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _one_at_a_time = INITIALISING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        tch::manual_seed(seed as i64 ^ 0x4845_4144);
        let vs = nn::VarStore::new(device);
        let net = HeadingNet::new(&vs.root(), &config);
        (vs, net)
    };
    let mut opt = nn::Adam::default().build(&vs, cfg.learning_rate)?;
    let annotated = synth.annotated_pose().theta_deg;
    let total = cfg.steps as u64 * synthetic_per_batch as u64;
    let mut stream = SampleStream::start(Arc::clone(&synth), HEADING_OFFSET, total, workers, 4 * cfg.batch_size);
    let (stage, steps) = (Stage::Heading, cfg.steps as u64);
    hooks.progress.report(TrainEvent::EpochStarted { stage, epoch: 0, epochs: 1, steps });
    let started = std::time::Instant::now();
    let mut running = 0.0;
    for step in 0..cfg.steps {
        hooks.cancel.check()?;
        let mut samples: Vec<_> = stream.by_ref().take(synthetic_per_batch).collect();
        for _ in 0..real_per_batch {
            let image = training[rng.gen_range(0..training.len())];
            samples.push(real_window(image, &config, cfg.jitter, &base.augment, &mut rng));
        }
        let (turns, offsets) = targets(&samples, annotated, &config, device);
        opt.set_lr(learning_rate(cfg.learning_rate, step, cfg.steps, cfg.steps / 50, 0.05));
        let loss = heading_loss(&net.forward(&windows_of(&samples, device), true), &turns, &offsets, &config);
        opt.backward_step(&loss);
        running += loss.double_value(&[]);
        let mean_loss = running / (step + 1) as f64;
        hooks.progress.report(TrainEvent::Step { stage, epoch: 0, epochs: 1, step: step as u64 + 1, steps, mean_loss });
    }
    let (mean_loss, elapsed_s) = (running / cfg.steps.max(1) as f64, started.elapsed().as_secs_f64());
    hooks.progress.report(TrainEvent::EpochFinished { stage, epoch: 0, epochs: 1, mean_loss, elapsed_s });
    drop(stream);
    let synthetic: Vec<_> =
        SampleStream::start(Arc::clone(&synth), VALIDATION_OFFSET, VALIDATION_WINDOWS, workers, 64).collect();
    let validation = validate(&net, &synthetic, annotated, device)?;
    hooks.note(validation.describe("held-back synthetic windows"));
    let unlabeled = if held_out.is_empty() {
        None
    } else {
        // Each held-back image once, at a jittered window as in training.
        let windows: Vec<_> = held_out
            .iter()
            .map(|(_, l)| real_window(l, &config, cfg.jitter, &AugmentConfig::none(), &mut rng))
            .collect();
        let v = validate(&net, &windows, annotated, device)?;
        hooks.note(v.describe("windows of held-back unlabeled images, at the alignment's poses"));
        Some(v)
    };
    Ok(TrainedHeading { config, weights: vs, validation, unlabeled })
}

/// Trains a heading stage for the model folder `model` (trained on `dataset`
/// without one, or with another; its alignment labels the unlabeled images) and
/// writes it in. The weights go first, then the
/// config that names them, each through a temporary file and a rename: a reader
/// between the two renames reads the old config, which has no stage (the new
/// weights unread) or one for the same data set, so of the same shape.
#[allow(clippy::too_many_arguments)]
pub fn add_heading(
    hooks: Hooks<'_>,
    dataset: &Dataset,
    model: &Path,
    cfg: &HeadingTrainConfig,
    synthesis: &SynthConfig,
    seed: u64,
    workers: usize,
    device: Device,
) -> Result<HeadingReport, TrainError> {
    let started = std::time::Instant::now();
    let mut checkpoint = read_checkpoint(model)?;
    if checkpoint.dataset != dataset.meta.name || checkpoint.native_size != dataset.native_size() {
        return Err(TrainError::Invalid(format!(
            "{}: the model was trained for {:?} ({}×{} px images), the data set is {:?} ({}×{})",
            model.display(),
            checkpoint.dataset,
            checkpoint.native_size.0,
            checkpoint.native_size.1,
            dataset.meta.name,
            dataset.native_size().0,
            dataset.native_size().1
        )));
    }
    let real = if cfg.unlabeled_share > 0.0 && checkpoint.align.is_some() {
        let estimator = Estimator::load(model, device)?;
        label_unlabeled(hooks, dataset, &estimator, &heading_config_for(dataset, cfg)?)?
    } else {
        Vec::new()
    };
    let trained = train_heading(hooks, dataset, cfg, synthesis, seed, workers, device, &real)?;
    let weights = model.join(HEADING_WEIGHTS_FILE);
    // tch picks the format by the extension: the temporary name keeps it.
    let partial = model.join(format!("partial-{HEADING_WEIGHTS_FILE}"));
    trained.weights.save(&partial)?;
    std::fs::rename(&partial, &weights).map_err(|source| TrainError::Io { path: weights.clone(), source })?;
    checkpoint.heading = Some(trained.config);
    write_config(model, &checkpoint)?;
    Ok(HeadingReport {
        labeled_images: real.len(),
        synthetic: trained.validation,
        unlabeled: trained.unlabeled,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}
