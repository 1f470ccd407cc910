//! Turning synthetic samples into training tensors.

use pr3_net::preprocess::frames_to_tensor;
use pr3_synth::SyntheticSample;
use tch::{Device, Tensor};

/// One batch on the training device.
pub struct Batch {
    /// N×1×H×W images.
    pub images: Tensor,
    /// N×3 target poses (u, v in input pixels, θ in degrees).
    pub poses: Tensor,
    /// N×1×H×W foreground targets.
    pub masks: Tensor,
    /// N×K×H×W heatmap targets (reference point, then keypoints).
    pub heatmaps: Tensor,
}

impl Batch {
    /// Stacks samples (all of one size and heatmap count).
    pub fn new(samples: &[SyntheticSample], device: Device) -> Self {
        let images = frames_to_tensor(&samples.iter().map(|s| &s.image).collect::<Vec<_>>(), device);
        let masks = frames_to_tensor(&samples.iter().map(|s| &s.mask).collect::<Vec<_>>(), device);
        let heatmaps: Vec<_> = samples.iter().flat_map(|s| s.heatmaps.iter()).collect();
        let (n, k) = (samples.len() as i64, samples[0].heatmaps.len() as i64);
        let size = images.size();
        let heatmaps = frames_to_tensor(&heatmaps, device).view([n, k, size[2], size[3]]);
        let poses: Vec<f32> =
            samples.iter().flat_map(|s| [s.pose.u as f32, s.pose.v as f32, s.pose.theta_deg as f32]).collect();
        let poses = Tensor::from_slice(&poses).view([n, 3]).to_device(device);
        Self { images, poses, masks, heatmaps }
    }
}
