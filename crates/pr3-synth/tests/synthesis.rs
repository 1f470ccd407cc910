//! Label/pixel consistency of synthetic samples, determinism, and data set errors.

use pr3_synth::heatmap::find_peak;
use pr3_synth::{toy, Dataset, DatasetError, Split, SynthConfig, Synthesizer};
use std::path::Path;

fn toy_dataset(dir: &Path) -> Dataset {
    toy::write_toy_dataset(dir, 4, 4, 7).unwrap();
    Dataset::load(dir).unwrap()
}

fn mask_centroid(mask: &pr3_types::GrayFrame) -> (f64, f64) {
    let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
    for y in 0..mask.height {
        for x in 0..mask.width {
            let m = mask.at(x, y) as f64;
            s += m;
            su += m * (x as f64 + 0.5);
            sv += m * (y as f64 + 0.5);
        }
    }
    (su / s, sv / s)
}

#[test]
fn every_label_matches_its_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = toy_dataset(dir.path());
    let (w, h) = (96, 64);
    let mut cfg = SynthConfig::extended(w, h);
    // Keep the whole object inside the frame, so the centroid test is exact.
    cfg.center_u = (0.35, 0.65);
    cfg.center_v = (0.4, 0.6);
    let synth = Synthesizer::new(&dataset, cfg, 11);
    let annotated = synth.annotated_pose();
    // The toy mask's centroid sits a known offset from the reference point; it
    // must follow the similarity transform exactly.
    let reference = synth.sample(0);
    let (cu0, cv0) = mask_centroid(&reference.mask);
    let offset0 =
        rotate((cu0 - reference.pose.u, cv0 - reference.pose.v), -(reference.pose.theta_deg - annotated.theta_deg));
    for index in 1..40 {
        let s = synth.sample(index);
        assert_eq!(s.heatmaps.len(), 3);
        for (k, (hm, &(pu, pv))) in s.heatmaps.iter().zip(&s.points).enumerate() {
            if !(3.0..w as f64 - 3.0).contains(&pu) || !(3.0..h as f64 - 3.0).contains(&pv) {
                continue;
            }
            let peak = find_peak(hm, 3).unwrap();
            assert!(
                (peak.u - pu).abs() < 0.35 && (peak.v - pv).abs() < 0.35,
                "sample {index} heatmap {k}: peak ({:.2}, {:.2}) vs label ({pu:.2}, {pv:.2})",
                peak.u,
                peak.v
            );
        }
        assert!((s.points[0].0 - s.pose.u).abs() < 1e-9 && (s.points[0].1 - s.pose.v).abs() < 1e-9);
        let (cu, cv) = mask_centroid(&s.mask);
        let offset = rotate((cu - s.pose.u, cv - s.pose.v), -(s.pose.theta_deg - annotated.theta_deg));
        // Scale changes the offset length by at most 10 %; the direction must hold.
        let len0 = offset0.0.hypot(offset0.1);
        let err = (offset.0 - offset0.0 * offset.0.hypot(offset.1) / len0)
            .hypot(offset.1 - offset0.1 * offset.0.hypot(offset.1) / len0);
        assert!(err < 0.4, "sample {index}: mask centroid off by {err:.3} px from the label's prediction");
    }
}

/// Rotates a screen vector counter-clockwise on screen by `deg`.
fn rotate((x, y): (f64, f64), deg: f64) -> (f64, f64) {
    let (s, c) = deg.to_radians().sin_cos();
    (c * x + s * y, -s * x + c * y)
}

#[test]
fn samples_are_deterministic_per_seed_and_index() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = toy_dataset(dir.path());
    let a = Synthesizer::new(&dataset, SynthConfig::extended(64, 48), 5);
    let b = Synthesizer::new(&dataset, SynthConfig::extended(64, 48), 5);
    let c = Synthesizer::new(&dataset, SynthConfig::extended(64, 48), 6);
    assert_eq!(a.sample(3).image, b.sample(3).image);
    assert_ne!(a.sample(3).image, a.sample(4).image);
    assert_ne!(a.sample(3).image, c.sample(3).image);
    let streamed: Vec<_> = pr3_synth::SampleStream::start(std::sync::Arc::new(a), 10, 6, 3, 4).collect();
    assert_eq!(streamed.len(), 6);
    for (i, s) in streamed.iter().enumerate() {
        assert_eq!(s.image, b.sample(10 + i as u64).image, "stream order broken at {i}");
    }
}

fn expect_error(dir: &Path, needle: &str, file: &str) {
    match Dataset::load(dir) {
        Ok(_) => panic!("expected an error naming {file}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains(file) && msg.contains(needle), "unexpected message: {msg}");
            assert!(matches!(e, DatasetError::Invalid { .. } | DatasetError::Unreadable { .. }));
        }
    }
}

#[test]
fn bad_data_sets_are_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    toy::write_toy_dataset(dir.path(), 1, 1, 1).unwrap();
    let root = dir.path();
    let label = root.join("annotated/label.json");
    let good_label = std::fs::read_to_string(&label).unwrap();

    std::fs::write(&label, "{\"u\": 1, ").unwrap();
    expect_error(root, "does not parse", "label.json");
    std::fs::write(&label, r#"{"u": 10, "v": 10, "theta_deg": 0, "keypoints": [[500, 10]]}"#).unwrap();
    expect_error(root, "keypoint 0", "label.json");
    std::fs::write(&label, &good_label).unwrap();

    let mask = root.join("annotated/mask.png");
    image::GrayImage::new(10, 10).save(&mask).unwrap();
    expect_error(root, "mask is 10x10", "mask.png");
    image::GrayImage::new(toy::TOY_SIZE.0, toy::TOY_SIZE.1).save(&mask).unwrap();
    expect_error(root, "mask is empty", "mask.png");
    std::fs::write(&mask, b"not a png").unwrap();
    expect_error(root, "not a readable image", "mask.png");
    std::fs::remove_file(&mask).unwrap();
    expect_error(root, "not found", "mask.png");
}

#[test]
fn a_missing_data_set_or_split_is_named_before_any_file_in_it() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    let err = Dataset::labeled_split(&missing, Split::Test).unwrap_err().to_string();
    assert!(err.contains("nope") && err.contains("data set folder not found"), "{err}");
    toy::write_toy_dataset(dir.path(), 1, 1, 1).unwrap();
    let err = Dataset::labeled_split(dir.path(), Split::Val).unwrap_err().to_string();
    assert!(err.contains("this data set has no val/ split"), "{err}");
    assert_eq!(Dataset::labeled_split(dir.path(), Split::Test).unwrap().len(), 1);
}

#[test]
fn scene_heights_in_dataset_json_are_read_and_impossible_ones_refused() {
    let dir = tempfile::tempdir().unwrap();
    toy::write_toy_dataset(dir.path(), 1, 1, 1).unwrap();
    let root = dir.path();
    let meta_with = |object_height: f64, keypoint_z: f64| {
        serde_json::json!({
            "symmetry_order": 1,
            "keypoints": [{"name": "tip", "object_frame_m": [0.03, 0.0, keypoint_z]}, {"name": "unplaced"}],
            "camera": {"fx": 500.0, "fy": 500.0, "cx": 48.0, "cy": 32.0, "nominal_height_above_platform_m": 1.0},
            "conventions": {"reference_point_object_frame_m": [0.0, 0.0, 0.05]},
            "object": {"height_m": object_height},
        })
        .to_string()
    };
    let meta = |object_height: f64| meta_with(object_height, 0.01);
    std::fs::write(root.join("dataset.json"), meta(0.1)).unwrap();
    let dataset = Dataset::load(root).unwrap();
    assert_eq!((dataset.meta.object_height_m, dataset.meta.reference_height_m), (Some(0.1), Some(0.05)));
    assert_eq!(dataset.meta.keypoint_heights_m, vec![Some(0.01), None]);
    std::fs::write(root.join("dataset.json"), meta_with(0.1, 0.15)).unwrap();
    expect_error(root, "keypoint \"tip\" stands 0.15 m above the platform", "dataset.json");
    std::fs::write(root.join("dataset.json"), meta(0.02)).unwrap();
    expect_error(root, "is below its reference point (0.05 m)", "dataset.json");
    std::fs::write(root.join("dataset.json"), meta(1.2)).unwrap();
    expect_error(root, "below the camera", "dataset.json");
}

#[test]
fn a_symmetric_objects_keypoint_heatmaps_peak_at_every_turned_copy() {
    // The same toy, declared symmetric under a half turn: each keypoint is also
    // where the turned object would put it, so its heatmap has a peak there too,
    // and the reference point's has one.
    let dir = tempfile::tempdir().unwrap();
    toy::write_toy_dataset(dir.path(), 4, 4, 7).unwrap();
    let meta = dir.path().join("dataset.json");
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&meta).unwrap()).unwrap();
    json["symmetry_order"] = 2.into();
    std::fs::write(&meta, json.to_string()).unwrap();
    let dataset = Dataset::load(dir.path()).unwrap();
    assert_eq!(dataset.meta.symmetry_order, 2);
    let (w, h) = (96, 64);
    let mut cfg = SynthConfig::paper(w, h);
    cfg.center_u = (0.45, 0.55);
    cfg.center_v = (0.45, 0.55);
    let synth = Synthesizer::new(&dataset, cfg, 11);
    let value_near = |hm: &pr3_types::GrayFrame, (u, v): (f64, f64)| {
        let (x, y) = (u.floor().clamp(0.0, w as f64 - 1.0) as u32, v.floor().clamp(0.0, h as f64 - 1.0) as u32);
        hm.at(x, y)
    };
    for index in 0..5 {
        let s = synth.sample(index);
        let (u0, v0) = s.points[0];
        assert!(value_near(&s.heatmaps[0], (u0, v0)) > 0.7, "reference peak");
        for (k, (hm, &(u, v))) in s.heatmaps.iter().zip(&s.points).enumerate().skip(1) {
            let twin = (2.0 * u0 - u, 2.0 * v0 - v);
            assert!(value_near(hm, (u, v)) > 0.7, "sample {index} keypoint {k}: no peak at the keypoint");
            assert!(value_near(hm, twin) > 0.7, "sample {index} keypoint {k}: no peak at its half-turn copy {twin:?}");
        }
    }
}
