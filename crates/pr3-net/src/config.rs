//! The network's configuration: everything needed to rebuild it from a file.

use crate::NetError;
use serde::{Deserialize, Serialize};

/// Where the pose comes from at inference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseHead {
    /// The paper: the regression branch's fully connected output (u, v, θ).
    Regression,
    /// Position from the reference-point heatmap and angle from the keypoint
    /// heatmaps of the auxiliary branch (needs the auxiliary branch).
    Heatmap,
}

/// Architecture and decoding parameters of one PR3Net.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Input width and height (pixels); images are resized to this.
    pub input_width: u32,
    pub input_height: u32,
    /// Output channels of the five encoder blocks.
    pub encoder_widths: [i64; 5],
    /// Output channels of the auxiliary branch's four decoder blocks (deepest first);
    /// the paper's U-shape mirrors the encoder, `[w3, w2, w1, w0]`.
    pub decoder_widths: [i64; 4],
    /// Output channels of the regression branch's four convolutions.
    pub regression_widths: [i64; 4],
    /// Hidden sizes of the first two fully connected layers (the third gives u, v, θ).
    pub fc_hidden: [i64; 2],
    /// Image-coordinate fusion (5 input channels) instead of the plain image.
    pub coord_maps: bool,
    /// The auxiliary decoder branch (foreground map + heatmaps).
    pub auxiliary: bool,
    /// Heatmap channels of the auxiliary branch: the reference point, then keypoints.
    pub heatmaps: usize,
    pub head: PoseHead,
    /// Rotational symmetry order of the object (1 = none).
    pub symmetry_order: u32,
    /// For the heatmap head: each keypoint's direction from the reference point
    /// minus the pose angle, and its distance (input pixels), in the annotated view.
    pub keypoint_offsets_deg: Vec<f64>,
    pub keypoint_distances_px: Vec<f64>,
    /// The heatmap channels are the logits of a distribution over the map's
    /// pixels (a spatial softmax, trained by cross-entropy against the normalised
    /// Gaussian), not the Gaussian itself (trained by MSE, the paper's eq. 4).
    #[serde(default)]
    pub heatmap_softmax: bool,
}

impl NetConfig {
    /// Number of channels the fused input has.
    pub fn input_channels(&self) -> i64 {
        if self.coord_maps {
            5
        } else {
            1
        }
    }

    /// Checks the combinations that cannot work.
    pub fn validate(&self) -> Result<(), NetError> {
        if self.input_width < 32 || self.input_height < 32 {
            return Err(NetError::InvalidConfig(format!(
                "input {}x{} is too small: five encoder blocks need at least 32x32",
                self.input_width, self.input_height
            )));
        }
        if self.head == PoseHead::Heatmap && !self.auxiliary {
            return Err(NetError::InvalidConfig("the heatmap head needs the auxiliary branch".into()));
        }
        if self.head == PoseHead::Heatmap && self.heatmaps < 2 {
            return Err(NetError::InvalidConfig("the heatmap head needs at least one keypoint".into()));
        }
        if self.keypoint_offsets_deg.len() != self.heatmaps.saturating_sub(1)
            || self.keypoint_distances_px.len() != self.keypoint_offsets_deg.len()
        {
            return Err(NetError::InvalidConfig("keypoint offsets do not match the heatmap count".into()));
        }
        if self.symmetry_order == 0 {
            return Err(NetError::InvalidConfig("symmetry order must be at least 1".into()));
        }
        Ok(())
    }

    /// Spatial size (height, width) after the encoder's four 2× max-pools.
    pub fn encoder_output_size(&self) -> (i64, i64) {
        let mut hw = (self.input_height as i64, self.input_width as i64);
        for _ in 0..4 {
            hw = (hw.0 / 2, hw.1 / 2);
        }
        hw
    }

    /// Spatial size (height, width) after the regression branch's four stride-2
    /// convolutions (3×3, padding 1).
    pub fn regression_output_size(&self) -> (i64, i64) {
        let mut hw = self.encoder_output_size();
        for _ in 0..4 {
            hw = ((hw.0 - 1) / 2 + 1, (hw.1 - 1) / 2 + 1);
        }
        hw
    }
}
