//! Training's progress on the terminal: a bar per epoch on a terminal; elsewhere
//! (CI, Kubernetes jobs, piped logs) a plain line every tenth of an epoch, so long
//! runs always show progress; the epochs' losses, the validation and the
//! calibration's findings as lines.

use indicatif::{ProgressBar, ProgressStyle};
use pr3_train::{Progress, TrainEvent};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::Instant;

/// The `pr3` CLI's [`Progress`] sink, on stderr.
pub struct TerminalProgress {
    lines: bool,
    epoch: Mutex<Option<(ProgressBar, Instant)>>,
}

impl TerminalProgress {
    pub fn new() -> Self {
        Self { lines: !std::io::stderr().is_terminal(), epoch: Mutex::new(None) }
    }
}

impl Progress for TerminalProgress {
    fn report(&self, event: TrainEvent<'_>) {
        let mut epoch_bar = self.epoch.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match event {
            TrainEvent::EpochStarted { stage, epoch, epochs, steps } => {
                let bar = if self.lines { ProgressBar::hidden() } else { ProgressBar::new(steps) };
                bar.set_style(
                    ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} eta {eta} {msg}")
                        .expect("valid template")
                        .progress_chars("=> "),
                );
                bar.set_prefix(format!("{} epoch {}/{epochs}", stage.as_str(), epoch + 1));
                *epoch_bar = Some((bar, Instant::now()));
            }
            TrainEvent::Step { stage, epoch, epochs, step, steps, mean_loss } => {
                let Some((bar, started)) = epoch_bar.as_ref() else { return };
                bar.inc(1);
                bar.set_message(format!("loss {mean_loss:.4}"));
                let tenth = (steps / 10).max(1);
                if self.lines && step.is_multiple_of(tenth) && step < steps {
                    let rate = step as f64 / started.elapsed().as_secs_f64();
                    eprintln!(
                        "{} epoch {}/{epochs}: step {step}/{steps} ({rate:.2} steps/s), loss {mean_loss:.4}",
                        stage.as_str(),
                        epoch + 1
                    );
                }
            }
            TrainEvent::EpochFinished { stage, epoch, epochs, mean_loss, elapsed_s } => {
                if let Some((bar, _)) = epoch_bar.take() {
                    bar.finish_and_clear();
                }
                eprintln!(
                    "{} epoch {}/{epochs}: loss {mean_loss:.4}, {elapsed_s:.0} s elapsed",
                    stage.as_str(),
                    epoch + 1
                );
            }
            TrainEvent::Validation(m) => eprintln!(
                "validation ({} synthetic samples): APE {:.2} px, AAE {:.2} deg, SR {:.1} %",
                m.n, m.ape, m.aae, m.sr
            ),
            TrainEvent::Calibrating { done, total } => {
                if (self.lines && done % (total / 10).max(1) == 0) || (!self.lines && done == total) {
                    eprintln!("parallax: first alignment {done}/{total} unlabeled images");
                }
            }
            TrainEvent::Labeling { done, total } => {
                if (self.lines && done % (total / 10).max(1) == 0) || (!self.lines && done == total) {
                    eprintln!("heading stage: labeled {done}/{total} unlabeled images by the model's alignment");
                }
            }
            TrainEvent::Note(text) => eprintln!("{text}"),
        }
    }
}
