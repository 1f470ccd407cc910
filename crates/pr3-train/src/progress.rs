//! Progress display: a bar on a terminal; elsewhere (CI, Kubernetes jobs, piped
//! logs) a plain line every tenth of an epoch, so long runs always show progress.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::time::Instant;

/// Progress of one epoch.
pub struct EpochProgress {
    bar: ProgressBar,
    label: String,
    steps: u64,
    done: u64,
    started: Instant,
    lines: bool,
}

impl EpochProgress {
    /// Starts the display for `steps` steps of epoch `epoch` (0-based) of `epochs`.
    pub fn start(stage: &str, epoch: usize, epochs: usize, steps: u64) -> Self {
        let label = format!("{stage} epoch {}/{epochs}", epoch + 1);
        let bar = ProgressBar::new(steps);
        bar.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} eta {eta} {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(label.clone());
        let lines = !std::io::stderr().is_terminal();
        Self { bar, label, steps, done: 0, started: Instant::now(), lines }
    }

    /// Records one finished step with the running loss.
    pub fn step(&mut self, mean_loss: f64) {
        self.done += 1;
        self.bar.inc(1);
        self.bar.set_message(format!("loss {mean_loss:.4}"));
        let tenth = (self.steps / 10).max(1);
        if self.lines && self.done.is_multiple_of(tenth) && self.done < self.steps {
            let rate = self.done as f64 / self.started.elapsed().as_secs_f64();
            eprintln!("{}: step {}/{} ({rate:.2} steps/s), loss {mean_loss:.4}", self.label, self.done, self.steps);
        }
    }

    /// Clears the bar.
    pub fn finish(self) {
        self.bar.finish_and_clear();
    }
}
