//! PR3Net's layers (paper Fig. 2): fusion → encoder → regression branch, plus the
//! auxiliary decoder used in training (and by the heatmap head at inference).

pub mod auxiliary;
pub mod cbam;
pub mod conv;
pub mod encoder;
pub mod fusion;
pub mod regression;

use crate::NetConfig;
use tch::{nn, nn::ModuleT, Tensor};

/// The outputs of one forward pass.
#[derive(Debug)]
pub struct NetOutput {
    /// N×3: u, v (input pixels) and θ (degrees, not wrapped).
    pub pose: Tensor,
    /// N×(1+H)×h×w: foreground map (after a sigmoid), then heatmaps; present when
    /// the auxiliary branch ran.
    pub maps: Option<Tensor>,
}

/// The whole network. Sub-paths (`encoder`, `regression`, `auxiliary`) keep the
/// safetensors keys stable.
#[derive(Debug)]
pub struct Pr3Net {
    config: NetConfig,
    encoder: encoder::Encoder,
    regression: regression::RegressionBranch,
    auxiliary: Option<auxiliary::AuxiliaryBranch>,
}

impl Pr3Net {
    /// Builds the network's variables under `path`.
    pub fn new(path: &nn::Path, config: &NetConfig) -> Self {
        let encoder = encoder::Encoder::new(&(path / "encoder"), config);
        let regression = regression::RegressionBranch::new(&(path / "regression"), config);
        let auxiliary = config.auxiliary.then(|| auxiliary::AuxiliaryBranch::new(&(path / "auxiliary"), config));
        Self { config: config.clone(), encoder, regression, auxiliary }
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &NetConfig {
        &self.config
    }

    /// Runs the network on N×1×H×W grayscale images in [0, 1]. `with_maps` runs
    /// the auxiliary branch too (training, or the heatmap head).
    pub fn forward(&self, images: &Tensor, train: bool, with_maps: bool) -> NetOutput {
        let fused = fusion::fuse(images, self.config.coord_maps);
        let features = self.encoder.forward_t(&fused, train);
        let raw = self.regression.forward_t(features.last().expect("five encoder blocks"), train);
        let pose = regression::to_pose(&raw, &self.config);
        let maps = match (&self.auxiliary, with_maps) {
            (Some(aux), true) => Some(aux.forward_t(&features, train)),
            _ => None,
        };
        NetOutput { pose, maps }
    }

    /// `maps` as they are read (decoded, drawn): with spatial-softmax heatmaps
    /// (`NetConfig::heatmap_softmax`) each heatmap channel turned into its
    /// distribution over the pixels; the foreground map as it is.
    pub fn readable_maps(&self, maps: &Tensor) -> Tensor {
        if !self.config.heatmap_softmax {
            return maps.shallow_clone();
        }
        let (n, c) = (maps.size()[0], maps.size()[1]);
        let logits = maps.narrow(1, 1, c - 1);
        let heatmaps = logits.reshape([n, c - 1, -1]).softmax(-1, tch::Kind::Float).view_as(&logits);
        Tensor::cat(&[maps.narrow(1, 0, 1), heatmaps], 1)
    }
}
