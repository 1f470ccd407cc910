//! Branch output shapes, and the save/load round trip with refusal of mismatched files.

use pr3_net::checkpoint::{load_checkpoint, save_checkpoint, Checkpoint, WEIGHTS_FILE};
use pr3_net::{Estimator, NetConfig, NetError, PoseHead, Pr3Net};
use rand::{rngs::StdRng, Rng, SeedableRng};
use tch::{nn, Device, Kind, Tensor};

fn config(width: u32, height: u32) -> NetConfig {
    NetConfig {
        input_width: width,
        input_height: height,
        encoder_widths: [4, 8, 8, 16, 16],
        decoder_widths: [8, 8, 4, 4],
        regression_widths: [16, 16, 32, 32],
        fc_hidden: [32, 16],
        coord_maps: true,
        auxiliary: true,
        heatmaps: 3,
        head: PoseHead::Heatmap,
        symmetry_order: 1,
        keypoint_offsets_deg: vec![10.0, 170.0],
        keypoint_distances_px: vec![12.0, 9.0],
        heatmap_softmax: false,
    }
}

#[test]
fn branches_produce_pose_and_full_resolution_maps() {
    // 75×112 does not divide by 16: skips are matched by up-sampling to their size.
    let cfg = config(112, 75);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Pr3Net::new(&vs.root(), &cfg);
    let x = Tensor::rand([2, 1, 75, 112], (Kind::Float, Device::Cpu));
    let out = net.forward(&x, true, true);
    assert_eq!(out.pose.size(), vec![2, 3]);
    assert_eq!(out.maps.as_ref().unwrap().size(), vec![2, 4, 75, 112]);
    let mask = out.maps.unwrap().narrow(1, 0, 1);
    assert!(mask.min().double_value(&[]) >= 0.0 && mask.max().double_value(&[]) <= 1.0);
    assert!(net.forward(&x, false, false).maps.is_none());
    assert_eq!(cfg.regression_output_size(), (1, 1));
    let plain = NetConfig { coord_maps: false, auxiliary: false, head: PoseHead::Regression, ..cfg };
    let vs2 = nn::VarStore::new(Device::Cpu);
    let net2 = Pr3Net::new(&vs2.root(), &plain);
    assert_eq!(net2.forward(&x, false, true).pose.size(), vec![2, 3]);
    assert!(vs2.variables().len() < vs.variables().len(), "ablation must drop the auxiliary branch");
}

#[test]
fn spatial_softmax_heatmaps_read_as_distributions_and_the_foreground_as_it_is() {
    let cfg = NetConfig { heatmap_softmax: true, ..config(64, 48) };
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Pr3Net::new(&vs.root(), &cfg);
    let x = Tensor::rand([2, 1, 48, 64], (Kind::Float, Device::Cpu));
    let maps = net.forward(&x, false, true).maps.unwrap();
    let read = net.readable_maps(&maps);
    assert_eq!(read.size(), maps.size());
    assert!(read.narrow(1, 0, 1).allclose(&maps.narrow(1, 0, 1), 0.0, 0.0, false), "foreground untouched");
    let mass = read.narrow(1, 1, 3).sum_dim_intlist([2, 3].as_slice(), false, Kind::Float);
    assert!(mass.allclose(&Tensor::ones([2, 3], (Kind::Float, Device::Cpu)), 1e-5, 1e-5, false), "{mass}");
    assert!(read.narrow(1, 1, 3).min().double_value(&[]) > 0.0);
    // The MSE heatmaps are read as they come out.
    let plain = Pr3Net::new(&nn::VarStore::new(Device::Cpu).root(), &config(64, 48));
    let maps = plain.forward(&x, false, true).maps.unwrap();
    assert!(plain.readable_maps(&maps).allclose(&maps, 0.0, 0.0, false));
}

#[test]
fn checkpoint_round_trip_and_refusals() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(64, 48);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Pr3Net::new(&vs.root(), &cfg);
    let x = Tensor::rand([1, 1, 48, 64], (Kind::Float, Device::Cpu));
    let before = net.forward(&x, false, true);
    save_checkpoint(dir.path(), &Checkpoint::new(cfg.clone(), "toy".into(), (128, 96)), &vs).unwrap();

    let (ck, _vs, loaded) = load_checkpoint(dir.path(), Device::Cpu).unwrap();
    assert_eq!(ck.net, cfg);
    assert_eq!(ck.native_size, (128, 96));
    let after = loaded.forward(&x, false, true);
    assert!(before.pose.allclose(&after.pose, 1e-6, 1e-6, false));
    assert!(before.maps.unwrap().allclose(&after.maps.unwrap(), 1e-6, 1e-6, false));

    // Weights made for another input size: the fully connected layer differs.
    let other = tempfile::tempdir().unwrap();
    let cfg_big = config(448, 300);
    let vs_big = nn::VarStore::new(Device::Cpu);
    let _ = Pr3Net::new(&vs_big.root(), &cfg_big);
    save_checkpoint(other.path(), &Checkpoint::new(cfg_big, "toy".into(), (128, 96)), &vs_big).unwrap();
    std::fs::copy(other.path().join(WEIGHTS_FILE), dir.path().join(WEIGHTS_FILE)).unwrap();
    let err = load_checkpoint(dir.path(), Device::Cpu).expect_err("load must fail");
    assert!(matches!(err, NetError::Mismatch { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("regression.fc1.weight") && msg.contains("input size"), "{msg}");

    // Weights of another architecture (no coordinate maps: 1 input channel).
    let vs_plain = nn::VarStore::new(Device::Cpu);
    let _ = Pr3Net::new(&vs_plain.root(), &NetConfig { coord_maps: false, ..cfg.clone() });
    vs_plain.save(dir.path().join(WEIGHTS_FILE)).unwrap();
    let msg = load_checkpoint(dir.path(), Device::Cpu).expect_err("load must fail").to_string();
    assert!(msg.contains("encoder.block1.conv1.conv.weight") && msg.contains("[4, 1, 3, 3]"), "{msg}");

    // Garbage and missing files.
    std::fs::write(dir.path().join(WEIGHTS_FILE), b"garbage").unwrap();
    let msg = load_checkpoint(dir.path(), Device::Cpu).expect_err("load must fail").to_string();
    assert!(msg.contains("not a safetensors file"), "{msg}");
    std::fs::write(dir.path().join("config.json"), b"{}").unwrap();
    let msg = load_checkpoint(dir.path(), Device::Cpu).expect_err("load must fail").to_string();
    assert!(msg.contains("config.json") && msg.contains("not a PR3Net model config"), "{msg}");
    let msg = load_checkpoint(&dir.path().join("nope"), Device::Cpu).expect_err("load must fail").to_string();
    assert!(msg.contains("model folder not found"), "{msg}");
}

#[test]
fn a_model_that_aligns_needs_its_template() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(64, 48);
    let vs = nn::VarStore::new(Device::Cpu);
    let _ = Pr3Net::new(&vs.root(), &cfg);
    let checkpoint = Checkpoint::new(cfg, "toy".into(), (128, 96));
    assert!(checkpoint.align.is_some(), "models align by default");
    save_checkpoint(dir.path(), &checkpoint, &vs).unwrap();
    let msg = Estimator::load(dir.path(), Device::Cpu).err().expect("load must fail").to_string();
    assert!(msg.contains("template") && msg.contains("image.png"), "{msg}");

    // Without alignment in its config the same folder loads and estimates.
    save_checkpoint(dir.path(), &Checkpoint { align: None, ..checkpoint }, &vs).unwrap();
    let estimator = Estimator::load(dir.path(), Device::Cpu).unwrap();
    assert!(!estimator.aligns());
    let image = image::DynamicImage::new_rgb8(128, 96);
    let estimate = estimator.estimate_one(&image).unwrap();
    assert_eq!(estimate.pose, estimate.network);
    assert!(estimate.alignment.is_none());
}

/// `pr3 calibrate` reads a model's config.json and writes it back with the parallax
/// changed: every other number must come back to the bit, or each rewrite would
/// move a model's settings a little (serde_json parses floats exactly only with
/// its `float_roundtrip` feature).
#[test]
fn a_config_read_and_written_again_keeps_every_float_to_the_bit() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(64, 48);
    // Values of every magnitude the config holds, from a seeded generator.
    let mut rng = StdRng::seed_from_u64(7);
    cfg.keypoint_offsets_deg = (0..2000).map(|_| rng.gen::<f64>() * 360.0).collect();
    cfg.keypoint_distances_px = (0..2000).map(|i| rng.gen::<f64>() * 10f64.powi(i % 12 - 6)).collect();
    cfg.heatmaps = 2001; // the reference point, then one per keypoint
    let checkpoint = Checkpoint::new(cfg.clone(), "toy".into(), (128, 96));
    pr3_net::checkpoint::write_config(dir.path(), &checkpoint).unwrap();
    let read = pr3_net::checkpoint::read_checkpoint(dir.path()).unwrap();
    let (written, read) = (cfg.keypoint_offsets_deg.iter().chain(&cfg.keypoint_distances_px), read.net);
    let changed = written
        .zip(read.keypoint_offsets_deg.iter().chain(&read.keypoint_distances_px))
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(changed, 0, "{changed} of 4000 floats changed in a write and a read");
}
