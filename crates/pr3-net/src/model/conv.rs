//! The paper's basic layer: a 3×3 convolution followed by batch norm and ReLU.

use tch::{nn, nn::ModuleT, Tensor};

/// 3×3 conv (padding 1) + batch norm + ReLU.
#[derive(Debug)]
pub struct ConvBnRelu {
    conv: nn::Conv2D,
    bn: nn::BatchNorm,
}

impl ConvBnRelu {
    /// A layer from `input` to `output` channels with the given stride.
    pub fn new(path: &nn::Path, input: i64, output: i64, stride: i64) -> Self {
        let cfg = nn::ConvConfig { padding: 1, stride, bias: false, ..Default::default() };
        Self {
            conv: nn::conv2d(path / "conv", input, output, 3, cfg),
            bn: nn::batch_norm2d(path / "bn", output, Default::default()),
        }
    }
}

impl ModuleT for ConvBnRelu {
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        xs.apply(&self.conv).apply_t(&self.bn, train).relu()
    }
}
