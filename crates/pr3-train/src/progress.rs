//! Progress display: a bar on a terminal, and always one summary line per epoch
//! on stderr, so logs of non-interactive runs (CI, Kubernetes jobs) show progress.

use indicatif::{ProgressBar, ProgressStyle};

/// A per-epoch progress bar.
pub fn epoch_bar(stage: &str, epoch: usize, epochs: usize, steps: u64) -> ProgressBar {
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} eta {eta} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(format!("{stage} epoch {}/{epochs}", epoch + 1));
    bar
}
