//! The encoder: five blocks of two conv layers, a 2× max-pool between blocks.

use super::conv::ConvBnRelu;
use crate::NetConfig;
use tch::{nn, nn::ModuleT, Tensor};

/// Five encoder blocks; block i runs at 1/2^i of the input size.
#[derive(Debug)]
pub struct Encoder {
    blocks: Vec<(ConvBnRelu, ConvBnRelu)>,
}

impl Encoder {
    pub fn new(path: &nn::Path, config: &NetConfig) -> Self {
        let mut input = config.input_channels();
        let blocks = config
            .encoder_widths
            .iter()
            .enumerate()
            .map(|(i, &width)| {
                let p = path / format!("block{}", i + 1);
                let block = (
                    ConvBnRelu::new(&(&p / "conv1"), input, width, 1),
                    ConvBnRelu::new(&(&p / "conv2"), width, width, 1),
                );
                input = width;
                block
            })
            .collect();
        Self { blocks }
    }

    /// Returns the output of every block (the skips of the auxiliary branch); the
    /// last is the input of the regression branch.
    pub fn forward_t(&self, xs: &Tensor, train: bool) -> Vec<Tensor> {
        let mut outputs: Vec<Tensor> = Vec::with_capacity(self.blocks.len());
        for (i, (a, b)) in self.blocks.iter().enumerate() {
            let input = match outputs.last() {
                None => xs.shallow_clone(),
                Some(prev) => prev.max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], false),
            };
            debug_assert!(i == 0 || input.size()[2] >= 1);
            outputs.push(b.forward_t(&a.forward_t(&input, train), train));
        }
        outputs
    }
}
