//! The heading stage, trained for four hundred steps on the toy data set, must find
//! the toy arrow's axis and pull an off-centre window onto its reference point on
//! the toy's labeled test images, clearly better than an untrained one.
//!
//! The axis, not the full angle: the toy's head is a dark triangle barely darker
//! than its textured platform, and at the window's scale (its radius a third of
//! 48 px) a stage trained even for a thousand steps told head from tail on half
//! of its synthetic windows (45 % within 10° of the full angle, the rest near 180°). The
//! rendered objects' full angles are measured in bench/RESULTS.md.

use pr3_net::checkpoint::{read_checkpoint, HEADING_WEIGHTS_FILE};
use pr3_net::Heading;
use pr3_synth::{toy, Dataset, SynthConfig};
use pr3_train::{Ablation, HeadingTrainConfig, Preset, TrainConfig};
use pr3_types::{angle_error_deg, GrayFrame, ImagePose};
use std::path::Path;
use tch::Device;

fn config(heading_steps: usize) -> TrainConfig {
    let mut cfg = TrainConfig::preset(Preset::Quick, Ablation::default(), 5);
    cfg.net.input_width = 64;
    cfg.net.input_height = 48;
    cfg.synthesis = SynthConfig::extended(64, 48);
    // PR3Net untrained: only the stage is under test, started from the truth.
    cfg.epochs = 0;
    cfg.ssf = false;
    cfg.val_samples = 4;
    // Synthesis alone: the untrained network's alignment is no teacher for the
    // real windows (it takes the toy's ellipse body either way round).
    cfg.heading =
        Some(HeadingTrainConfig { steps: heading_steps, unlabeled_share: 0.0, ..HeadingTrainConfig::quick() });
    cfg
}

/// Mean axis error (the angle modulo 180°) and mean position error (native pixels) of the stage of
/// `model` on the test split of `data`, each window first cut `start_px` native
/// pixels right of and below the true reference point.
fn score(model: &Path, data: &Path, start_px: f64) -> (f64, f64) {
    let checkpoint = read_checkpoint(model).unwrap();
    let config = checkpoint.heading.expect("the model has a heading stage");
    let stage = Heading::load(&model.join(HEADING_WEIGHTS_FILE), &config, Device::Cpu).unwrap();
    let items = Dataset::test_split(data).unwrap();
    let (mut angle, mut position) = (0.0, 0.0);
    for item in &items {
        let image = image::open(&item.path).unwrap();
        let gray = GrayFrame::from_image(&image, config.source_width, config.source_height);
        let truth = item.pose;
        let start = ImagePose::new(truth.u + start_px, truth.v + start_px, 0.0);
        let found = stage.refine(&gray, (image.width(), image.height()), &start).unwrap();
        angle += angle_error_deg(found.theta_deg, truth.theta_deg, 2);
        position += (found.u - truth.u).hypot(found.v - truth.v);
    }
    (angle / items.len() as f64, position / items.len() as f64)
}

#[test]
fn a_short_training_finds_the_axis_and_the_position() {
    tch::set_num_threads(2);
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("toy");
    toy::write_toy_dataset(&data, 16, 24, 5).unwrap();
    let dataset = Dataset::load(&data).unwrap();
    let (untrained, trained) = (dir.path().join("untrained"), dir.path().join("trained"));
    pr3_train::train(&dataset, &config(0), Device::Cpu, &untrained, pr3_train::silent()).unwrap();
    let report = pr3_train::train(&dataset, &config(400), Device::Cpu, &trained, pr3_train::silent()).unwrap();
    let heading = report.heading.expect("the heading stage was scored");
    eprintln!("{heading:?}");
    assert!(trained.join(HEADING_WEIGHTS_FILE).is_file());

    // The toy arrow's radius is about 28 native px: start a third of it off.
    let start_px = 7.0;
    let (axis_before, position_before) = score(&untrained, &data, start_px);
    let (axis_after, position_after) = score(&trained, &data, start_px);
    eprintln!(
        "untrained axis {axis_before:.1}° {position_before:.2} px, trained {axis_after:.1}° {position_after:.2} px \
         (start {:.2} px)",
        start_px * 2f64.sqrt()
    );
    assert!(axis_after < 15.0 && axis_after < 0.3 * axis_before, "axis {axis_after:.1}° vs {axis_before:.1}°");
    assert!(position_after < 0.6 * start_px * 2f64.sqrt(), "position {position_after:.2} px");
}
