//! The auxiliary branch: four decoder blocks of three conv layers, bilinear
//! up-sampling, concatenated encoder skips, then CBAM and a conv that predict the
//! foreground map and the heatmaps.

use super::cbam::Cbam;
use super::conv::ConvBnRelu;
use crate::NetConfig;
use tch::{nn, nn::Module, nn::ModuleT, Tensor};

#[derive(Debug)]
pub struct AuxiliaryBranch {
    blocks: Vec<[ConvBnRelu; 3]>,
    cbam: Cbam,
    head: nn::Conv2D,
}

impl AuxiliaryBranch {
    pub fn new(path: &nn::Path, config: &NetConfig) -> Self {
        let w = config.encoder_widths;
        // Decoder block k up-samples to encoder block (3 - k)'s size and takes its skip.
        let mut input = w[4];
        let blocks = (0..4)
            .map(|k| {
                let skip = w[3 - k];
                let width = config.decoder_widths[k];
                let p = path / format!("block{}", k + 1);
                let block = [
                    ConvBnRelu::new(&(&p / "conv1"), input + skip, width, 1),
                    ConvBnRelu::new(&(&p / "conv2"), width, width, 1),
                    ConvBnRelu::new(&(&p / "conv3"), width, width, 1),
                ];
                input = width;
                block
            })
            .collect();
        let last = config.decoder_widths[3];
        let cfg = nn::ConvConfig { padding: 1, ..Default::default() };
        Self {
            blocks,
            cbam: Cbam::new(&(path / "cbam"), last),
            head: nn::conv2d(path / "head", last, 1 + config.heatmaps as i64, 3, cfg),
        }
    }

    /// Takes the five encoder outputs; returns N×(1+H)×h×w at input resolution,
    /// channel 0 the foreground probability, the rest heatmaps.
    pub fn forward_t(&self, features: &[Tensor], train: bool) -> Tensor {
        let mut x = features[4].shallow_clone();
        for (k, block) in self.blocks.iter().enumerate() {
            let skip = &features[3 - k];
            let size = skip.size();
            let up = x.upsample_bilinear2d([size[2], size[3]], false, None, None);
            x = Tensor::cat(&[up, skip.shallow_clone()], 1);
            for layer in block {
                x = layer.forward_t(&x, train);
            }
        }
        let out = self.cbam.forward(&x).apply(&self.head);
        let mask = out.narrow(1, 0, 1).sigmoid();
        let heatmaps = out.narrow(1, 1, out.size()[1] - 1);
        Tensor::cat(&[mask, heatmaps], 1)
    }
}
