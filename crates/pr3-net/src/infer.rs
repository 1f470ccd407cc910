//! Inference: a loaded model that turns images into native-pixel poses: the
//! network's estimate, then (unless the model says otherwise) the template aligned
//! there at native resolution.

use crate::checkpoint::{load_checkpoint, Checkpoint, TEMPLATE_DIR};
use crate::decode::decode_maps;
use crate::preprocess::{frame_for, frames_to_tensor};
use crate::{NetError, PoseHead, Pr3Net};
use image::DynamicImage;
use pr3_align::{align_judged, AlignConfig, Alignment, Doubt, Template};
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
    aligner: Option<(Template, AlignConfig)>,
}

/// One image's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// The final pose, native pixels.
    pub pose: ImagePose,
    /// The network's own pose, native pixels.
    pub network: ImagePose,
    /// What the template alignment found (its score, angle margin and part score),
    /// when it ran.
    pub alignment: Option<Alignment>,
    /// Why the pose should not be acted on (`pr3_align::Alignment::doubt` under the
    /// model's acceptance), if the alignment ran and found it doubtful.
    pub doubt: Option<Doubt>,
}

impl Estimator {
    /// Loads a model folder.
    pub fn load(dir: &Path, device: Device) -> Result<Self, NetError> {
        let (checkpoint, vs, net) = load_checkpoint(dir, device)?;
        let aligner = match checkpoint.align {
            Some(cfg) => Some((Template::load(&dir.join(TEMPLATE_DIR), checkpoint.net.symmetry_order, &cfg)?, cfg)),
            None => None,
        };
        Ok(Self { checkpoint, _vs: vs, net, device, aligner })
    }

    /// Turns template alignment off: the network's pose alone (for ablations).
    pub fn without_alignment(mut self) -> Self {
        self.aligner = None;
        self
    }

    /// Whether template alignment runs after the network.
    pub fn aligns(&self) -> bool {
        self.aligner.is_some()
    }

    /// Estimates the pose in one image, with the network's own estimate beside it.
    pub fn estimate_one(&self, image: &DynamicImage) -> Estimate {
        let network = self.network_poses(std::slice::from_ref(image))[0];
        match &self.aligner {
            None => Estimate { pose: network, network, alignment: None, doubt: None },
            Some((template, cfg)) => {
                let found = align_judged(template, &image.to_rgb8(), &network, cfg);
                Estimate { pose: found.pose, network, alignment: Some(found), doubt: found.doubt(&cfg.accept) }
            }
        }
    }

    /// The checkpoint description.
    pub fn checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    /// Estimates the pose in each image, in that image's native pixels.
    pub fn estimate(&self, images: &[DynamicImage]) -> Vec<ImagePose> {
        if self.aligner.is_none() {
            return self.network_poses(images);
        }
        images.iter().map(|image| self.estimate_one(image).pose).collect()
    }

    /// The network's poses, batched, in each image's native pixels.
    fn network_poses(&self, images: &[DynamicImage]) -> Vec<ImagePose> {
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
