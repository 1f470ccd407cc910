//! Which of a labeled split's failures are the search's and which the score's: for
//! every image the pipeline gets wrong, the template is aligned again in a small
//! window around the label (±6 px, ±4°, no whole-image search) and its score set
//! beside the score of the pose returned. Where the label's neighbourhood scores
//! higher, a wider or finer search would have found it (a search failure); where it
//! scores lower, the score itself prefers the wrong pose, and no search can help.
//! (The window's alignment still runs the slide and the asymmetric part's angle, so
//! the pose it ends at is printed too.)
//!
//! `cargo run -p pr3-cli --example failure_kind -- MODEL_DIR DATASET_DIR [val|test]`

use anyhow::{anyhow, bail, Context, Result};
use pr3_align::{align, AlignConfig, AngleSearch, Template};
use pr3_synth::dataset::read_image;
use pr3_synth::Split;
use pr3_train::evaluate_split;
use pr3_types::PoseErrors;
use std::path::PathBuf;
use std::process::ExitCode;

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
    let [model, dataset, rest @ ..] = args.as_slice() else {
        return Err(anyhow!("usage: failure_kind MODEL_DIR DATASET_DIR [val|test]"));
    };
    let split = match rest.first().map(String::as_str) {
        None | Some("val") => Split::Val,
        Some("test") => Split::Test,
        Some(other) => bail!("split {other:?}: val or test"),
    };
    let model = PathBuf::from(model);
    let estimator = pr3_net::Estimator::load(&model, tch::Device::Cpu).context("loading the model")?;
    let checkpoint = estimator.checkpoint();
    let cfg = checkpoint.align.ok_or_else(|| anyhow!("{}: the model does not align", model.display()))?;
    let symmetry = checkpoint.net.symmetry_order;
    let template = Template::load(&model.join(pr3_net::checkpoint::TEMPLATE_DIR), symmetry, &cfg)?;
    let near = AlignConfig {
        search_radius_px: 6.0,
        angles: AngleSearch::Around { half_range_deg: 4.0 },
        global_below: None,
        ..cfg
    };
    // The pipeline's poses and errors exactly as `pr3 eval` has them.
    let report = evaluate_split(&estimator, &PathBuf::from(dataset), split)?;
    println!("file,found_score,label_score,kind,found_px,found_deg,label_window_px,label_window_deg");
    for (item, estimate, found) in report.items.iter().filter(|(_, _, errors)| !errors.success()) {
        let image = read_image(&item.path)?;
        let size = (image.width(), image.height());
        let found_score = estimate.alignment.map_or(f64::NAN, |a| a.score);
        let at_label = align(&template, &image.to_rgb8(), &item.pose, &near);
        let window = PoseErrors::measure(&at_label.pose, &item.pose, size, symmetry);
        let kind = if at_label.score > found_score { "search" } else { "score" };
        println!(
            "{},{found_score:.4},{:.4},{kind},{:.2},{:.2},{:.2},{:.2}",
            item.file, at_label.score, found.position_px, found.angle_deg, window.position_px, window.angle_deg
        );
    }
    Ok(())
}
