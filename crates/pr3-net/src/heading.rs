//! The heading stage: a second, small CNN that looks again at a window around
//! the position PR3Net found, the object at one fixed size, and gives the object's
//! angle and a correction of its position.
//!
//! Why a second look: at PR3Net's 112×75 input the duck's radius is about 14 px.
//! Its reference point's heatmap finds where it is, but its keypoints' heatmaps
//! are rings around it (bench/RESULTS.md, sessions 14 and 20): the network does
//! not tell which way it faces, and training four times longer did not change
//! that. The window is centred on the object and shows it at one size whatever its
//! size in the image (its radius a third of the window: the duck's image at
//! 128 × 86, the mug's at 100 × 67, not finer than PR3Net's), so the angle is all
//! a network this small has to learn, and a few thousand steps see enough of it.
//!
//! The angle is a distribution over bins of one symmetry period (a classification,
//! so a head/tail doubt is two peaks, not their mean), the position a regression of
//! the offset in units of the object's radius.

use crate::model::conv::ConvBnRelu;
use crate::NetError;
use pr3_types::{wrap_deg_360, GrayFrame, ImagePose};
use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, nn::ModuleT, Kind, Tensor};

/// Everything the heading stage needs at inference (stored in `config.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadingConfig {
    /// Side of the square window, pixels.
    pub window: u32,
    /// The size (width, height) an image of the model's native size is resized to
    /// before the window is cut: the annotated object's radius is
    /// `object_radius_px` there.
    pub source_width: u32,
    pub source_height: u32,
    pub object_radius_px: f64,
    /// Output channels of the four convolution blocks (a 2× max-pool after each).
    pub widths: [i64; 4],
    pub fc_hidden: i64,
    /// Angle bins over one symmetry period (360° / `symmetry_order`).
    pub bins: usize,
    pub symmetry_order: u32,
    /// The annotated view's pose angle: a bin is a turn from it.
    pub annotated_theta_deg: f64,
    /// Windows cut per image: the first at PR3Net's position, each next one at the
    /// position the previous one corrected to; the angle is the last one's.
    pub passes: u32,
}

impl HeadingConfig {
    /// Checks the combinations that cannot work.
    pub fn validate(&self) -> Result<(), NetError> {
        let invalid = |what: String| Err(NetError::InvalidConfig(format!("heading stage: {what}")));
        if self.window < 16 || !self.window.is_multiple_of(16) {
            return invalid(format!("window {} px is not a multiple of 16 (four 2× pools)", self.window));
        }
        if self.bins < 4 {
            return invalid(format!("{} angle bins are too few", self.bins));
        }
        if self.symmetry_order == 0 || self.passes == 0 {
            return invalid("symmetry order and passes must be at least 1".into());
        }
        if !(self.object_radius_px > 0.0) || self.source_width == 0 || self.source_height == 0 {
            return invalid("the source size and object radius must be positive".into());
        }
        Ok(())
    }

    /// Degrees of one symmetry period.
    pub fn period_deg(&self) -> f64 {
        360.0 / f64::from(self.symmetry_order)
    }

    /// Degrees of one bin.
    pub fn bin_deg(&self) -> f64 {
        self.period_deg() / self.bins as f64
    }
}

/// The heading network: four conv blocks, then two fully connected layers giving
/// `bins` angle logits and a two-value position offset (in object radii).
#[derive(Debug)]
pub struct HeadingNet {
    config: HeadingConfig,
    blocks: Vec<Vec<ConvBnRelu>>,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

/// One forward pass's outputs.
#[derive(Debug)]
pub struct HeadingOutput {
    /// N×bins logits of the turn from the annotated angle.
    pub logits: Tensor,
    /// N×2 offset of the reference point from the window's centre, object radii.
    pub offset: Tensor,
}

/// What the stage reads in one window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowReading {
    /// The turn from the annotated angle, degrees within one period ([`decode_turn`]).
    pub turn_deg: f64,
    /// The reference point's offset from the window's centre, object radii.
    pub offset: (f64, f64),
}

impl HeadingOutput {
    /// Each window's reading, in the batch's order.
    pub fn readings(&self, config: &HeadingConfig) -> Result<Vec<WindowReading>, NetError> {
        let cpu = tch::Device::Cpu;
        let probabilities = Vec::<Vec<f64>>::try_from(self.logits.softmax(1, Kind::Double).to_device(cpu))?;
        let offsets = Vec::<Vec<f64>>::try_from(self.offset.to_kind(Kind::Double).to_device(cpu))?;
        Ok(probabilities
            .iter()
            .zip(offsets)
            .map(|(p, o)| WindowReading { turn_deg: decode_turn(p, config), offset: (o[0], o[1]) })
            .collect())
    }
}

impl HeadingNet {
    /// Builds the variables under `path`.
    pub fn new(path: &nn::Path, config: &HeadingConfig) -> Self {
        let mut input = 1;
        let mut blocks = Vec::with_capacity(config.widths.len());
        for (i, &width) in config.widths.iter().enumerate() {
            let p = path / format!("block{}", i + 1);
            // The first block runs on the most pixels: one convolution there.
            let layers = if i == 0 { 1 } else { 2 };
            let mut block = Vec::with_capacity(layers);
            for j in 0..layers {
                block.push(ConvBnRelu::new(&(&p / format!("conv{}", j + 1)), input, width, 1));
                input = width;
            }
            blocks.push(block);
        }
        let side = i64::from(config.window / 16);
        let flat = config.widths[3] * side * side;
        let fc1 = nn::linear(path / "fc1", flat, config.fc_hidden, Default::default());
        let fc2 = nn::linear(path / "fc2", config.fc_hidden, config.bins as i64 + 2, Default::default());
        Self { config: config.clone(), blocks, fc1, fc2 }
    }

    pub fn config(&self) -> &HeadingConfig {
        &self.config
    }

    /// Runs on N×1×W×W windows in [0, 1].
    pub fn forward(&self, windows: &Tensor, train: bool) -> HeadingOutput {
        let mut x = windows.shallow_clone();
        for block in &self.blocks {
            for layer in block {
                x = layer.forward_t(&x, train);
            }
            x = x.max_pool2d([2, 2], [2, 2], [0, 0], [1, 1], false);
        }
        let out = self.fc1.forward(&x.flatten(1, -1)).relu().apply(&self.fc2);
        let bins = self.config.bins as i64;
        HeadingOutput { logits: out.narrow(1, 0, bins), offset: out.narrow(1, bins, 2) }
    }
}

/// The loss of one batch: cross-entropy of the angle logits against a circular
/// Gaussian over the bins (σ one bin) around each `turn_deg` (N, from the
/// annotated angle), plus the smooth-L1 of the offset against `offset` (N×2,
/// object radii).
pub fn heading_loss(out: &HeadingOutput, turn_deg: &Tensor, offset: &Tensor, config: &HeadingConfig) -> Tensor {
    let device = out.logits.device();
    let (period, bin) = (config.period_deg(), config.bin_deg());
    let centres = (Tensor::arange(config.bins as i64, (Kind::Float, device)) + 0.5) * bin;
    let diff = turn_deg.unsqueeze(1) - centres.unsqueeze(0);
    // The distance on the circle of one period, in bins.
    let wrapped = (&diff - (&diff / period).round() * period) / bin;
    let target = (-(&wrapped * &wrapped) / 2.0).exp();
    let target = &target / target.sum_dim_intlist(1, true, Kind::Float);
    let cross_entropy =
        -(target * out.logits.log_softmax(1, Kind::Float)).sum_dim_intlist(1, false, Kind::Float).mean(Kind::Float);
    cross_entropy + out.offset.smooth_l1_loss(offset, tch::Reduction::Mean, 0.1)
}

/// The turn (degrees, in one period) that one row of angle probabilities gives:
/// the most likely bin, made precise by the circular mean of it and its two
/// neighbours on each side.
pub fn decode_turn(probabilities: &[f64], config: &HeadingConfig) -> f64 {
    let n = probabilities.len();
    let best = (0..n).max_by(|&a, &b| probabilities[a].total_cmp(&probabilities[b])).expect("bins");
    let (period, bin) = (config.period_deg(), config.bin_deg());
    let (mut s, mut c) = (0.0, 0.0);
    for k in -2i64..=2 {
        let j = (best as i64 + k).rem_euclid(n as i64) as usize;
        let phase = ((j as f64 + 0.5) * bin / period * std::f64::consts::TAU).sin_cos();
        s += probabilities[j] * phase.0;
        c += probabilities[j] * phase.1;
    }
    (s.atan2(c) / std::f64::consts::TAU * period).rem_euclid(period)
}

/// A model's heading stage, in evaluation mode.
pub struct Heading {
    // Owns the weights that `net` refers to.
    _vs: nn::VarStore,
    net: HeadingNet,
    device: tch::Device,
}

impl Heading {
    /// Builds the stage for `config` and loads its checked weights from `weights`.
    pub fn load(weights: &std::path::Path, config: &HeadingConfig, device: tch::Device) -> Result<Self, NetError> {
        config.validate()?;
        let mut vs = nn::VarStore::new(device);
        let net = HeadingNet::new(&vs.root(), config);
        crate::checkpoint::load_weights(&mut vs, weights)?;
        Ok(Self { _vs: vs, net, device })
    }

    pub fn config(&self) -> &HeadingConfig {
        &self.net.config
    }

    /// The pose in an image of `native` size, given its `gray` version at the
    /// stage's source size and PR3Net's pose `coarse` (native pixels).
    pub fn refine(&self, gray: &GrayFrame, native: (u32, u32), coarse: &ImagePose) -> Result<ImagePose, NetError> {
        let cfg = &self.net.config;
        if (gray.width, gray.height) != (cfg.source_width, cfg.source_height) {
            return Err(NetError::InvalidInput(format!(
                "heading stage: frame of {}×{} px, the stage cuts its windows from {}×{}",
                gray.width, gray.height, cfg.source_width, cfg.source_height
            )));
        }
        let source = (cfg.source_width, cfg.source_height);
        let mut at = coarse.rescaled(native, source);
        let mut turn = 0.0;
        for _ in 0..cfg.passes {
            let window = gray.window((at.u, at.v), cfg.window);
            let input = crate::preprocess::frames_to_tensor(&[&window], self.device);
            let out = tch::no_grad(|| self.net.forward(&input, false));
            let reading = out.readings(cfg)?[0];
            turn = reading.turn_deg;
            let r = cfg.object_radius_px;
            at = ImagePose::new(at.u + reading.offset.0 * r, at.v + reading.offset.1 * r, 0.0);
        }
        let found = ImagePose::new(at.u, at.v, wrap_deg_360(cfg.annotated_theta_deg + turn));
        Ok(found.rescaled(source, native))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(symmetry_order: u32) -> HeadingConfig {
        HeadingConfig {
            window: 32,
            source_width: 100,
            source_height: 80,
            object_radius_px: 10.0,
            widths: [4, 4, 4, 4],
            fc_hidden: 8,
            bins: 72 / symmetry_order as usize,
            symmetry_order,
            annotated_theta_deg: 0.0,
            passes: 2,
        }
    }

    #[test]
    fn the_turn_is_the_circular_mean_around_the_best_bin() {
        let cfg = config(1);
        let mut p = vec![0.0; 72];
        // Bins 0 and 71 (centres 2.5° and 357.5°) equal: the mean is 0°, not 180°.
        p[0] = 0.5;
        p[71] = 0.5;
        let turn = decode_turn(&p, &cfg);
        assert!(turn.min(360.0 - turn) < 1e-9, "{turn}");
        let mut p = vec![0.0; 72];
        p[10] = 0.6;
        p[11] = 0.2;
        p[9] = 0.2;
        assert!((decode_turn(&p, &cfg) - 52.5).abs() < 1e-9);
        // A second peak far away does not pull the mean.
        p[40] = 0.55;
        assert!((decode_turn(&p, &cfg) - 52.5).abs() < 1e-9);
    }

    #[test]
    fn the_loss_is_lowest_at_the_target_bin_and_wraps_with_the_period() {
        let cfg = config(2);
        let turn = Tensor::from_slice(&[179.0f32]);
        let offset = Tensor::zeros([1, 2], (Kind::Float, tch::Device::Cpu));
        let at = |bin: i64| {
            let logits = Tensor::zeros([1, 36], (Kind::Float, tch::Device::Cpu));
            let _ = logits.get(0).get(bin).fill_(10.0);
            let out = HeadingOutput { logits, offset: offset.shallow_clone() };
            heading_loss(&out, &turn, &offset, &cfg).double_value(&[])
        };
        // 179° of a 180° period is in the last bin (175-180°, centre 1.5° away);
        // the first bin (centre 2.5°) is 3.5° away across the wrap, nearer than
        // the last but one (centre 172.5°, 6.5° away).
        assert!(at(35) < at(0) && at(0) < at(34) && at(34) < at(10));
    }

    #[test]
    fn a_window_size_the_pools_cannot_halve_is_refused() {
        let mut cfg = config(1);
        assert!(cfg.validate().is_ok());
        cfg.window = 40;
        assert!(matches!(cfg.validate(), Err(NetError::InvalidConfig(m)) if m.contains("multiple of 16")));
    }
}
