//! Inference: a loaded model that turns images into native-pixel poses: the
//! network's estimate, then (unless the model says otherwise) the template aligned
//! there at native resolution.
//!
//! The two halves are separate types because they live on different threads in a
//! server: a [`Network`] owns libtorch tensors, which are `Send` but not `Sync`, so
//! one thread runs it (and batches for it); an [`Aligner`] is plain Rust data and
//! `Sync`, so any number of threads align with one shared copy. [`Estimator`] puts
//! them together for the CLI and evaluation; both paths run the same code.

use crate::checkpoint::{load_checkpoint, Checkpoint, HEADING_WEIGHTS_FILE, TEMPLATE_DIR};
use crate::decode::decode_maps;
use crate::heading::Heading;
use crate::preprocess::{frame_for, frames_to_tensor};
use crate::{NetConfig, NetError, PoseHead, Pr3Net};
use image::DynamicImage;
use pr3_align::{align_judged_prepared, AlignConfig, Alignment, Doubt, PreparedImage, Template};
use pr3_types::{GrayFrame, ImagePose};
use std::path::Path;
use tch::{nn, Device};

/// The network of a model in evaluation mode: turns network-input frames into poses.
pub struct Network {
    config: NetConfig,
    // Owns the weights that `net` refers to.
    _vs: nn::VarStore,
    net: Pr3Net,
    /// The second look at a window around the network's position, where the
    /// model has one: used when the network's pose is the answer (no alignment).
    heading: Option<Heading>,
    device: Device,
}

/// The template alignment of a model: refines a network pose at native resolution
/// and judges it. `Sync`: share one in an `Arc`.
pub struct Aligner {
    template: Template,
    config: AlignConfig,
}

/// A model folder, loaded: its description, its network and (where it aligns) its
/// aligner.
pub struct Model {
    pub checkpoint: Checkpoint,
    pub network: Network,
    pub aligner: Option<Aligner>,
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

impl Estimate {
    /// The network's pose taken as it is (no alignment ran, nothing judged it).
    pub fn unaligned(network: ImagePose) -> Self {
        Self { pose: network, network, alignment: None, doubt: None }
    }
}

impl Model {
    /// Loads a model folder: config, checked weights and template.
    pub fn load(dir: &Path, device: Device) -> Result<Self, NetError> {
        let (checkpoint, vs, net) = load_checkpoint(dir, device)?;
        let aligner = match checkpoint.align {
            Some(config) => Some(Aligner {
                template: Template::load(&dir.join(TEMPLATE_DIR), checkpoint.net.symmetry_order, &config)?,
                config,
            }),
            None => None,
        };
        let heading = match &checkpoint.heading {
            Some(config) => Some(Heading::load(&dir.join(HEADING_WEIGHTS_FILE), config, device)?),
            None => None,
        };
        let network = Network { config: checkpoint.net.clone(), _vs: vs, net, heading, device };
        Ok(Self { checkpoint, network, aligner })
    }
}

impl Network {
    /// The architecture and input size.
    pub fn config(&self) -> &NetConfig {
        &self.config
    }

    /// An image resized and converted to this network's input frame. Pure: callers
    /// may prepare frames on any thread and hand them to the network's.
    pub fn frame(&self, image: &DynamicImage) -> GrayFrame {
        frame_for(&self.config, image)
    }

    /// The network's poses for `frames`, batched, in input pixels.
    pub fn poses(&self, frames: &[&GrayFrame]) -> Result<Vec<ImagePose>, NetError> {
        if frames.is_empty() {
            return Ok(Vec::new());
        }
        let (w, h) = (self.config.input_width, self.config.input_height);
        if let Some(f) = frames.iter().find(|f| (f.width, f.height) != (w, h)) {
            return Err(NetError::InvalidInput(format!(
                "frame of {}×{} px, the network takes {w}×{h}",
                f.width, f.height
            )));
        }
        estimate_input_frame(&self.net, &frames_to_tensor(frames, self.device))
    }

    /// The network's pose for one image, in that image's native pixels.
    pub fn pose(&self, image: &DynamicImage) -> Result<ImagePose, NetError> {
        let frame = self.frame(image);
        let pose = self.poses(&[&frame])?[0];
        Ok(self.to_native(&pose, (image.width(), image.height())))
    }

    /// The network's pose for one image with nothing after it, native pixels:
    /// PR3Net's, then, where the model has a heading stage, that stage's look
    /// at a window around it (its angle and its corrected position).
    pub fn standalone_pose(&self, image: &DynamicImage) -> Result<ImagePose, NetError> {
        let coarse = self.pose(image)?;
        let Some(heading) = &self.heading else { return Ok(coarse) };
        let cfg = heading.config();
        let gray = GrayFrame::from_image(image, cfg.source_width, cfg.source_height);
        heading.refine(&gray, (image.width(), image.height()), &coarse)
    }

    /// The heading stage's configuration, where the model has one.
    pub fn heading(&self) -> Option<&crate::HeadingConfig> {
        self.heading.as_ref().map(Heading::config)
    }

    /// The heading stage's look at `pose` (input pixels) in `source`, the image
    /// at the stage's source size; the pose unchanged where the model has no
    /// stage. Input pixels: what a batching server runs after [`Network::poses`].
    pub fn heading_refined(&self, source: &GrayFrame, pose: &ImagePose) -> Result<ImagePose, NetError> {
        match &self.heading {
            Some(heading) => heading.refine(source, (self.config.input_width, self.config.input_height), pose),
            None => Ok(*pose),
        }
    }

    /// A pose in input pixels rescaled to an image of `native` size.
    pub fn to_native(&self, pose: &ImagePose, native: (u32, u32)) -> ImagePose {
        pose.rescaled((self.config.input_width, self.config.input_height), native)
    }

    /// Runs one blank frame through the network: the first call pays for libtorch's
    /// lazy initialisation, so a server does it before it reports ready.
    pub fn warm_up(&self) -> Result<(), NetError> {
        let (w, h) = (self.config.input_width, self.config.input_height);
        let blank = GrayFrame { width: w, height: h, data: vec![0.5; (w * h) as usize] };
        self.poses(&[&blank]).map(|_| ())
    }

    /// The auxiliary branch's maps for one image (foreground, then heatmaps), each
    /// a frame at network input size; `None` for a model without the branch.
    pub fn maps(&self, image: &DynamicImage) -> Option<Vec<GrayFrame>> {
        if !self.config.auxiliary {
            return None;
        }
        let frame = self.frame(image);
        let input = frames_to_tensor(&[&frame], self.device);
        let maps = tch::no_grad(|| self.net.forward(&input, false, true)).maps?;
        let maps = self.net.readable_maps(&maps).get(0).to_device(Device::Cpu);
        Some((0..maps.size()[0]).map(|c| crate::preprocess::tensor_to_frame(&maps.get(c))).collect())
    }
}

impl Aligner {
    /// How this model aligns and judges (its acceptance included).
    pub fn config(&self) -> &AlignConfig {
        &self.config
    }

    /// The native image size (width, height) the template was cut from.
    pub fn native_size(&self) -> (u32, u32) {
        self.template.native_size
    }

    /// The part of the alignment that needs no network pose: `image` resized and its
    /// pyramid built, to be done while the network runs.
    pub fn prepare(&self, image: &DynamicImage) -> PreparedImage {
        match image.as_rgb8() {
            Some(rgb) => PreparedImage::new(&self.template, rgb),
            None => PreparedImage::new(&self.template, &image.to_rgb8()),
        }
    }

    /// Aligns the template at `network` (native pixels of the image) in an image
    /// [`Aligner::prepare`]d, and judges the pose found.
    pub fn estimate_prepared(&self, image: &PreparedImage, network: ImagePose) -> Estimate {
        let found = align_judged_prepared(&self.template, image, &network, &self.config);
        Estimate { pose: found.pose, network, alignment: Some(found), doubt: found.doubt(&self.config.accept) }
    }
}

/// A model for one caller on one thread: the CLI's and evaluation's view of a
/// [`Model`].
pub struct Estimator {
    model: Model,
}

impl Estimator {
    /// Loads a model folder.
    pub fn load(dir: &Path, device: Device) -> Result<Self, NetError> {
        Ok(Self { model: Model::load(dir, device)? })
    }

    /// Turns template alignment off: the network's pose alone (for ablations).
    pub fn without_alignment(mut self) -> Self {
        self.model.aligner = None;
        self
    }

    /// Drops the model's heading stage: the network's own pose is PR3Net's alone
    /// (for ablations).
    pub fn without_heading(mut self) -> Self {
        self.model.network.heading = None;
        self
    }

    /// Whether template alignment runs after the network.
    pub fn aligns(&self) -> bool {
        self.model.aligner.is_some()
    }

    /// Estimates the pose in one image, with the network's own estimate beside it.
    pub fn estimate_one(&self, image: &DynamicImage) -> Result<Estimate, NetError> {
        let Some(aligner) = &self.model.aligner else {
            return Ok(Estimate::unaligned(self.model.network.standalone_pose(image)?));
        };
        // The image's pyramid needs no prior: a second thread builds it while the
        // network runs on this one (its tensors are not `Sync`, so it stays here).
        let (network, prepared) = std::thread::scope(|s| {
            let prepared = s.spawn(|| aligner.prepare(image));
            let network = self.model.network.pose(image);
            (network, prepared.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
        });
        Ok(aligner.estimate_prepared(&prepared, network?))
    }

    /// The checkpoint description.
    pub fn checkpoint(&self) -> &Checkpoint {
        &self.model.checkpoint
    }

    /// The auxiliary branch's maps for one image (see [`Network::maps`]).
    pub fn maps(&self, image: &DynamicImage) -> Option<Vec<GrayFrame>> {
        self.model.network.maps(image)
    }
}

/// Runs `net` in evaluation mode on an N×1×H×W input and returns poses in input
/// pixels, decoded by the configured head.
pub fn estimate_input_frame(net: &Pr3Net, input: &tch::Tensor) -> Result<Vec<ImagePose>, NetError> {
    let cfg = net.config();
    let heatmap = cfg.head == PoseHead::Heatmap;
    tch::no_grad(|| {
        let out = net.forward(input, false, heatmap);
        let pose = out.pose.to_device(Device::Cpu).to_kind(tch::Kind::Double);
        let rows = Vec::<Vec<f64>>::try_from(pose)?;
        match out.maps {
            Some(maps) if heatmap => {
                let maps = net.readable_maps(&maps).to_device(Device::Cpu);
                rows.iter().enumerate().map(|(i, r)| decode_maps(&maps.get(i as i64), cfg, r[2])).collect()
            }
            _ => Ok(rows.iter().map(|r| ImagePose::new(r[0], r[1], r[2])).collect()),
        }
    })
}
