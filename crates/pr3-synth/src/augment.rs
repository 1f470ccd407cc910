//! Nuisances applied to a composited sample: occluding blocks, bars, distractor
//! objects, cast shadows, and photometric changes (paper section III-B, plus the
//! extras that the rendered data sets show and the paper's synthesis lacks).

use pr3_types::GrayFrame;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Probabilities and ranges of the nuisances. Sizes are relative to the object's
/// radius in the output frame, so one configuration fits every input size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AugmentConfig {
    /// Probability of 1-3 random rectangular blocks (the paper's occluders).
    pub block_prob: f64,
    /// Probability of a long thin bar across the scene, often over the object.
    pub bar_prob: f64,
    /// Probability of a distractor object (a shaded blob) beside the object.
    pub distractor_prob: f64,
    /// Probability of a soft cast shadow of the object on the platform.
    pub shadow_prob: f64,
    /// Brightness gain range.
    pub gain: (f64, f64),
    /// Contrast factor range (about the frame mean).
    pub contrast: (f64, f64),
    /// Gamma range (1 = none).
    pub gamma: (f64, f64),
    /// Largest linear illumination gradient across the frame (fraction of intensity).
    pub gradient: f64,
    /// Probability and sigma range (pixels of the output frame) of Gaussian blur.
    pub blur_prob: f64,
    pub blur_sigma: (f64, f64),
    /// Range of the additive Gaussian noise standard deviation (intensity units).
    pub noise_sigma: (f64, f64),
}

impl AugmentConfig {
    /// The paper's augmentations: noise, blur, brightness, contrast, random blocks.
    pub fn paper() -> Self {
        Self {
            block_prob: 0.5,
            bar_prob: 0.0,
            distractor_prob: 0.0,
            shadow_prob: 0.0,
            gain: (0.7, 1.3),
            contrast: (0.75, 1.25),
            gamma: (1.0, 1.0),
            gradient: 0.0,
            blur_prob: 0.3,
            blur_sigma: (0.3, 1.0),
            noise_sigma: (0.0, 0.03),
        }
    }

    /// No nuisance at all (a window scored as it is).
    pub fn none() -> Self {
        Self {
            block_prob: 0.0,
            bar_prob: 0.0,
            distractor_prob: 0.0,
            shadow_prob: 0.0,
            gain: (1.0, 1.0),
            contrast: (1.0, 1.0),
            gamma: (1.0, 1.0),
            gradient: 0.0,
            blur_prob: 0.0,
            blur_sigma: (0.3, 1.0),
            noise_sigma: (0.0, 0.0),
        }
    }

    /// The paper's set plus bars, distractors, shadows, gamma and illumination
    /// gradients, which the rendered test images contain.
    pub fn extended() -> Self {
        Self {
            block_prob: 0.4,
            bar_prob: 0.3,
            distractor_prob: 0.35,
            shadow_prob: 0.7,
            gain: (0.6, 1.4),
            contrast: (0.7, 1.3),
            gamma: (0.8, 1.25),
            gradient: 0.15,
            ..Self::paper()
        }
    }
}

/// A filled shape, rasterised with anti-aliased edges from its signed distance.
#[derive(Clone, Copy, Debug)]
enum Shape {
    Rect { cx: f64, cy: f64, half_w: f64, half_h: f64, angle: f64 },
    Ellipse { cx: f64, cy: f64, ax: f64, ay: f64, angle: f64 },
}

impl Shape {
    fn center(&self) -> (f64, f64) {
        match *self {
            Shape::Rect { cx, cy, .. } | Shape::Ellipse { cx, cy, .. } => (cx, cy),
        }
    }

    fn extent(&self) -> f64 {
        match *self {
            Shape::Rect { half_w, half_h, .. } => half_w.hypot(half_h),
            Shape::Ellipse { ax, ay, .. } => ax.max(ay),
        }
    }

    /// Coverage in [0, 1] of the pixel centred at (x, y), and the normalised
    /// radial position inside the shape (0 centre, 1 edge) for shading.
    fn coverage(&self, x: f64, y: f64) -> (f64, f64) {
        let (cx, cy) = self.center();
        let angle = match *self {
            Shape::Rect { angle, .. } | Shape::Ellipse { angle, .. } => angle,
        };
        let (s, c) = angle.sin_cos();
        let (dx, dy) = (x - cx, y - cy);
        let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
        match *self {
            Shape::Rect { half_w, half_h, .. } => {
                let sd = (lx.abs() - half_w).max(ly.abs() - half_h);
                ((0.5 - sd).clamp(0.0, 1.0), (lx.abs() / half_w).max(ly.abs() / half_h))
            }
            Shape::Ellipse { ax, ay, .. } => {
                let r = ((lx / ax).powi(2) + (ly / ay).powi(2)).sqrt();
                let sd = (r - 1.0) * ax.min(ay);
                ((0.5 - sd).clamp(0.0, 1.0), r)
            }
        }
    }
}

/// Paints `shape` into `frame` with a base intensity and a radial shading
/// (`shade` > 0 darkens toward the edge, as a lit convex object does).
fn paint(frame: &mut GrayFrame, shape: &Shape, intensity: f64, shade: f64) {
    let (cx, cy) = shape.center();
    let r = shape.extent() + 1.0;
    let x0 = (cx - r).floor().max(0.0) as u32;
    let y0 = (cy - r).floor().max(0.0) as u32;
    let x1 = ((cx + r).ceil() as i64).clamp(0, frame.width as i64) as u32;
    let y1 = ((cy + r).ceil() as i64).clamp(0, frame.height as i64) as u32;
    for y in y0..y1 {
        for x in x0..x1 {
            let (alpha, radial) = shape.coverage(x as f64 + 0.5, y as f64 + 0.5);
            if alpha <= 0.0 {
                continue;
            }
            let value = (intensity * (1.0 - shade * radial.min(1.0).powi(2))).clamp(0.0, 1.0);
            let i = (y * frame.width + x) as usize;
            frame.data[i] = (frame.data[i] as f64 * (1.0 - alpha) + value * alpha) as f32;
        }
    }
}

/// A point near the object (within `spread` object radii) or anywhere in the frame.
fn place(
    rng: &mut impl Rng,
    frame: &GrayFrame,
    object: (f64, f64),
    radius: f64,
    near: bool,
    spread: f64,
) -> (f64, f64) {
    if near {
        let a = rng.gen_range(0.0..std::f64::consts::TAU);
        let d = rng.gen_range(0.0..spread) * radius;
        (object.0 + d * a.cos(), object.1 + d * a.sin())
    } else {
        (rng.gen_range(0.0..frame.width as f64), rng.gen_range(0.0..frame.height as f64))
    }
}

/// Adds occluding blocks, bars and distractors. `object` is the object's centre and
/// `radius` its radius in the frame.
pub fn add_clutter(frame: &mut GrayFrame, cfg: &AugmentConfig, object: (f64, f64), radius: f64, rng: &mut impl Rng) {
    if rng.gen_bool(cfg.distractor_prob) {
        // Beside the object, not on it: real distractors lie on the platform.
        let a = rng.gen_range(0.0..std::f64::consts::TAU);
        let d = rng.gen_range(1.6..3.5) * radius;
        let size = rng.gen_range(0.4..1.0) * radius;
        let shape = Shape::Ellipse {
            cx: object.0 + d * a.cos(),
            cy: object.1 + d * a.sin(),
            ax: size,
            ay: size * rng.gen_range(0.4..1.0),
            angle: rng.gen_range(0.0..std::f64::consts::PI),
        };
        paint(frame, &shape, rng.gen_range(0.1..1.0), rng.gen_range(0.0..0.5));
    }
    if rng.gen_bool(cfg.block_prob) {
        for _ in 0..rng.gen_range(1..=3) {
            let near = rng.gen_bool(0.6);
            let (cx, cy) = place(rng, frame, object, radius, near, 1.2);
            let shape = Shape::Rect {
                cx,
                cy,
                half_w: rng.gen_range(0.08..0.35) * radius,
                half_h: rng.gen_range(0.08..0.35) * radius,
                angle: rng.gen_range(0.0..std::f64::consts::PI),
            };
            paint(frame, &shape, rng.gen_range(0.0..1.0), 0.0);
        }
    }
    if rng.gen_bool(cfg.bar_prob) {
        let near = rng.gen_bool(0.7);
        let (cx, cy) = place(rng, frame, object, radius, near, 1.3);
        let shape = Shape::Rect {
            cx,
            cy,
            half_w: rng.gen_range(1.0..3.0) * radius,
            half_h: rng.gen_range(0.06..0.2) * radius,
            angle: rng.gen_range(0.0..std::f64::consts::PI),
        };
        paint(frame, &shape, rng.gen_range(0.0..1.0), rng.gen_range(0.0..0.3));
    }
}

/// Darkens the background under a shifted, blurred copy of the object mask.
pub fn add_shadow(background: &mut GrayFrame, mask: &GrayFrame, radius: f64, rng: &mut impl Rng) {
    let a = rng.gen_range(0.0..std::f64::consts::TAU);
    let d = rng.gen_range(0.05..0.3) * radius;
    let (dx, dy) = (d * a.cos(), d * a.sin());
    let shift = crate::Similarity::about((0.0, 0.0), (dx, dy), 0.0, 1.0);
    let shifted = crate::warp::warp(mask, &shift, mask.width, mask.height, crate::warp::Border::Zero);
    let soft = blur(&shifted, rng.gen_range(0.05..0.2) * radius + 0.5);
    let strength = rng.gen_range(0.1..0.45) as f32;
    for (b, s) in background.data.iter_mut().zip(&soft.data) {
        *b *= 1.0 - strength * s;
    }
}

/// Applies gain, contrast, gamma, an illumination gradient, blur and noise.
pub fn photometric(frame: &mut GrayFrame, cfg: &AugmentConfig, rng: &mut impl Rng) {
    let gain = rng.gen_range(cfg.gain.0..=cfg.gain.1) as f32;
    let contrast = rng.gen_range(cfg.contrast.0..=cfg.contrast.1) as f32;
    let gamma = rng.gen_range(cfg.gamma.0..=cfg.gamma.1) as f32;
    let mean = frame.data.iter().sum::<f32>() / frame.data.len() as f32;
    let (gx, gy) = if cfg.gradient > 0.0 {
        let a = rng.gen_range(0.0..std::f64::consts::TAU);
        let g = rng.gen_range(0.0..cfg.gradient);
        ((g * a.cos()) as f32, (g * a.sin()) as f32)
    } else {
        (0.0, 0.0)
    };
    let (w, h) = (frame.width as f32, frame.height as f32);
    for y in 0..frame.height {
        let ny = (y as f32 + 0.5) / h - 0.5;
        for x in 0..frame.width {
            let nx = (x as f32 + 0.5) / w - 0.5;
            let i = (y * frame.width + x) as usize;
            let lit = frame.data[i] * gain * (1.0 + 2.0 * (gx * nx + gy * ny));
            let c = (mean * gain + (lit - mean * gain) * contrast).clamp(0.0, 1.0);
            frame.data[i] = c.powf(gamma);
        }
    }
    if rng.gen_bool(cfg.blur_prob) {
        *frame = blur(frame, rng.gen_range(cfg.blur_sigma.0..=cfg.blur_sigma.1));
    }
    let sigma = rng.gen_range(cfg.noise_sigma.0..=cfg.noise_sigma.1);
    if sigma > 0.0 {
        let noise = Normal::new(0.0, sigma).expect("finite noise sigma");
        for v in &mut frame.data {
            *v = (*v + noise.sample(rng) as f32).clamp(0.0, 1.0);
        }
    }
}

/// Gaussian blur through imageproc.
pub fn blur(frame: &GrayFrame, sigma: f64) -> GrayFrame {
    let img = image::ImageBuffer::<image::Luma<f32>, _>::from_raw(frame.width, frame.height, frame.data.clone())
        .expect("frame buffer matches its size");
    let out = imageproc::filter::gaussian_blur_f32(&img, sigma as f32);
    GrayFrame { width: frame.width, height: frame.height, data: out.into_raw() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn painted_rect_covers_its_area_only() {
        let mut f = GrayFrame::filled(20, 20, 0.0);
        paint(&mut f, &Shape::Rect { cx: 10.0, cy: 10.0, half_w: 3.0, half_h: 2.0, angle: 0.0 }, 1.0, 0.0);
        assert_eq!(f.at(10, 10), 1.0);
        assert_eq!(f.at(12, 11), 1.0);
        assert_eq!(f.at(14, 10), 0.0);
        assert_eq!(f.at(10, 13), 0.0);
        let covered: f32 = f.data.iter().sum();
        assert!((covered - 24.0).abs() < 1.0, "area {covered}");
    }

    #[test]
    fn photometric_keeps_values_in_range() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut f = GrayFrame { width: 16, height: 8, data: (0..128).map(|i| i as f32 / 127.0).collect() };
        photometric(&mut f, &AugmentConfig::extended(), &mut rng);
        assert!(f.data.iter().all(|v| (0.0..=1.0).contains(v)));
    }
}
