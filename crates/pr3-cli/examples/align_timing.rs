//! The template alignment alone, timed: what `pr3 eval` spends after the network,
//! without the network, the image's preparation or file decoding beside it, so that
//! a change to the alignment is measured on its own work.
//!
//! `cargo run --release -p pr3-cli --example align_timing -- MODEL_DIR DATASET_DIR [--split val|test] [--passes N]`
//!
//! Every image of the split is prepared and its network pose found first (as
//! `pr3 eval` does, untimed); then the model's aligner runs on each in turn, `--passes`
//! times (default 5). It prints the least mean time per image over the passes (this
//! VM's repeats vary by a quarter; the least is the steadiest figure) and a checksum
//! of the poses and scores, which a change that should move no pose keeps.
//! `RAYON_NUM_THREADS=1` measures the work rather than the two cores' wall time.

use anyhow::{anyhow, Context, Result};
use clap::{Parser, ValueEnum};
use pr3_net::Model;
use pr3_synth::dataset::read_image;
use pr3_synth::{Dataset, Split};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser)]
#[command(about = "Time the template alignment alone on a labeled split, at the network's poses")]
struct Args {
    /// Model folder (`pr3 train --out`), one that aligns.
    model_dir: PathBuf,
    /// Data set folder with `val/` and `test/`.
    dataset: PathBuf,
    #[arg(long, value_enum, default_value = "val")]
    split: SplitArg,
    /// Passes over the split; the least mean time per image is printed.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..))]
    passes: u32,
}

#[derive(Clone, Copy, ValueEnum)]
enum SplitArg {
    Val,
    Test,
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The cause chain on one line, as `pr3` prints it, not a backtrace.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<()> {
    let split = match args.split {
        SplitArg::Val => Split::Val,
        SplitArg::Test => Split::Test,
    };
    let passes = args.passes;
    let model = Model::load(&args.model_dir, tch::Device::Cpu).context("loading the model")?;
    let aligner =
        model.aligner.as_ref().ok_or_else(|| anyhow!("{}: the model does not align", args.model_dir.display()))?;
    let mut prepared = Vec::new();
    for item in Dataset::labeled_split(&args.dataset, split)? {
        let image = read_image(&item.path)?;
        let prior = model.network.pose(&image).with_context(|| format!("the network on {}", item.path.display()))?;
        prepared.push((aligner.prepare(&image), prior));
    }

    let (mut least, mut checksum) = (f64::MAX, 0.0);
    for _ in 0..passes {
        let started = Instant::now();
        checksum = 0.0;
        for (image, prior) in &prepared {
            let found = aligner.estimate_prepared(image, *prior);
            checksum += found.pose.u + found.pose.v + found.pose.theta_deg + found.alignment.map_or(0.0, |a| a.score);
        }
        least = least.min(started.elapsed().as_secs_f64() * 1e3 / prepared.len() as f64);
    }
    println!(
        "alignment: {least:.3} ms per image (least of {passes} passes over {} images), poses' checksum {checksum:.9}",
        prepared.len()
    );
    Ok(())
}
