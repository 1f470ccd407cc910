//! Training reports through the caller's sink, never prints, and stops when the
//! caller cancels, leaving no model folder.

use pr3_synth::{toy, Dataset, SynthConfig};
use pr3_train::{Ablation, CancelToken, Hooks, Preset, Progress, Stage, TrainConfig, TrainError, TrainEvent};
use std::sync::Mutex;

fn small_config() -> TrainConfig {
    let mut cfg = TrainConfig::preset(Preset::Quick, Ablation::default(), 4);
    cfg.net.input_width = 64;
    cfg.net.input_height = 48;
    cfg.synthesis = SynthConfig::extended(64, 48);
    cfg.epochs = 2;
    cfg.train_samples = 32;
    cfg.batch_size = 8;
    cfg.finetune_epochs = 1;
    cfg.finetune_samples = 16;
    cfg.val_samples = 8;
    cfg.workers = 1;
    cfg.heading = None;
    cfg
}

/// Records events in words, and cancels after `cancel_after` steps when set.
struct Recorder {
    events: Mutex<Vec<String>>,
    cancel: CancelToken,
    cancel_after: Option<u64>,
}

impl Progress for Recorder {
    fn report(&self, event: TrainEvent<'_>) {
        let mut events = self.events.lock().unwrap();
        let line = match event {
            TrainEvent::EpochStarted { stage, epoch, steps, .. } => format!("{} {epoch} start {steps}", stage.as_str()),
            TrainEvent::Step { stage, step, mean_loss, .. } => {
                assert!(mean_loss.is_finite());
                format!("{} step {step}", stage.as_str())
            }
            TrainEvent::EpochFinished { stage, epoch, .. } => format!("{} {epoch} done", stage.as_str()),
            TrainEvent::Validation(m) => format!("validation {}", m.n),
            TrainEvent::Calibrating { .. } => "calibrating".into(),
            TrainEvent::Labeling { .. } => "labeling".into(),
            TrainEvent::Note(_) => "note".into(),
        };
        events.push(line);
        let steps = events.iter().filter(|e| e.contains(" step ")).count() as u64;
        if self.cancel_after.is_some_and(|n| steps >= n) {
            self.cancel.cancel();
        }
    }
}

#[test]
fn every_stage_reports_its_epochs_and_steps_in_order() {
    let dir = tempfile::tempdir().unwrap();
    toy::write_toy_dataset(&dir.path().join("toy"), 4, 1, 2).unwrap();
    let dataset = Dataset::load(&dir.path().join("toy")).unwrap();
    let recorder = Recorder { events: Mutex::default(), cancel: CancelToken::new(), cancel_after: None };
    let hooks = Hooks { progress: &recorder, cancel: &recorder.cancel };
    pr3_train::train(&dataset, &small_config(), tch::Device::Cpu, &dir.path().join("model"), hooks).unwrap();
    let events = recorder.events.into_inner().unwrap();
    let supervised: Vec<&str> =
        events.iter().map(String::as_str).filter(|e| e.starts_with(Stage::Supervised.as_str())).collect();
    assert_eq!(
        supervised,
        [
            "train 0 start 4",
            "train step 1",
            "train step 2",
            "train step 3",
            "train step 4",
            "train 0 done",
            "train 1 start 4",
            "train step 1",
            "train step 2",
            "train step 3",
            "train step 4",
            "train 1 done"
        ]
    );
    let position = |prefix: &str| {
        events.iter().position(|e| e.starts_with(prefix)).unwrap_or_else(|| panic!("{prefix} in {events:?}"))
    };
    assert!(position("train 1 done") < position("fine-tune 0 start"));
    assert!(position("fine-tune 0 done") < position("validation 8"));
    assert!(position("validation") < position("calibrating"), "the parallax is fitted last");
    assert!(events.iter().any(|e| e == "note"), "the calibration's findings come as notes");
}

#[test]
fn a_cancelled_training_stops_and_writes_no_model() {
    let dir = tempfile::tempdir().unwrap();
    toy::write_toy_dataset(&dir.path().join("toy"), 4, 1, 2).unwrap();
    let dataset = Dataset::load(&dir.path().join("toy")).unwrap();
    let recorder = Recorder { events: Mutex::default(), cancel: CancelToken::new(), cancel_after: Some(3) };
    let hooks = Hooks { progress: &recorder, cancel: &recorder.cancel };
    let out = dir.path().join("model");
    let result = pr3_train::train(&dataset, &small_config(), tch::Device::Cpu, &out, hooks);
    assert!(matches!(result, Err(TrainError::Cancelled)), "{result:?}");
    assert!(!out.exists(), "no model folder after a cancelled training");
    let steps = recorder.events.into_inner().unwrap().iter().filter(|e| e.contains(" step ")).count();
    assert_eq!(steps, 3, "it stops at the next step");
}

#[test]
fn a_stopped_training_resumes_after_the_last_epoch_it_finished() {
    let dir = tempfile::tempdir().unwrap();
    toy::write_toy_dataset(&dir.path().join("toy"), 4, 1, 2).unwrap();
    let dataset = Dataset::load(&dir.path().join("toy")).unwrap();
    let (cfg, checkpoints, out) = (small_config(), dir.path().join("checkpoints"), dir.path().join("model"));
    // Stopped in the second epoch (its 4 steps make one epoch).
    let first = Recorder { events: Mutex::default(), cancel: CancelToken::new(), cancel_after: Some(6) };
    let hooks = Hooks { progress: &first, cancel: &first.cancel };
    let stopped = pr3_train::train_resumable(&dataset, &cfg, tch::Device::Cpu, &out, hooks, &checkpoints);
    assert!(matches!(stopped, Err(TrainError::Cancelled)), "{stopped:?}");
    let second = Recorder { events: Mutex::default(), cancel: CancelToken::new(), cancel_after: None };
    let hooks = Hooks { progress: &second, cancel: &second.cancel };
    let report = pr3_train::train_resumable(&dataset, &cfg, tch::Device::Cpu, &out, hooks, &checkpoints).unwrap();
    let events = second.events.into_inner().unwrap();
    let supervised: Vec<&str> = events.iter().map(String::as_str).filter(|e| e.starts_with("train")).collect();
    assert_eq!(supervised.first(), Some(&"train 1 start 4"), "epoch 0 is not trained again: {events:?}");
    assert_eq!((report.epoch_losses.len(), report.steps), (2, 8), "counters go on from the checkpoint");
    assert!(out.join("model.safetensors").is_file());

    // Another configuration does not resume from this state: it starts over.
    let other = TrainConfig { seed: 5, epochs: 1, ..cfg };
    let third = Recorder { events: Mutex::default(), cancel: CancelToken::new(), cancel_after: None };
    let hooks = Hooks { progress: &third, cancel: &third.cancel };
    pr3_train::train_resumable(&dataset, &other, tch::Device::Cpu, &dir.path().join("other"), hooks, &checkpoints)
        .unwrap();
    assert!(third.events.into_inner().unwrap().iter().any(|e| e == "train 0 start 4"));
}

#[test]
fn snapshots_hold_the_network_alone_after_each_epoch_when_asked_for_every_epoch() {
    let dir = tempfile::tempdir().unwrap();
    toy::write_toy_dataset(&dir.path().join("toy"), 4, 1, 2).unwrap();
    let dataset = Dataset::load(&dir.path().join("toy")).unwrap();
    let snapshots = pr3_train::Snapshots { dir: &dir.path().join("snapshots"), every: std::time::Duration::ZERO };
    let (cfg, out) = (small_config(), dir.path().join("model"));
    pr3_train::train_with_snapshots(&dataset, &cfg, tch::Device::Cpu, &out, pr3_train::silent(), snapshots).unwrap();
    let mut folders: Vec<_> = std::fs::read_dir(snapshots.dir).unwrap().map(|e| e.unwrap().path()).collect();
    folders.sort();
    assert_eq!(folders.len(), cfg.epochs, "one per supervised epoch: {folders:?}");
    let mut epochs_done = vec![];
    for folder in &folders {
        let (checkpoint, _, _) = pr3_net::load_checkpoint(folder, tch::Device::Cpu).unwrap();
        assert!(checkpoint.align.is_none(), "a snapshot is the network alone");
        let metrics: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(folder.join("metrics.json")).unwrap()).unwrap();
        epochs_done.push(metrics["epochs_done"].as_u64().unwrap());
        assert_eq!(metrics["steps"].as_u64().unwrap(), 4 * epochs_done.last().unwrap());
    }
    assert_eq!(epochs_done, [1, 2]);
    let final_model = pr3_net::checkpoint::read_checkpoint(&out).unwrap();
    assert!(final_model.align.is_some(), "the model itself still aligns");
}
