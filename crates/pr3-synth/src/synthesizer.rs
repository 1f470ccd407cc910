//! One-to-many sample synthesis (paper section III-B, eq. 6).
//!
//! The annotated image, its mask and heatmaps are resized once to the network
//! input; every sample is then a random similarity transform of those, composited
//! over a randomly transformed background and disturbed by [`crate::augment`]. A
//! sample's randomness comes from its own RNG stream (seed, index), so sample i is
//! the same whichever thread makes it and in whatever order.

use crate::augment::{self, AugmentConfig};
use crate::heatmap::render_gaussian;
use crate::warp::{warp, Border};
use crate::{Dataset, Similarity};
use pr3_types::{GrayFrame, ImagePose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How samples are made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    /// Network input width and height in pixels.
    pub width: u32,
    pub height: u32,
    /// Standard deviation of keypoint heatmaps, pixels of the input frame.
    pub heatmap_sigma: f64,
    /// Object scale range of the similarity transform.
    pub scale: (f64, f64),
    /// Range of the object centre as fractions of width and height.
    pub center_u: (f64, f64),
    pub center_v: (f64, f64),
    /// Background scale range (>= 1 keeps the texture's grain at least as coarse).
    pub background_scale: (f64, f64),
    /// Largest background shift, as a fraction of the frame size.
    pub background_shift: f64,
    pub augment: AugmentConfig,
}

impl SynthConfig {
    /// The paper's synthesis at the given input size.
    pub fn paper(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            // At least 1.5 px: a narrower peak is too sparse a target to learn.
            heatmap_sigma: (2.0 * width as f64 / 224.0).max(1.5),
            scale: (0.9, 1.1),
            center_u: (0.08, 0.92),
            center_v: (0.10, 0.90),
            background_scale: (1.0, 1.3),
            background_shift: 0.15,
            augment: AugmentConfig::paper(),
        }
    }

    /// The paper's synthesis plus distractors, bars, shadows and lighting changes.
    pub fn extended(width: u32, height: u32) -> Self {
        Self { augment: AugmentConfig::extended(), ..Self::paper(width, height) }
    }
}

/// One synthetic training sample; every coordinate is in the input frame.
#[derive(Clone, Debug)]
pub struct SyntheticSample {
    pub image: GrayFrame,
    /// Foreground map M_AS of eq. 6 (the whole object, occluded parts included).
    pub mask: GrayFrame,
    /// Heatmaps: the reference point first, then the annotated keypoints.
    pub heatmaps: Vec<GrayFrame>,
    pub pose: ImagePose,
    /// The reference point and keypoints, in heatmap order.
    pub points: Vec<(f64, f64)>,
}

/// The annotated view at input resolution, ready to be transformed.
pub struct Synthesizer {
    config: SynthConfig,
    seed: u64,
    image: GrayFrame,
    mask: GrayFrame,
    heatmaps: Vec<GrayFrame>,
    points: Vec<(f64, f64)>,
    pose: ImagePose,
    background: GrayFrame,
    /// Largest distance of a mask pixel from the reference point (input pixels).
    object_radius: f64,
}

/// The pixel-wise maximum of Gaussians at `point` turned about `centre` by each
/// multiple of 360°/`copies` (image coordinates, v down).
fn symmetric_gaussian(w: u32, h: u32, point: (f64, f64), centre: (f64, f64), copies: u32, sigma: f64) -> GrayFrame {
    let mut frame = render_gaussian(w, h, point.0, point.1, sigma);
    for j in 1..copies {
        let (s, c) = (f64::from(j) * std::f64::consts::TAU / f64::from(copies)).sin_cos();
        let (du, dv) = (point.0 - centre.0, point.1 - centre.1);
        let turned = render_gaussian(w, h, centre.0 + c * du + s * dv, centre.1 - s * du + c * dv, sigma);
        for (a, b) in frame.data.iter_mut().zip(&turned.data) {
            *a = a.max(*b);
        }
    }
    frame
}

impl Synthesizer {
    /// Prepares the annotated view of `dataset` for synthesis with `config`.
    pub fn new(dataset: &Dataset, config: SynthConfig, seed: u64) -> Self {
        let size = (config.width, config.height);
        Self::with_source(dataset, config, seed, size)
    }

    /// [`Synthesizer::new`] with the annotated view and background resized to
    /// `source` (width, height) rather than to the output frame: with a source
    /// larger than the output, each sample is a window of a finer view (the
    /// heading stage's crops, `center_u`/`center_v` then place the object in the
    /// window). Sample poses and points are in the output frame as always.
    pub fn with_source(dataset: &Dataset, config: SynthConfig, seed: u64, source: (u32, u32)) -> Self {
        let (w, h) = source;
        let native = dataset.native_size();
        let image = GrayFrame::from_image(&dataset.image, w, h);
        let mask = GrayFrame::from_image(&image::DynamicImage::ImageLuma8(dataset.mask.clone()), w, h);
        let background = GrayFrame::from_image(&dataset.background, w, h);
        let pose = dataset.annotated_pose().rescaled(native, (w, h));
        let (sx, sy) = (w as f64 / native.0 as f64, h as f64 / native.1 as f64);
        let mut points = vec![(pose.u, pose.v)];
        points.extend(dataset.label.keypoints.iter().map(|[u, v]| (u * sx, v * sy)));
        let heatmaps = points
            .iter()
            .enumerate()
            .map(|(i, &point)| {
                // A keypoint of an object with symmetry order k is where it is and
                // at its k − 1 turned copies: the image cannot tell them apart (a
                // block's two ends), so its heatmap has a peak at each (the
                // reference point, at the centre of the turns, has one).
                let copies = if i == 0 { 1 } else { dataset.meta.symmetry_order.max(1) };
                symmetric_gaussian(w, h, point, (pose.u, pose.v), copies, config.heatmap_sigma)
            })
            .collect();
        let object_radius = mask_radius(&mask, (pose.u, pose.v));
        Self { config, seed, image, mask, heatmaps, points, pose, background, object_radius }
    }

    /// Number of heatmap channels (reference point + keypoints).
    pub fn heatmap_count(&self) -> usize {
        self.heatmaps.len()
    }

    /// The annotated pose in the input frame.
    pub fn annotated_pose(&self) -> ImagePose {
        self.pose
    }

    /// The largest distance of the annotated object's mask from its reference
    /// point, pixels of the source frame.
    pub fn object_radius(&self) -> f64 {
        self.object_radius
    }

    /// The reference point and keypoints of the annotated view, input pixels.
    pub fn annotated_points(&self) -> &[(f64, f64)] {
        &self.points
    }

    /// Makes sample `index`; the same (seed, index) always gives the same sample.
    pub fn sample(&self, index: u64) -> SyntheticSample {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(index);
        let cfg = &self.config;
        let (w, h) = (cfg.width, cfg.height);

        let target = (
            rng.gen_range(cfg.center_u.0..=cfg.center_u.1) * w as f64,
            rng.gen_range(cfg.center_v.0..=cfg.center_v.1) * h as f64,
        );
        let turn = rng.gen_range(0.0..360.0);
        let scale = rng.gen_range(cfg.scale.0..=cfg.scale.1);
        let object_motion = Similarity::about((self.pose.u, self.pose.v), target, turn, scale);

        let background_motion = {
            let source = (self.background.width as f64 / 2.0, self.background.height as f64 / 2.0);
            let center = (w as f64 / 2.0, h as f64 / 2.0);
            let s = cfg.background_shift;
            let shifted = (center.0 + rng.gen_range(-s..=s) * w as f64, center.1 + rng.gen_range(-s..=s) * h as f64);
            let bs = rng.gen_range(cfg.background_scale.0..=cfg.background_scale.1);
            Similarity::about(source, shifted, rng.gen_range(0.0..360.0), bs)
        };

        let object = warp(&self.image, &object_motion, w, h, Border::Reflect);
        let mask = warp(&self.mask, &object_motion, w, h, Border::Zero);
        let mut background = warp(&self.background, &background_motion, w, h, Border::Reflect);
        let radius = self.object_radius * scale;
        if rng.gen_bool(cfg.augment.shadow_prob) {
            augment::add_shadow(&mut background, &mask, radius, &mut rng);
        }
        // Eq. 6: I_G = M ⊙ I_AS + (1 − M) ⊙ I_BS.
        let data = mask
            .data
            .iter()
            .zip(object.data.iter().zip(&background.data))
            .map(|(m, (o, b))| m * o + (1.0 - m) * b)
            .collect();
        let mut image = GrayFrame { width: w, height: h, data };
        augment::add_clutter(&mut image, &cfg.augment, target, radius, &mut rng);
        augment::photometric(&mut image, &cfg.augment, &mut rng);

        let heatmaps = self.heatmaps.iter().map(|hm| warp(hm, &object_motion, w, h, Border::Zero)).collect();
        let points = self.points.iter().map(|&p| object_motion.apply(p)).collect();
        let pose = ImagePose::new(target.0, target.1, self.pose.theta_deg + turn);
        SyntheticSample { image, mask, heatmaps, pose, points }
    }
}

/// The largest distance of a foreground pixel (>= 0.5) from `center`.
pub fn mask_radius(mask: &GrayFrame, center: (f64, f64)) -> f64 {
    let mut best = 1.0f64;
    for y in 0..mask.height {
        for x in 0..mask.width {
            if mask.at(x, y) >= 0.5 {
                let d = (x as f64 + 0.5 - center.0).hypot(y as f64 + 0.5 - center.1);
                best = best.max(d);
            }
        }
    }
    best
}
