//! What training reports as it goes, and how a caller stops it. The library never
//! prints: the `pr3` CLI turns these events into a progress bar and log lines, the
//! training service into its job's watch stream.

use pr3_types::PoseMetrics;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The two training stages of the paper, and the heading stage's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Supervised training on one-to-many synthesis (section III-B).
    Supervised,
    /// Semi-supervised fine-tuning with the translation consistency (section III-C).
    FineTuning,
    /// The heading stage's training on windows (`crate::heading`).
    Heading,
}

impl Stage {
    /// A short name for logs: `train`, `fine-tune`, `heading`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Supervised => "train",
            Self::FineTuning => "fine-tune",
            Self::Heading => "heading",
        }
    }
}

/// One thing training reports.
#[derive(Clone, Copy, Debug)]
pub enum TrainEvent<'a> {
    /// An epoch of `stage` begins: `epoch` (0-based) of `epochs`, `steps` steps.
    EpochStarted { stage: Stage, epoch: usize, epochs: usize, steps: u64 },
    /// Step `step` (1-based) of the epoch finished; `mean_loss` is the epoch's so far.
    Step { stage: Stage, epoch: usize, epochs: usize, step: u64, steps: u64, mean_loss: f64 },
    /// The epoch finished with mean loss `mean_loss`, `elapsed_s` after its stage began.
    EpochFinished { stage: Stage, epoch: usize, epochs: usize, mean_loss: f64, elapsed_s: f64 },
    /// The metrics on the held-back synthetic split.
    Validation(&'a PoseMetrics),
    /// The parallax calibration has aligned `done` of `total` unlabeled images.
    Calibrating { done: usize, total: usize },
    /// The model's own inference has labeled `done` of `total` unlabeled images
    /// for the heading stage.
    Labeling { done: usize, total: usize },
    /// A decision or finding worth a line in a log (the angle weight chosen, the
    /// parallax fitted, why there is no offset), in words.
    Note(&'a str),
}

/// Where training's events go. Called on the training thread: keep it quick.
pub trait Progress: Send + Sync {
    fn report(&self, event: TrainEvent<'_>);
}

/// A sink that drops every event (tests, embedding).
pub struct Silent;

impl Progress for Silent {
    fn report(&self, _: TrainEvent<'_>) {}
}

/// Asks a training to stop: it ends with [`crate::TrainError::Cancelled`] at the
/// next step (or between calibration stages), writing no model folder. Clones share
/// one flag.
#[derive(Clone, Debug, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the training to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed)
    }

    /// Whether [`Self::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// `Err(Cancelled)` once cancelled.
    pub fn check(&self) -> Result<(), crate::TrainError> {
        if self.is_cancelled() {
            return Err(crate::TrainError::Cancelled);
        }
        Ok(())
    }
}

/// What a training run reports to and listens to.
#[derive(Clone, Copy)]
pub struct Hooks<'a> {
    pub progress: &'a dyn Progress,
    pub cancel: &'a CancelToken,
}

impl Hooks<'_> {
    /// Reports a note in words.
    pub(crate) fn note(&self, text: impl AsRef<str>) {
        self.progress.report(TrainEvent::Note(text.as_ref()))
    }
}

/// No reports, never cancelled.
pub fn silent() -> Hooks<'static> {
    static NEVER: std::sync::OnceLock<CancelToken> = std::sync::OnceLock::new();
    Hooks { progress: &Silent, cancel: NEVER.get_or_init(CancelToken::new) }
}
