//! Inference: a loaded model that turns images into native-pixel poses.

use crate::checkpoint::{load_checkpoint, Checkpoint};
use crate::decode::decode_maps;
use crate::preprocess::{frame_for, frames_to_tensor};
use crate::{NetError, PoseHead, Pr3Net};
use image::DynamicImage;
use pr3_types::ImagePose;
use std::path::Path;
use tch::{nn, Device};

/// A model in evaluation mode, ready to estimate poses.
pub struct Estimator {
    checkpoint: Checkpoint,
    // Owns the weights that `net` refers to.
    _vs: nn::VarStore,
    net: Pr3Net,
    device: Device,
}

impl Estimator {
    /// Loads a model folder.
    pub fn load(dir: &Path, device: Device) -> Result<Self, NetError> {
        let (checkpoint, vs, net) = load_checkpoint(dir, device)?;
        Ok(Self { checkpoint, _vs: vs, net, device })
    }

    /// The checkpoint description.
    pub fn checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    /// Estimates the pose in each image, in that image's native pixels.
    pub fn estimate(&self, images: &[DynamicImage]) -> Vec<ImagePose> {
        let frames: Vec<_> = images.iter().map(|img| frame_for(&self.checkpoint.net, img)).collect();
        let refs: Vec<_> = frames.iter().collect();
        let input = frames_to_tensor(&refs, self.device);
        let poses = estimate_input_frame(&self.net, &input);
        let cfg = &self.checkpoint.net;
        poses
            .iter()
            .zip(images)
            .map(|(p, img)| p.rescaled((cfg.input_width, cfg.input_height), (img.width(), img.height())))
            .collect()
    }

    /// The auxiliary branch's maps for one image (foreground, then heatmaps), each
    /// a frame at network input size; `None` for a model without the branch.
    pub fn maps(&self, image: &DynamicImage) -> Option<Vec<pr3_types::GrayFrame>> {
        if !self.checkpoint.net.auxiliary {
            return None;
        }
        let frame = frame_for(&self.checkpoint.net, image);
        let input = frames_to_tensor(&[&frame], self.device);
        let maps = tch::no_grad(|| self.net.forward(&input, false, true)).maps?;
        let maps = maps.get(0).to_device(Device::Cpu);
        Some((0..maps.size()[0]).map(|c| crate::preprocess::tensor_to_frame(&maps.get(c))).collect())
    }
}

/// Runs `net` in evaluation mode on an N×1×H×W input and returns poses in input
/// pixels, decoded by the configured head.
pub fn estimate_input_frame(net: &Pr3Net, input: &tch::Tensor) -> Vec<ImagePose> {
    let cfg = net.config();
    let heatmap = cfg.head == PoseHead::Heatmap;
    tch::no_grad(|| {
        let out = net.forward(input, false, heatmap);
        let pose = out.pose.to_device(Device::Cpu).to_kind(tch::Kind::Double);
        let rows = Vec::<Vec<f64>>::try_from(pose).expect("N×3 pose tensor");
        match out.maps {
            Some(maps) if heatmap => {
                let maps = maps.to_device(Device::Cpu);
                rows.iter().enumerate().map(|(i, r)| decode_maps(&maps.get(i as i64), cfg, r[2])).collect()
            }
            _ => rows.iter().map(|r| ImagePose::new(r[0], r[1], r[2])).collect(),
        }
    })
}
