//! The regression branch: four stride-2 conv layers that shrink space and grow
//! channels, CBAM after the second and the fourth, then three fully connected
//! layers to (u, v, θ) — no post-processing.

use super::cbam::Cbam;
use super::conv::ConvBnRelu;
use crate::NetConfig;
use tch::{nn, nn::Module, nn::ModuleT, Tensor};

#[derive(Debug)]
pub struct RegressionBranch {
    convs: Vec<ConvBnRelu>,
    cbam1: Cbam,
    cbam2: Cbam,
    fc1: nn::Linear,
    fc2: nn::Linear,
    fc3: nn::Linear,
}

impl RegressionBranch {
    pub fn new(path: &nn::Path, config: &NetConfig) -> Self {
        let mut input = config.encoder_widths[4];
        let convs = config
            .regression_widths
            .iter()
            .enumerate()
            .map(|(i, &w)| {
                let layer = ConvBnRelu::new(&(path / format!("conv{}", i + 1)), input, w, 2);
                input = w;
                layer
            })
            .collect();
        let (h, w) = config.regression_output_size();
        let flat = config.regression_widths[3] * h * w;
        let [h1, h2] = config.fc_hidden;
        Self {
            convs,
            cbam1: Cbam::new(&(path / "cbam1"), config.regression_widths[1]),
            cbam2: Cbam::new(&(path / "cbam2"), config.regression_widths[3]),
            fc1: nn::linear(path / "fc1", flat, h1, Default::default()),
            fc2: nn::linear(path / "fc2", h1, h2, Default::default()),
            fc3: nn::linear(path / "fc3", h2, 3, Default::default()),
        }
    }
}

impl ModuleT for RegressionBranch {
    /// Returns the raw N×3 output (see [`to_pose`]).
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        let mut x = xs.shallow_clone();
        for (i, conv) in self.convs.iter().enumerate() {
            x = conv.forward_t(&x, train);
            if i == 1 {
                x = self.cbam1.forward(&x);
            }
        }
        let x = self.cbam2.forward(&x).flatten(1, -1);
        x.apply(&self.fc1).relu().apply(&self.fc2).relu().apply(&self.fc3)
    }
}

/// Maps the raw output to the pose: u = W·(0.5 + r0), v = H·(0.5 + r1) in input
/// pixels and θ = 180·r2 degrees, so that a freshly initialised layer (outputs
/// near 0) predicts the image centre and every target is O(1) in raw units.
pub fn to_pose(raw: &Tensor, config: &NetConfig) -> Tensor {
    let scale =
        Tensor::from_slice(&[config.input_width as f32, config.input_height as f32, 180.0]).to_device(raw.device());
    let offset = Tensor::from_slice(&[0.5f32, 0.5, 0.0]).to_device(raw.device());
    (raw + offset) * scale
}
