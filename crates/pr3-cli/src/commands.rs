//! The subcommands' bodies.

use crate::{DeviceArg, HeadArg, HeatmapLossArg, PresetArg, SynthesisArg};
use anyhow::{bail, Context, Result};
use clap::Args;
use pr3_align::{Acceptance, Doubt};
use pr3_net::Estimator;
use pr3_synth::dataset::read_image;
use pr3_synth::{Dataset, SynthConfig, Synthesizer};
use pr3_train::{evaluate_split, Ablation, EvalReport, TrainConfig};
use pr3_types::{PoseErrors, PoseMetrics};
use std::io::Write;
use std::path::{Path, PathBuf};

/// `pr3 train` arguments.
#[derive(Args)]
pub struct TrainArgs {
    /// Data set folder (annotated/, background.png, unlabeled/; test/ is never read).
    #[arg(long)]
    dataset: PathBuf,
    /// Model folder to write (replaced atomically when training succeeds).
    #[arg(long)]
    out: PathBuf,
    #[arg(long, value_enum, default_value = "quick")]
    preset: PresetArg,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Ablation: feed the plain image instead of the image-coordinate fusion.
    #[arg(long)]
    no_coord_maps: bool,
    /// Ablation: no auxiliary branch (implies the regression head).
    #[arg(long)]
    no_aux: bool,
    /// Ablation: sum the losses instead of the adaptive weighted loss.
    #[arg(long)]
    no_awl: bool,
    /// Ablation: no semi-supervised fine-tuning.
    #[arg(long)]
    no_ssf: bool,
    /// Ablation: the network's pose alone, no template alignment at inference.
    #[arg(long)]
    no_align: bool,
    /// Ablation: no parallax offset from the scene's heights in dataset.json.
    #[arg(long)]
    no_offset: bool,
    /// Train without the heading stage (the quick preset trains one: a second
    /// small network that looks at a window around the network's position at a
    /// fixed object size and gives the network's own angle, and a corrected position,
    /// where no template alignment follows, `pr3 eval --no-align`).
    #[arg(long, conflicts_with = "heading_steps")]
    no_heading: bool,
    /// The heading stage's training steps (batches of 32 windows; quick: 2000);
    /// with the paper preset, which has none, it adds one.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    heading_steps: Option<u64>,
    /// Template alignment: how much a point's weight follows how strongly it
    /// changes when the object turns (0-1). Default (quick): set from how nearly the
    /// annotated view matches itself turned (0 for the duck, 0.25 for the mug).
    #[arg(long, value_name = "W")]
    angle_weight: Option<f64>,
    /// Template alignment: decide the angle from the part of the view that breaks
    /// its silhouette's rotational symmetry (a mug's handle) rather than from the
    /// whole view. Default (quick): on where the view matches itself turned with a
    /// score of 0.7 or more (off for the duck, on for the mug). true/false, on/off.
    #[arg(long, value_parser = clap::builder::BoolishValueParser::new())]
    angle_from_part: Option<bool>,
    /// Override the preset's pose head.
    #[arg(long, value_enum)]
    head: Option<HeadArg>,
    /// Override the preset's synthesis.
    #[arg(long, value_enum)]
    synthesis: Option<SynthesisArg>,
    /// Override how the heatmaps are trained: `mse` draws the Gaussian (the paper's
    /// eq. 4), `softmax` makes each heatmap a distribution over its pixels
    /// (cross-entropy against the normalised Gaussian).
    #[arg(long, value_enum)]
    heatmap_loss: Option<HeatmapLossArg>,
    /// Override the network input size, as WIDTHxHEIGHT (for example 112x75).
    #[arg(long, value_parser = parse_size)]
    input: Option<(u32, u32)>,
    /// Override the supervised epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Override the fine-tuning epochs.
    #[arg(long)]
    finetune_epochs: Option<usize>,
    /// Override the synthetic samples per epoch.
    #[arg(long)]
    samples: Option<u64>,
    /// Also write the network alone as it stands during the supervised stage,
    /// after the first epoch ending past each multiple of this many seconds, as
    /// model folders OUT-snapshots/epochNNN-tSSSSSs (the network's accuracy against training
    /// time; `pr3 eval --no-align` scores one).
    #[arg(long, value_name = "SECONDS")]
    snapshot_every_s: Option<u64>,
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
}

/// Resolves the device, refusing CUDA when libtorch sees no GPU.
pub fn device(arg: DeviceArg) -> Result<tch::Device> {
    match arg {
        DeviceArg::Cpu => Ok(tch::Device::Cpu),
        DeviceArg::Cuda if tch::Cuda::is_available() => Ok(tch::Device::Cuda(0)),
        DeviceArg::Cuda => bail!("--device cuda: libtorch sees no CUDA device on this machine"),
    }
}

pub fn train(args: TrainArgs) -> Result<()> {
    let device = device(args.device)?;
    let ablation = Ablation {
        no_coord_maps: args.no_coord_maps,
        no_aux: args.no_aux,
        no_awl: args.no_awl,
        no_ssf: args.no_ssf,
        no_align: args.no_align,
        no_offset: args.no_offset,
    };
    let mut cfg = TrainConfig::preset(args.preset.into(), ablation, args.seed);
    if let Some(head) = args.head {
        if matches!(head, HeadArg::Heatmap) && args.no_aux {
            bail!("--head heatmap needs the auxiliary branch: drop --no-aux");
        }
        cfg.net.head = head.into();
    }
    if let Some((w, h)) = args.input {
        let augment = cfg.synthesis.augment.clone();
        cfg.net.input_width = w;
        cfg.net.input_height = h;
        cfg.synthesis = SynthConfig { augment, ..SynthConfig::paper(w, h) };
    }
    if let Some(loss) = args.heatmap_loss {
        cfg.net.heatmap_softmax = matches!(loss, HeatmapLossArg::Softmax);
    }
    if let Some(s) = args.synthesis {
        cfg.synthesis.augment = synthesis_for(s, &cfg).augment;
    }
    if let Some(w) = args.angle_weight {
        if !(0.0..=1.0).contains(&w) {
            bail!("--angle-weight {w}: must be between 0 and 1");
        }
        let Some(align) = cfg.align.as_mut() else {
            bail!("--angle-weight sets the template alignment, which this configuration does not use (--no-align or the paper preset)");
        };
        align.angle_weight = w;
        cfg.auto_angle_weight = false;
    }
    if let Some(on) = args.angle_from_part {
        if cfg.align.is_none() {
            bail!("--angle-from-part sets the template alignment, which this configuration does not use (--no-align or the paper preset)");
        }
        cfg.angle_from_part = Some(on);
    }
    cfg.epochs = args.epochs.unwrap_or(cfg.epochs);
    cfg.finetune_epochs = args.finetune_epochs.unwrap_or(cfg.finetune_epochs);
    cfg.train_samples = args.samples.unwrap_or(cfg.train_samples);
    if args.no_heading {
        cfg.heading = None;
    }
    if let Some(steps) = args.heading_steps {
        let stage = cfg.heading.take().unwrap_or_else(pr3_train::HeadingTrainConfig::quick);
        cfg.heading = Some(pr3_train::HeadingTrainConfig { steps: steps as usize, ..stage });
    }
    let dataset = Dataset::load(&args.dataset).context("cannot load the data set")?;
    eprintln!(
        "training {:?} preset on {} ({} unlabeled images), input {}x{}, head {:?}",
        cfg.preset,
        dataset.meta.name,
        dataset.unlabeled.len(),
        cfg.net.input_width,
        cfg.net.input_height,
        cfg.net.head
    );
    let progress = crate::progress::TerminalProgress::new();
    let cancel = pr3_train::CancelToken::new();
    let hooks = pr3_train::Hooks { progress: &progress, cancel: &cancel };
    let report = match args.snapshot_every_s {
        Some(every) => {
            let mut dir = args.out.clone().into_os_string();
            dir.push("-snapshots");
            let snapshots = pr3_train::Snapshots { dir: Path::new(&dir), every: std::time::Duration::from_secs(every) };
            pr3_train::train_with_snapshots(&dataset, &cfg, device, &args.out, hooks, snapshots)
        }
        None => pr3_train::train(&dataset, &cfg, device, &args.out, hooks),
    }
    .context("training failed")?;
    eprintln!(
        "wrote {} in {:.0} s (supervised {:.0} s, fine-tuning {:.0} s, waited {:.1} s for data)",
        args.out.display(),
        report.wall_time_s,
        report.supervised_s,
        report.finetune_s,
        report.data_wait_s
    );
    Ok(())
}

/// Parses WIDTHxHEIGHT.
fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let parsed = text.split_once(['x', 'X']).and_then(|(w, h)| Some((w.trim().parse().ok()?, h.trim().parse().ok()?)));
    match parsed {
        Some((w, h)) if w >= 32 && h >= 32 => Ok((w, h)),
        Some(_) => Err(format!("input size {text} is too small: at least 32x32")),
        None => Err(format!("input size {text:?} is not WIDTHxHEIGHT (for example 112x75)")),
    }
}

fn synthesis_for(s: SynthesisArg, cfg: &TrainConfig) -> SynthConfig {
    let (w, h) = (cfg.net.input_width, cfg.net.input_height);
    match s {
        SynthesisArg::Paper => SynthConfig::paper(w, h),
        SynthesisArg::Extended => SynthConfig::extended(w, h),
    }
}

/// How `pr3 eval` and `pr3 predict` run a model.
#[derive(clap::Args)]
pub struct InferenceArgs {
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
    /// libtorch's intra-op threads. At batch 1 the network is a small part of an
    /// image's time and a second libtorch thread spins on the core the template
    /// alignment's pool works on, so one is faster on 2 cores (bench/RESULTS.md);
    /// the pose service's `--torch-threads` has the same default for the same reason.
    #[arg(long, env = "PR3_TORCH_THREADS", default_value_t = 1,
          value_parser = clap::value_parser!(i32).range(1..))]
    torch_threads: i32,
    /// The network's pose alone: skip the model's template alignment.
    #[arg(long)]
    no_align: bool,
    /// With --no-align: PR3Net's pose alone, without the model's heading stage.
    #[arg(long, requires = "no_align")]
    no_heading: bool,
}

/// Loads a model folder, with its template alignment unless `--no-align`, and
/// gives libtorch the threads asked for.
fn load_estimator(model: &Path, args: &InferenceArgs) -> Result<Estimator> {
    tch::set_num_threads(args.torch_threads);
    let estimator = Estimator::load(model, device(args.device)?).context("cannot load the model")?;
    let estimator = if args.no_heading { estimator.without_heading() } else { estimator };
    Ok(if args.no_align { estimator.without_alignment() } else { estimator })
}

pub fn eval(
    model: &Path,
    dataset: &Path,
    split: pr3_synth::Split,
    json: bool,
    details: Option<&Path>,
    inference: &InferenceArgs,
) -> Result<()> {
    let estimator = load_estimator(model, inference)?;
    let report = evaluate_split(&estimator, dataset, split).context("evaluation failed")?;
    let m = report.metrics;
    if let Some(path) = details {
        let mut w = csv::Writer::from_path(path).with_context(|| format!("cannot write {}", path.display()))?;
        w.write_record([
            "file",
            "u",
            "v",
            "theta_deg",
            "pos_err_px448",
            "ang_err_deg",
            "success",
            "net_u",
            "net_v",
            "net_theta_deg",
            "align_score",
            "angle_margin",
            "part_score",
            "twin_margin",
            "position_margin",
            "scale",
            "bare_share",
            "doubt",
        ])?;
        for (item, est, e) in &report.items {
            let (p, n) = (est.pose, est.network);
            w.write_record([
                item.file.clone(),
                format!("{:.4}", p.u),
                format!("{:.4}", p.v),
                format!("{:.4}", p.theta_deg),
                format!("{:.3}", e.position_px),
                format!("{:.3}", e.angle_deg),
                (e.success() as u8).to_string(),
                format!("{:.4}", n.u),
                format!("{:.4}", n.v),
                format!("{:.4}", n.theta_deg),
                fixed4(est.alignment.map(|a| a.score)),
                fixed4(est.alignment.and_then(|a| a.angle_margin)),
                fixed4(est.alignment.and_then(|a| a.part_score)),
                fixed4(est.alignment.and_then(|a| a.twin_margin)),
                fixed4(est.alignment.and_then(|a| a.position_margin)),
                fixed4(est.alignment.and_then(|a| a.scale)),
                fixed4(est.alignment.and_then(|a| a.bare_share)),
                est.doubt.map(|d| d.as_str().to_owned()).unwrap_or_default(),
            ])?;
        }
        w.flush()?;
    }
    if json {
        let line = serde_json::json!({ "ape": m.ape, "aae": m.aae, "sr": m.sr, "n": m.n, "fps": report.fps });
        writeln!(std::io::stdout(), "{line}")?;
    } else {
        writeln!(std::io::stdout(),
            "n={}  APE={:.3} px  AAE={:.3} deg  SR={:.2} %  fps={:.1}  [448x300 scale, threshold 10 px / 10 deg, batch 1]",
            m.n, m.ape, m.aae, m.sr, report.fps
        )?;
        // Without the alignment there is nothing to judge a pose by.
        if let (false, Some(align)) = (inference.no_align, estimator.checkpoint().align) {
            print_acceptance(&report, &align.accept)?;
        }
    }
    Ok(())
}

/// How many poses the alignment's acceptance would refuse to act on, and the
/// metrics of the rest: what a cell that moves only on accepted poses would see.
fn print_acceptance(report: &EvalReport, accept: &Acceptance) -> std::io::Result<()> {
    let count = |d: Doubt| report.items.iter().filter(|(_, e, _)| e.doubt == Some(d)).count();
    let (low, unseen, ambiguous, twin, slid, bare) = (
        count(Doubt::LowScore),
        count(Doubt::AnglePartUnseen),
        count(Doubt::AmbiguousAngle),
        count(Doubt::HalfTurnTwin),
        count(Doubt::AmbiguousPosition),
        count(Doubt::BarePlatform),
    );
    let accepted: Vec<PoseErrors> =
        report.items.iter().filter(|(_, e, _)| e.doubt.is_none()).map(|(_, _, x)| *x).collect();
    let failures_refused = report.items.iter().filter(|(_, e, x)| e.doubt.is_some() && !x.success()).count();
    // The part's line only where a part decided the angle.
    let part = if report.items.iter().any(|(_, e, _)| e.alignment.is_some_and(|a| a.part_score.is_some())) {
        format!(", angle part's score < {:.2}: {unseen}", accept.min_part_score)
    } else {
        String::new()
    };
    // The half-turn twin's line only where it was measured.
    let twin = if report.items.iter().any(|(_, e, _)| e.alignment.is_some_and(|a| a.twin_margin.is_some())) {
        format!(", half-turn twin margin < {:.3}: {twin}", accept.min_twin_margin)
    } else {
        String::new()
    };
    // The bare platform's line only where the model has a background to tell it by.
    let bare = if report.items.iter().any(|(_, e, _)| e.alignment.is_some_and(|a| a.bare_share.is_some())) {
        format!(", on bare platform > {:.1} %: {bare}", 100.0 * accept.max_bare_share)
    } else {
        String::new()
    };
    write!(
        std::io::stdout(),
        "doubtful: {} of {} (score < {:.2}: {low}{part}, angle margin < {:.3}: {ambiguous}{twin}, \
         position margin < {:.3}: {slid}{bare}; {failures_refused} of them failures)",
        report.items.iter().filter(|(_, e, _)| e.doubt.is_some()).count(),
        report.items.len(),
        accept.min_score,
        accept.min_angle_margin,
        accept.min_position_margin,
    )?;
    match PoseMetrics::aggregate(&accepted) {
        Some(a) => writeln!(
            std::io::stdout(),
            "; the {} accepted: APE={:.3} px  AAE={:.3} deg  SR={:.2} %",
            a.n,
            a.ape,
            a.aae,
            a.sr
        )?,
        None => writeln!(std::io::stdout(), "; none accepted")?,
    }
    Ok(())
}

/// A value with four decimals, or nothing (a CSV cell).
fn fixed4(value: Option<f64>) -> String {
    value.map(|x| format!("{x:.4}")).unwrap_or_default()
}

pub fn predict(
    model: &Path,
    images: &[PathBuf],
    out: Option<&Path>,
    maps_dir: Option<&Path>,
    inference: &InferenceArgs,
) -> Result<()> {
    let estimator = load_estimator(model, inference)?;
    // Read everything first: a bad file fails the command before anything is written.
    let decoded = images.iter().map(|p| read_image(p)).collect::<Result<Vec<_>, _>>()?;
    let accept = estimator.checkpoint().align.map(|a| a.accept).unwrap_or_default();
    let mut text = String::from("file,u,v,theta_deg\n");
    for (path, image) in images.iter().zip(&decoded) {
        let estimate =
            estimator.estimate_one(image).with_context(|| format!("{}: estimation failed", path.display()))?;
        let pose = estimate.pose;
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if let (Some(doubt), Some(found)) = (estimate.doubt, estimate.alignment) {
            eprintln!("{}: {}", path.display(), doubt.explain(&found, &accept));
        }
        if name.contains([',', '"', '\n']) {
            bail!("{}: file name contains a character that CSV would have to quote", path.display());
        }
        text.push_str(&format!("{name},{:.4},{:.4},{:.4}\n", pose.u, pose.v, pose.theta_deg));
        if let (Some(dir), Some(maps)) = (maps_dir, estimator.maps(image)) {
            write_maps(dir, &name, &maps)?;
        }
    }
    match out {
        None => std::io::stdout().write_all(text.as_bytes())?,
        Some(path) => {
            // Temporary file then rename: never a half-written predictions file.
            let tmp = path.with_extension("csv.partial");
            std::fs::write(&tmp, &text).with_context(|| format!("cannot write {}", tmp.display()))?;
            std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(())
}

/// Re-fits a model's alignment parallax on a data set's unlabeled images (after a
/// camera move, say) and rewrites its config.json atomically.
pub fn calibrate(model: &Path, dataset: &Path, images: usize) -> Result<()> {
    if images == 0 {
        // Zero images fit nothing; without this the command rewrote the model and
        // said nothing.
        bail!("--images 0: the parallax is fitted on at least one unlabeled image");
    }
    let mut checkpoint = pr3_net::checkpoint::read_checkpoint(model).context("cannot load the model")?;
    let Some(align) = checkpoint.align else {
        bail!("{}: this model does not align a template (trained with --no-align)", model.display());
    };
    let dataset = Dataset::load(dataset).context("cannot load the data set")?;
    // The template alone: the network's weights play no part in the fit.
    let dir = model.join(pr3_net::checkpoint::TEMPLATE_DIR);
    let template = pr3_align::Template::load(&dir, checkpoint.net.symmetry_order, &align)
        .context("cannot load the model's template")?;
    let progress = crate::progress::TerminalProgress::new();
    let cancel = pr3_train::CancelToken::new();
    let hooks = pr3_train::Hooks { progress: &progress, cancel: &cancel };
    let (align, _) = pr3_train::calibrate::calibrate_parallax(hooks, &dataset, &template, &align, images, true)?;
    checkpoint.align = Some(align);
    pr3_net::checkpoint::write_config(model, &checkpoint).context("cannot rewrite the model config")?;
    Ok(())
}

pub fn heading(model: &Path, dataset: &Path, steps: usize, seed: u64) -> Result<()> {
    let dataset = Dataset::load(dataset).context("cannot load the data set")?;
    let (w, h) = dataset.native_size();
    let cfg = pr3_train::HeadingTrainConfig { steps, ..pr3_train::HeadingTrainConfig::quick() };
    let progress = crate::progress::TerminalProgress::new();
    let cancel = pr3_train::CancelToken::new();
    let hooks = pr3_train::Hooks { progress: &progress, cancel: &cancel };
    // The window synthesis takes the quick preset's nuisances; its size is the window's.
    let synthesis = SynthConfig::extended(w, h);
    let started = std::time::Instant::now();
    pr3_train::heading::add_heading(hooks, &dataset, model, &cfg, &synthesis, seed, 1, tch::Device::Cpu)?;
    eprintln!("wrote the heading stage into {} in {:.0} s", model.display(), started.elapsed().as_secs_f64());
    Ok(())
}

pub fn synth(
    dataset: &Path,
    out: &Path,
    n: u64,
    preset: PresetArg,
    synthesis: Option<SynthesisArg>,
    seed: u64,
    heading: bool,
) -> Result<()> {
    let cfg = TrainConfig::preset(preset.into(), Ablation::default(), seed);
    let synth_cfg = synthesis.map(|s| synthesis_for(s, &cfg)).unwrap_or_else(|| cfg.synthesis.clone());
    let dataset = Dataset::load(dataset).context("cannot load the data set")?;
    let synth = if heading {
        let stage = pr3_train::HeadingTrainConfig::quick();
        pr3_train::heading::window_synthesizer(&dataset, &stage, &synth_cfg, seed)?.1
    } else {
        Synthesizer::new(&dataset, synth_cfg, seed)
    };
    let samples: Vec<_> = (0..n).map(|i| (i, synth.sample(i))).collect();
    let written = pr3_synth::write::write_samples(out, samples.iter().map(|(i, s)| (*i, s)))
        .with_context(|| format!("cannot write samples to {}", out.display()))?;
    eprintln!("wrote {written} samples to {} (image, _mask, _overlay PNGs and labels.csv)", out.display());
    Ok(())
}

/// Writes the foreground map and each heatmap (min-max stretched) side by side.
fn write_maps(dir: &Path, name: &str, maps: &[pr3_types::GrayFrame]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let (w, h) = (maps[0].width, maps[0].height);
    let mut sheet = image::GrayImage::new(w * maps.len() as u32, h);
    for (k, map) in maps.iter().enumerate() {
        let (lo, hi) = map.data.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let span = (hi - lo).max(1e-6);
        for y in 0..h {
            for x in 0..w {
                let v = ((map.at(x, y) - lo) / span * 255.0) as u8;
                sheet.put_pixel(k as u32 * w + x, y, image::Luma([v]));
            }
        }
    }
    let stem = Path::new(name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let path = dir.join(format!("{stem}_maps.png"));
    sheet.save(&path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_size;

    #[test]
    fn input_sizes_parse_or_name_the_problem() {
        assert_eq!(parse_size("112x75"), Ok((112, 75)));
        assert_eq!(parse_size("448X300"), Ok((448, 300)));
        assert!(parse_size("16x16").unwrap_err().contains("too small"));
        assert!(parse_size("112,75").unwrap_err().contains("WIDTHxHEIGHT"));
    }
}
