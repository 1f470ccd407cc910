//! `pr3 bench`: synthesis throughput, and inference GFLOP/s against the machine's
//! measured matrix-multiply GFLOP/s.

use crate::{DeviceArg, PresetArg};
use anyhow::{Context, Result};
use clap::Args;
use pr3_net::infer::estimate_input_frame;
use pr3_net::Pr3Net;
use pr3_synth::{Dataset, SampleStream, Synthesizer};
use pr3_train::{Ablation, TrainConfig};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;
use tch::{Kind, Tensor};

#[derive(Args)]
pub struct BenchArgs {
    /// Data set folder (for synthesis).
    #[arg(long)]
    dataset: PathBuf,
    /// Model folder (for inference); without it only synthesis is measured.
    #[arg(long)]
    model: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "quick")]
    preset: PresetArg,
    /// Synthetic samples to time.
    #[arg(long, default_value_t = 400)]
    samples: u64,
    #[arg(long, value_enum, default_value = "cpu")]
    device: DeviceArg,
}

pub fn run(args: BenchArgs) -> Result<()> {
    let cfg = TrainConfig::preset(args.preset.into(), Ablation::default(), 0);
    let dataset = Dataset::load(&args.dataset).context("cannot load the data set")?;
    let synth = Arc::new(Synthesizer::new(&dataset, cfg.synthesis.clone(), 0));
    for workers in [1usize, 2] {
        let started = Instant::now();
        let n = SampleStream::start(Arc::clone(&synth), 0, args.samples, workers, 64).count();
        let rate = n as f64 / started.elapsed().as_secs_f64();
        writeln!(
            std::io::stdout(),
            "synthesis: {rate:.0} samples/s with {workers} worker(s) at {}x{}",
            cfg.synthesis.width,
            cfg.synthesis.height
        )?;
    }
    let device = crate::commands::device(args.device)?;
    let matmul = matmul_gflops(device);
    writeln!(std::io::stdout(), "matmul: {matmul:.1} GFLOP/s (fp32 1024x1024, {} threads)", tch::get_num_threads())?;
    if let Some(model) = args.model {
        let (checkpoint, vs, net) = pr3_net::load_checkpoint(&model, device).context("cannot load the model")?;
        let flops = forward_flops(&net);
        let input = Tensor::rand(
            [1, 1, checkpoint.net.input_height as i64, checkpoint.net.input_width as i64],
            (Kind::Float, device),
        );
        estimate_input_frame(&net, &input)?;
        let runs = 50;
        let started = Instant::now();
        for _ in 0..runs {
            estimate_input_frame(&net, &input)?;
        }
        let per = started.elapsed().as_secs_f64() / runs as f64;
        writeln!(
            std::io::stdout(),
            "inference: {:.1} fps, {:.3} GFLOP per image, {:.1} GFLOP/s = {:.0} % of matmul",
            1.0 / per,
            flops / 1e9,
            flops / per / 1e9,
            100.0 * flops / per / 1e9 / matmul
        )?;
        drop(vs);
    }
    Ok(())
}

/// fp32 matrix-multiply throughput of libtorch on this device.
fn matmul_gflops(device: tch::Device) -> f64 {
    let n = 1024i64;
    let a = Tensor::rand([n, n], (Kind::Float, device));
    let b = Tensor::rand([n, n], (Kind::Float, device));
    let _ = a.matmul(&b);
    let runs = 20;
    let started = Instant::now();
    for _ in 0..runs {
        let _ = a.matmul(&b).sum(Kind::Float).double_value(&[]);
    }
    2.0 * (n * n * n) as f64 * runs as f64 / started.elapsed().as_secs_f64() / 1e9
}

/// Multiply-add FLOPs (×2) of the convolutions and linear layers that inference
/// runs, counted from the architecture (batch norm, pooling and activations are
/// left out: they are a small share and not matrix work).
fn forward_flops(net: &Pr3Net) -> f64 {
    let c = net.config();
    let (mut h, mut w) = (c.input_height as f64, c.input_width as f64);
    let conv = |h: f64, w: f64, cin: i64, cout: i64| 2.0 * 9.0 * h * w * cin as f64 * cout as f64;
    let mut total = 0.0;
    let mut cin = c.input_channels();
    let mut sizes = vec![];
    for (i, &width) in c.encoder_widths.iter().enumerate() {
        if i > 0 {
            h = (h / 2.0).floor();
            w = (w / 2.0).floor();
        }
        total += conv(h, w, cin, width) + conv(h, w, width, width);
        sizes.push((h, w));
        cin = width;
    }
    let head_heatmap = c.head == pr3_net::PoseHead::Heatmap;
    let (mut rh, mut rw) = (h, w);
    for &width in &c.regression_widths {
        rh = ((rh - 1.0) / 2.0).floor() + 1.0;
        rw = ((rw - 1.0) / 2.0).floor() + 1.0;
        total += conv(rh, rw, cin, width);
        cin = width;
    }
    let flat = (c.regression_widths[3] as f64) * rh * rw;
    total +=
        2.0 * (flat * c.fc_hidden[0] as f64 + (c.fc_hidden[0] * c.fc_hidden[1]) as f64 + c.fc_hidden[1] as f64 * 3.0);
    if head_heatmap {
        let mut input = c.encoder_widths[4];
        for k in 0..4 {
            let (skip, width) = (c.encoder_widths[3 - k], c.decoder_widths[k]);
            let (sh, sw) = sizes[3 - k];
            total += conv(sh, sw, input + skip, width) + 2.0 * conv(sh, sw, width, width);
            input = width;
        }
        let (sh, sw) = sizes[0];
        total += conv(sh, sw, c.decoder_widths[3], 1 + c.heatmaps as i64);
    }
    total
}
