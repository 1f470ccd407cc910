//! Convolutional block attention module (Woo et al. 2018): channel attention from
//! average- and max-pooled descriptors through a shared MLP, then spatial attention
//! from a 7×7 convolution over channel-wise mean and max.

use tch::{nn, nn::Module, Kind, Tensor};

/// One CBAM over `channels` channels.
#[derive(Debug)]
pub struct Cbam {
    fc1: nn::Conv2D,
    fc2: nn::Conv2D,
    spatial: nn::Conv2D,
}

impl Cbam {
    /// Builds a CBAM; the MLP's hidden size is channels/8 (at least 4).
    pub fn new(path: &nn::Path, channels: i64) -> Self {
        let hidden = (channels / 8).max(4);
        let one = nn::ConvConfig { bias: false, ..Default::default() };
        let seven = nn::ConvConfig { padding: 3, bias: false, ..Default::default() };
        Self {
            fc1: nn::conv2d(path / "channel_fc1", channels, hidden, 1, one),
            fc2: nn::conv2d(path / "channel_fc2", hidden, channels, 1, one),
            spatial: nn::conv2d(path / "spatial", 2, 1, 7, seven),
        }
    }
}

impl Module for Cbam {
    fn forward(&self, xs: &Tensor) -> Tensor {
        let mlp = |t: Tensor| t.apply(&self.fc1).relu().apply(&self.fc2);
        let avg = xs.adaptive_avg_pool2d([1, 1]);
        let max = xs.amax([2, 3], true);
        let channel = (mlp(avg) + mlp(max)).sigmoid();
        let xs = xs * channel;
        let mean = xs.mean_dim(Some([1i64].as_slice()), true, Kind::Float);
        let max = xs.amax([1], true);
        let spatial = Tensor::cat(&[mean, max], 1).apply(&self.spatial).sigmoid();
        xs * spatial
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cbam_keeps_the_shape_and_only_attenuates() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let cbam = Cbam::new(&vs.root(), 16);
        let x = Tensor::rand([2, 16, 9, 14], (Kind::Float, tch::Device::Cpu));
        let y = cbam.forward(&x);
        assert_eq!(y.size(), vec![2, 16, 9, 14]);
        // Both attentions are sigmoids: every output is a fraction of its input.
        let ratio = (&y / (&x + 1e-6)).max().double_value(&[]);
        assert!(ratio <= 1.0 + 1e-5 && y.min().double_value(&[]) >= 0.0);
    }
}
