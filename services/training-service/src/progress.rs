//! A running job's progress: training's events folded into one record that
//! WatchJob streams at every step and the database keeps every few seconds.

use pr3_train::{Progress, Stage, TrainEvent};
use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::time::Instant;

/// Where a job is, as stored in `progress_json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JobProgress {
    pub stage: String,
    /// 1-based.
    pub epoch: u32,
    pub epochs: u32,
    pub step: u64,
    pub steps: u64,
    pub mean_loss: f64,
    pub epoch_losses: Vec<f64>,
    pub elapsed_s: f64,
    /// 0 while unknown.
    pub eta_s: f64,
    pub note: String,
}

/// Metrics on the synthetic validation split, as stored in `validation_json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Validation {
    pub ape_px: f64,
    pub aae_deg: f64,
    pub sr_percent: f64,
}

/// Folds training events into a [`JobProgress`] and hands each new one to `publish`.
pub struct ProgressSink<F: Fn(&JobProgress) + Send + Sync> {
    started: Instant,
    /// Steps of both stages together, for the ETA.
    total_steps: u64,
    state: Mutex<(JobProgress, u64)>,
    publish: F,
}

impl<F: Fn(&JobProgress) + Send + Sync> ProgressSink<F> {
    pub fn new(total_steps: u64, publish: F) -> Self {
        Self { started: Instant::now(), total_steps, state: Mutex::new((JobProgress::default(), 0)), publish }
    }

    /// Sets the stage outside training's own events (validate, register).
    pub fn stage(&self, stage: &str) {
        let mut state = self.state.lock().expect("progress");
        state.0.stage = stage.into();
        state.0.elapsed_s = self.started.elapsed().as_secs_f64();
        (self.publish)(&state.0);
    }

    pub fn current(&self) -> JobProgress {
        self.state.lock().expect("progress").0.clone()
    }
}

impl<F: Fn(&JobProgress) + Send + Sync> Progress for ProgressSink<F> {
    fn report(&self, event: TrainEvent<'_>) {
        let mut state = self.state.lock().expect("progress");
        let (progress, done) = &mut *state;
        match event {
            TrainEvent::EpochStarted { stage, epoch, epochs, steps } => {
                progress.stage = stage.as_str().into();
                (progress.epoch, progress.epochs, progress.step, progress.steps) =
                    (epoch as u32 + 1, epochs as u32, 0, steps);
            }
            TrainEvent::Step { stage, step, mean_loss, .. } => {
                progress.stage = stage.as_str().into();
                (progress.step, progress.mean_loss) = (step, mean_loss);
                *done += 1;
            }
            TrainEvent::EpochFinished { stage, mean_loss, .. } => {
                if stage == Stage::Supervised {
                    progress.epoch_losses.push(mean_loss);
                }
            }
            TrainEvent::Validation(_) => progress.stage = "validate".into(),
            TrainEvent::Calibrating { .. } => progress.stage = "calibrate".into(),
            TrainEvent::Labeling { .. } => progress.stage = "label".into(),
            TrainEvent::Note(text) => progress.note = text.into(),
        }
        progress.elapsed_s = self.started.elapsed().as_secs_f64();
        // The steps are most of the time; what follows them (validation,
        // calibration) is not in the estimate.
        progress.eta_s = if *done > 0 && self.total_steps > 0 {
            progress.elapsed_s * (self.total_steps.saturating_sub(*done)) as f64 / *done as f64
        } else {
            0.0
        };
        (self.publish)(progress);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_fold_into_epochs_steps_losses_and_an_eta() {
        let seen = Mutex::new(Vec::new());
        let sink = ProgressSink::new(4, |p: &JobProgress| seen.lock().unwrap().push(p.clone()));
        let stage = Stage::Supervised;
        sink.report(TrainEvent::EpochStarted { stage, epoch: 0, epochs: 2, steps: 2 });
        sink.report(TrainEvent::Step { stage, epoch: 0, epochs: 2, step: 1, steps: 2, mean_loss: 3.0 });
        sink.report(TrainEvent::Step { stage, epoch: 0, epochs: 2, step: 2, steps: 2, mean_loss: 2.0 });
        sink.report(TrainEvent::EpochFinished { stage, epoch: 0, epochs: 2, mean_loss: 2.0, elapsed_s: 1.0 });
        let now = sink.current();
        assert_eq!((now.stage.as_str(), now.epoch, now.epochs, now.step, now.steps), ("train", 1, 2, 2, 2));
        assert_eq!(now.epoch_losses, [2.0]);
        // Half the steps done: as much time again is left.
        assert!((now.eta_s - now.elapsed_s).abs() < 1e-9, "{now:?}");
        assert_eq!(seen.lock().unwrap().len(), 4);
        sink.report(TrainEvent::Note("angle weight 0.3"));
        assert_eq!(sink.current().note, "angle weight 0.3");
    }
}
