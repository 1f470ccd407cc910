//! The template alignment alone, timed: what `pr3 eval` spends after the network,
//! without the network, the image's preparation or file decoding beside it, so that
//! a change to the alignment is measured on its own work.
//!
//! `cargo run --release -p pr3-cli --example align_timing -- MODEL_DIR DATASET_DIR [val|test] [PASSES]`
//!
//! Every image of the split is prepared and its network pose found first (as
//! `pr3 eval` does, untimed); then the model's aligner runs on each in turn, PASSES
//! times (default 5). It prints the least mean time per image over the passes (this
//! VM's repeats vary by a quarter; the least is the steadiest figure) and a checksum
//! of the poses and scores, which a change that should move no pose keeps.
//! `RAYON_NUM_THREADS=1` measures the work rather than the two cores' wall time.

use anyhow::{anyhow, bail, Context, Result};
use pr3_net::Model;
use pr3_synth::dataset::read_image;
use pr3_synth::{Dataset, Split};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The cause chain on one line, as `pr3` prints it, not a backtrace.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model_dir, dataset, rest @ ..] = args.as_slice() else {
        bail!("usage: align_timing MODEL_DIR DATASET_DIR [val|test] [PASSES]");
    };
    let split = match rest.first().map(String::as_str) {
        None | Some("val") => Split::Val,
        Some("test") => Split::Test,
        Some(other) => bail!("split {other:?}: val or test"),
    };
    let passes: usize = match rest.get(1) {
        Some(p) => p.parse().ok().filter(|&n| n > 0).ok_or_else(|| anyhow!("PASSES {p:?}: a whole number above 0"))?,
        None => 5,
    };
    let model = Model::load(Path::new(model_dir), tch::Device::Cpu).context("loading the model")?;
    let aligner = model.aligner.as_ref().ok_or_else(|| anyhow!("{model_dir}: the model does not align"))?;
    let mut prepared = Vec::new();
    for item in Dataset::labeled_split(Path::new(dataset), split)? {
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
