//! A tiny end-to-end training on a generated data set must beat an untrained model
//! by a clear margin on that data set's labeled test split.

use pr3_net::Estimator;
use pr3_synth::{toy, Dataset, SynthConfig};
use pr3_train::{evaluate_test_split, Ablation, Preset, TrainConfig};
use tch::Device;

fn tiny_config(epochs: usize) -> TrainConfig {
    let mut cfg = TrainConfig::preset(Preset::Quick, Ablation::default(), 3);
    let (w, h) = (96, 64);
    cfg.net.input_width = w;
    cfg.net.input_height = h;
    cfg.net.encoder_widths = [8, 16, 16, 32, 32];
    cfg.net.decoder_widths = [16, 16, 8, 8];
    cfg.net.regression_widths = [32, 32, 64, 64];
    cfg.net.fc_hidden = [64, 32];
    cfg.synthesis = SynthConfig::extended(w, h);
    cfg.train_samples = 512;
    cfg.val_samples = 32;
    cfg.epochs = epochs;
    cfg.finetune_epochs = 1;
    cfg.finetune_samples = 64;
    cfg.batch_size = 8;
    cfg.learning_rate = 2e-3;
    cfg.heading = None;
    cfg.workers = 1;
    cfg.net.head = pr3_net::PoseHead::Regression;
    cfg
}

#[test]
fn short_training_beats_an_untrained_model() {
    tch::set_num_threads(2);
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("toy");
    toy::write_toy_dataset(&data, 16, 24, 5).unwrap();
    let dataset = Dataset::load(&data).unwrap();

    let untrained_dir = dir.path().join("untrained");
    let mut untrained_cfg = tiny_config(0);
    untrained_cfg.ssf = false;
    pr3_train::train(&dataset, &untrained_cfg, Device::Cpu, &untrained_dir, pr3_train::silent()).unwrap();
    let trained_dir = dir.path().join("trained");
    // 8 epochs, not 4: libtorch's CPU kernels differ between processors, and on an
    // AMD EPYC VM 4 epochs reached only APE 70 against 96 untrained (8: 31.8).
    let report = pr3_train::train(&dataset, &tiny_config(8), Device::Cpu, &trained_dir, pr3_train::silent()).unwrap();
    assert!(report.last_finetune_loss.is_some(), "fine-tuning ran");
    for file in [
        "config.json",
        "model.safetensors",
        "metrics.json",
        "template/image.png",
        "template/mask.png",
        "template/background.png",
    ] {
        assert!(trained_dir.join(file).is_file(), "{file} written");
    }

    // The network alone first: alignment would hide what training taught it.
    let score = |model: &std::path::Path| {
        let estimator = Estimator::load(model, Device::Cpu).unwrap().without_alignment();
        evaluate_test_split(&estimator, &data).unwrap().metrics
    };
    let before = score(&untrained_dir);
    let after = score(&trained_dir);
    eprintln!("untrained {before:?}\ntrained   {after:?}");
    // A few hundred steps teach the position; the angle of the flatten-and-FC
    // regression needs far longer (see bench/RESULTS.md), so only position and the
    // training loss are held to a margin here.
    assert!(after.ape < 0.6 * before.ape, "APE {:.2} not clearly below untrained {:.2}", after.ape, before.ape);
    let (first, last) = (report.epoch_losses[0], *report.epoch_losses.last().unwrap());
    assert!(last < 0.85 * first, "supervised loss did not fall: {first:.2} -> {last:.2}");

    // With the model's template aligned at the network's estimate the position is
    // sub-pixel. (Not the angle: the toy arrow's faint head leaves it nearly 180°
    // ambiguous; the rendered data sets measure it, see bench/RESULTS.md.)
    let aligned = evaluate_test_split(&Estimator::load(&trained_dir, Device::Cpu).unwrap(), &data).unwrap();
    eprintln!("aligned   {:?}", aligned.metrics);
    assert!(aligned.items.iter().all(|(_, e, _)| e.alignment.is_some()), "alignment ran on every image");
    assert!(
        aligned.metrics.ape < 1.0 && aligned.metrics.ape < 0.5 * after.ape,
        "alignment did not fix the position: {:?} vs network {after:?}",
        aligned.metrics
    );
}
