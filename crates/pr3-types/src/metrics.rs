//! The paper's pose metrics: APE, AAE and success rate, measured at 448×300 scale.

use crate::{angle_error_deg, ImagePose};
use serde::{Deserialize, Serialize};

/// The image size at which position errors are measured, whatever the native size.
pub const METRIC_SCALE: (u32, u32) = (448, 300);
/// A prediction succeeds when its position error (px, metric scale) and its angle
/// error (degrees) are both below this.
pub const SUCCESS_THRESHOLD: f64 = 10.0;

/// The errors of one prediction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseErrors {
    /// Euclidean position error in pixels at metric scale.
    pub position_px: f64,
    /// Absolute wrapped angle error in degrees (modulo the symmetry period).
    pub angle_deg: f64,
}

impl PoseErrors {
    /// Measures a prediction against the truth, both in native pixels of an image of
    /// `native` size (width, height).
    pub fn measure(predicted: &ImagePose, truth: &ImagePose, native: (u32, u32), symmetry: u32) -> Self {
        let sx = METRIC_SCALE.0 as f64 / native.0 as f64;
        let sy = METRIC_SCALE.1 as f64 / native.1 as f64;
        let du = (predicted.u - truth.u) * sx;
        let dv = (predicted.v - truth.v) * sy;
        Self { position_px: du.hypot(dv), angle_deg: angle_error_deg(predicted.theta_deg, truth.theta_deg, symmetry) }
    }

    /// True when both errors are under the success threshold.
    pub fn success(&self) -> bool {
        self.position_px < SUCCESS_THRESHOLD && self.angle_deg < SUCCESS_THRESHOLD
    }
}

/// Aggregated metrics over a set of predictions.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseMetrics {
    /// Mean position error, px at metric scale.
    pub ape: f64,
    /// Mean angle error, degrees.
    pub aae: f64,
    /// Success rate in percent.
    pub sr: f64,
    /// Number of predictions.
    pub n: usize,
}

impl PoseMetrics {
    /// Aggregates per-prediction errors; `None` for an empty set.
    pub fn aggregate(errors: &[PoseErrors]) -> Option<Self> {
        if errors.is_empty() {
            return None;
        }
        let n = errors.len() as f64;
        Some(Self {
            ape: errors.iter().map(|e| e.position_px).sum::<f64>() / n,
            aae: errors.iter().map(|e| e.angle_deg).sum::<f64>() / n,
            sr: 100.0 * errors.iter().filter(|e| e.success()).count() as f64 / n,
            n: errors.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measures_at_metric_scale() {
        let truth = ImagePose::new(100.0, 100.0, 0.0);
        let pred = ImagePose::new(106.0, 108.0, 350.0);
        let e = PoseErrors::measure(&pred, &truth, (896, 600), 1);
        assert!((e.position_px - 5.0).abs() < 1e-9);
        assert!((e.angle_deg - 10.0).abs() < 1e-9);
        assert!(!e.success(), "10 degrees is not under the threshold");
    }

    #[test]
    fn aggregates_hand_computed_set() {
        let errors = [
            PoseErrors { position_px: 1.0, angle_deg: 2.0 },
            PoseErrors { position_px: 3.0, angle_deg: 4.0 },
            PoseErrors { position_px: 11.0, angle_deg: 0.0 },
            PoseErrors { position_px: 1.0, angle_deg: 30.0 },
        ];
        let m = PoseMetrics::aggregate(&errors).unwrap();
        assert_eq!(m.n, 4);
        assert!((m.ape - 4.0).abs() < 1e-12);
        assert!((m.aae - 9.0).abs() < 1e-12);
        assert!((m.sr - 50.0).abs() < 1e-12);
        assert!(PoseMetrics::aggregate(&[]).is_none());
    }
}
