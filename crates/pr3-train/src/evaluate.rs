//! Evaluation on a data set's labeled test split: the paper's metrics and the
//! inference speed at batch 1.

use crate::TrainError;
use pr3_net::{Estimate, Estimator};
use pr3_synth::dataset::read_image;
use pr3_synth::{Dataset, Split, TestItem};
use pr3_types::{PoseErrors, PoseMetrics};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// Metrics of one evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub metrics: PoseMetrics,
    /// Images per second at batch 1: preprocessing, network and template alignment,
    /// not file decoding.
    pub fps: f64,
    /// Per image: file, estimate, errors of the final pose.
    #[serde(skip)]
    pub items: Vec<(TestItem, Estimate, PoseErrors)>,
}

/// Evaluates `estimator` on `dataset_root/test` (labels.csv), one image at a time.
/// Angle errors use the symmetry order the model was trained for.
pub fn evaluate_test_split(estimator: &Estimator, dataset_root: &Path) -> Result<EvalReport, TrainError> {
    evaluate_split(estimator, dataset_root, Split::Test)
}

/// [`evaluate_test_split`] on any labeled split (`val/` to choose settings on).
pub fn evaluate_split(estimator: &Estimator, dataset_root: &Path, split: Split) -> Result<EvalReport, TrainError> {
    let symmetry = estimator.checkpoint().net.symmetry_order;
    let items = Dataset::labeled_split(dataset_root, split)?;
    let images = items.iter().map(|item| read_image(&item.path)).collect::<Result<Vec<_>, _>>()?;
    // One warm-up run: the first call pays for libtorch's lazy initialisation.
    if let Some(first) = images.first() {
        estimator.estimate_one(first)?;
    }
    let started = Instant::now();
    let predictions = images.iter().map(|image| estimator.estimate_one(image)).collect::<Result<Vec<Estimate>, _>>()?;
    let elapsed = started.elapsed().as_secs_f64();
    let mut out = Vec::with_capacity(items.len());
    for ((item, pred), image) in items.into_iter().zip(predictions).zip(&images) {
        let errors = PoseErrors::measure(&pred.pose, &item.pose, (image.width(), image.height()), symmetry);
        out.push((item, pred, errors));
    }
    let errors: Vec<_> = out.iter().map(|(_, _, e)| *e).collect();
    let metrics = PoseMetrics::aggregate(&errors).expect("a labeled split is not empty");
    Ok(EvalReport { metrics, fps: out.len() as f64 / elapsed, items: out })
}
