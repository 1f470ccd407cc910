//! Where the bare platform shows through the object as placed.
//!
//! A pose slid along a block whose end is under a plate, or turned onto a bar's
//! straight edge, can score higher than the true pose, and then no margin tells it:
//! the true pose is what scores lower. But such a pose leaves part of the object,
//! as placed, on bare platform, which the true pose never does: where the object is
//! hidden, something else covers it, and that something is not the platform. The
//! platform without the object (a data set's `background.png`, taken once with the
//! camera at its pose-estimation viewpoint) tells the bare platform apart from the
//! object and from occluders, up to the light: each image is compared with it after
//! a per-channel gain fitted on the pixels that agree best, at a quarter
//! of the native size and blurred, so that the platform's fine texture and the
//! camera's small height and tilt changes from image to image do not count.

use image::{GrayImage, ImageBuffer, Luma, Rgb, RgbImage};
use imageproc::distance_transform::Norm;
use imageproc::filter::gaussian_blur_f32;
use imageproc::morphology::erode;
use imageproc::region_labelling::{connected_components, Connectivity};

/// The comparison's scale: native pixels per compared pixel.
const DOWN: u32 = 4;
/// The blur at that scale, pixels: about the platform texture's grain and the
/// camera's jitter (4 native pixels).
const BLUR_SIGMA: f32 = 1.0;
/// The object's own points stay this far (native pixels, a square's half side)
/// inside its mask, so that the blurred outline and the small magnification and
/// parallax changes between views do not put an edge point on the platform.
const INSET_PX: u8 = 4;
/// The share of pixels, the closest to the platform first, that the gain and offset
/// are fitted on, and the quantile of the differences that measures how closely the
/// platform agrees with the background in this image (the light, JPEG and the
/// sensor set it): the platform shows in most of an image, the object, occluders
/// and distractors in less, but a large plate can cover half the view.
const PLATFORM_SHARE: f64 = 0.4;
/// The quantile of the differences that measures the platform's own agreement.
const AGREEMENT_QUANTILE: f64 = 0.25;
/// A pixel is bare platform where it differs from the background by less than this
/// many times that quantile: about two standard deviations of the platform's
/// differences, were they normal (their quarter quantile is 0.32 σ).
const BARE_FACTOR: f32 = 6.0;

type Rgb32 = ImageBuffer<Rgb<f32>, Vec<f32>>;

/// The platform without the object, prepared for comparing camera images with it.
#[derive(Clone, Debug)]
pub struct Background {
    blurred: Rgb32,
}

impl Background {
    /// `image` must be the native size of the template it goes with.
    pub fn new(image: &RgbImage) -> Self {
        Self { blurred: reduced(image) }
    }

    /// Where `image` (the background's size) shows the bare platform.
    pub(crate) fn compare(&self, image: &RgbImage) -> BareMap {
        let image = reduced(image);
        let (width, height) = image.dimensions();
        let gains: Vec<f32> = (0..3).map(|c| robust_gain(&self.blurred, &image, c)).collect();
        let difference: Vec<f32> = image
            .pixels()
            .zip(self.blurred.pixels())
            .map(|(i, b)| {
                let squares: f32 = (0..3).map(|c| (i[c] - gains[c] * b[c]).powi(2)).sum();
                (squares / 3.0).sqrt()
            })
            .collect();
        let mut sorted = difference.clone();
        let k = (sorted.len() as f64 * AGREEMENT_QUANTILE) as usize;
        let agreement = *sorted.select_nth_unstable_by(k, f32::total_cmp).1;
        // Never finer than the 8-bit step: a noiseless image agrees exactly.
        let tolerance = (BARE_FACTOR * agreement).max(1.0 / 255.0);
        let bare = GrayImage::from_fn(width, height, |x, y| {
            Luma([if difference[(y * width + x) as usize] < tolerance { 255 } else { 0 }])
        });
        let regions = connected_components(&bare, Connectivity::Four, Luma([0])).into_raw();
        let count = regions.iter().copied().max().unwrap_or(0) as usize + 1;
        BareMap { width, height, regions, count }
    }
}

/// The bare platform of one image, at the comparison's scale: its connected
/// regions, numbered from 1 (0: not bare), row-major.
#[derive(Clone, Debug)]
pub(crate) struct BareMap {
    width: u32,
    height: u32,
    regions: Vec<u32>,
    count: usize,
}

/// The object's own pixels, inset from its outline, at the comparison's scale:
/// offsets from the reference point at the annotated angle; and where the object
/// is not, to tell the platform around it.
#[derive(Clone, Debug)]
pub(crate) struct Footprint {
    points: Vec<(f32, f32)>,
    /// The mask at the comparison's scale, a pixel set where any native pixel of it
    /// is the object's, and the reference point there.
    outline: GrayImage,
    reference: (f64, f64),
    /// The farthest outline pixel's centre from the reference point, compared pixels.
    radius: f64,
}

impl Footprint {
    /// The mask's pixels at least `INSET_PX` inside its outline, one per compared
    /// pixel, about the reference point `(u, v)` (native pixels).
    pub(crate) fn new(mask: &GrayImage, (u, v): (f64, f64)) -> Self {
        let binary = GrayImage::from_fn(mask.width(), mask.height(), |x, y| {
            Luma([if mask.get_pixel(x, y)[0] >= 128 { 255 } else { 0 }])
        });
        let inset = erode(&binary, Norm::LInf, INSET_PX);
        let step = DOWN as usize;
        let points = (0..inset.height())
            .step_by(step)
            .flat_map(|y| (0..inset.width()).step_by(step).map(move |x| (x, y)))
            .filter(|&(x, y)| inset.get_pixel(x, y)[0] > 0)
            .map(|(x, y)| {
                let scale = f64::from(DOWN);
                ((((f64::from(x) + 0.5) - u) / scale) as f32, (((f64::from(y) + 0.5) - v) / scale) as f32)
            })
            .collect();
        let outline = GrayImage::from_fn(mask.width().div_ceil(DOWN), mask.height().div_ceil(DOWN), |x, y| {
            let block = (0..DOWN).flat_map(|j| (0..DOWN).map(move |i| (x * DOWN + i, y * DOWN + j)));
            let any = block
                .filter(|&(i, j)| i < mask.width() && j < mask.height())
                .any(|(i, j)| binary.get_pixel(i, j)[0] > 0);
            Luma([if any { 255 } else { 0 }])
        });
        let reference = (u / f64::from(DOWN), v / f64::from(DOWN));
        let radius = outline
            .enumerate_pixels()
            .filter(|(_, _, p)| p[0] > 0)
            .map(|(x, y, _)| (f64::from(x) + 0.5 - reference.0).hypot(f64::from(y) + 0.5 - reference.1))
            .fold(0.0, f64::max);
        Self { points, outline, reference, radius }
    }

    /// Whether compared pixel (x, y) lies off the object placed with its reference
    /// point at (cu, cv) (compared pixels), turned by (sin, cos), magnified by `scale`.
    fn off_object(&self, (x, y): (u32, u32), (cu, cv): (f64, f64), (s, c): (f64, f64), scale: f64) -> bool {
        let (du, dv) = (f64::from(x) + 0.5 - cu, f64::from(y) + 0.5 - cv);
        // The inverse of the turn that places a template offset (`score.rs`).
        let (dx, dy) = ((c * du - s * dv) / scale, (s * du + c * dv) / scale);
        let (ox, oy) = (self.reference.0 + dx, self.reference.1 + dy);
        let (w, h) = self.outline.dimensions();
        ox < 0.0
            || oy < 0.0
            || ox >= f64::from(w)
            || oy >= f64::from(h)
            || self.outline.get_pixel(ox as u32, oy as u32)[0] == 0
    }

    /// The share of the footprint that lies on bare platform with the object at
    /// `(u, v)` (native pixels), its view magnified by `scale`, turned by
    /// `turn_deg` from the annotated angle; `None` when none of it is in view.
    ///
    /// Bare platform counts only where it runs on outside the object as placed:
    /// the end of a block slid off it lies on the felt around it, while a part of
    /// the object that happens to look like the platform (a mug's inner wall in
    /// shadow, blue-grey like the felt) is enclosed by the rest of the object.
    pub(crate) fn bare_share(&self, map: &BareMap, (u, v): (f64, f64), turn_deg: f64, scale: f64) -> Option<f64> {
        let (s, c) = turn_deg.to_radians().sin_cos();
        let (cu, cv) = (u / f64::from(DOWN), v / f64::from(DOWN));
        // Only the square around the object as placed needs looking at: its border
        // lies off the object, so a bare region that runs on beyond it has a pixel
        // off the object inside it (which makes the share cheap enough to weigh every
        // rival angle with, see `search.rs`).
        let reach = self.radius * scale + 3.0;
        let span = |centre: f64, size: u32| {
            let clamp = |x: f64| x.clamp(0.0, f64::from(size)) as u32;
            clamp((centre - reach).floor())..clamp((centre + reach).ceil() + 1.0)
        };
        let mut outside = vec![false; map.count];
        for y in span(cv, map.height) {
            for x in span(cu, map.width) {
                let region = map.regions[(y * map.width + x) as usize] as usize;
                if region > 0 && !outside[region] && self.off_object((x, y), (cu, cv), (s, c), scale) {
                    outside[region] = true;
                }
            }
        }
        let (mut seen, mut bare) = (0usize, 0usize);
        for &(dx, dy) in &self.points {
            let (dx, dy) = (f64::from(dx) * scale, f64::from(dy) * scale);
            // Turned as the correlation turns a template offset (`score.rs`).
            let x = cu + c * dx + s * dy;
            let y = cv - s * dx + c * dy;
            if x < 0.0 || y < 0.0 || x >= f64::from(map.width) || y >= f64::from(map.height) {
                continue;
            }
            seen += 1;
            if outside[map.regions[y as usize * map.width as usize + x as usize] as usize] {
                bare += 1;
            }
        }
        (seen > 0).then(|| bare as f64 / seen as f64)
    }
}

/// `image` at the comparison's scale (each pixel the mean of a `DOWN` × `DOWN`
/// block; a partial block at the right or bottom edge is left out), blurred, as
/// f32 in [0, 1]. Block means, not a resampling filter: the blur that follows does
/// the smoothing, and a filtered resize cost 5-10 ms an image (bench/RESULTS.md).
/// Not `imageops::thumbnail`, the library's block means: it rounds each mean to the
/// pixel type (u8 here), and on f32 pixels adds half the block's count before dividing.
fn reduced(image: &RgbImage) -> Rgb32 {
    let (width, height) = (image.width() / DOWN, image.height() / DOWN);
    let mut sums = vec![[0u32; 3]; (width * height) as usize];
    for (y, row) in image.rows().enumerate().take((height * DOWN) as usize) {
        let line = &mut sums[(y / DOWN as usize) * width as usize..][..width as usize];
        for (x, p) in row.enumerate().take((width * DOWN) as usize) {
            let sum = &mut line[x / DOWN as usize];
            for c in 0..3 {
                sum[c] += u32::from(p[c]);
            }
        }
    }
    let scale = 1.0 / (255.0 * (DOWN * DOWN) as f32);
    let small = Rgb32::from_fn(width, height, |x, y| {
        let sum = sums[(y * width + x) as usize];
        Rgb(sum.map(|v| v as f32 * scale))
    });
    gaussian_blur_f32(&small, BLUR_SIGMA)
}

/// The gain of channel `c` taking the background to the image: the median ratio,
/// then twice least squares on the `PLATFORM_SHARE` of pixels the last gain
/// explains best. A gain alone, not a gain and an offset: the platform's values
/// span too narrow a range for an offset to be told from a gain (a felt's blurred
/// values vary by a few per cent), and over that range a contrast or gamma change
/// is a gain too.
fn robust_gain(background: &Rgb32, image: &Rgb32, c: usize) -> f32 {
    let pairs: Vec<(f32, f32)> = background.pixels().zip(image.pixels()).map(|(b, i)| (b[c], i[c])).collect();
    let mut ratios: Vec<f32> = pairs.iter().filter(|p| p.0 > 1e-3).map(|&(b, i)| i / b).collect();
    if ratios.is_empty() {
        return 1.0;
    }
    let middle = ratios.len() / 2;
    let mut gain = *ratios.select_nth_unstable_by(middle, f32::total_cmp).1;
    for _ in 0..2 {
        let residual = |&(b, i): &(f32, f32)| (i - gain * b).abs();
        let mut residuals: Vec<f32> = pairs.iter().map(residual).collect();
        let k = ((pairs.len() as f64 * PLATFORM_SHARE) as usize).min(pairs.len() - 1);
        let cut = *residuals.select_nth_unstable_by(k, f32::total_cmp).1;
        let (bi, bb) = pairs
            .iter()
            .filter(|p| residual(p) <= cut)
            .fold((0.0f64, 0.0f64), |(bi, bb), &(b, i)| (bi + f64::from(b * i), bb + f64::from(b * b)));
        if bb <= 1e-12 {
            break;
        }
        gain = (bi / bb) as f32;
    }
    gain
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 320;
    const H: u32 = 240;

    /// A felt-like platform: a fine two-tone texture on a slow ramp.
    fn platform(x: u32, y: u32) -> [f32; 3] {
        let grain = 0.03 * ((x as f32 * 1.7).sin() * (y as f32 * 2.3).cos());
        let ramp = 0.9 + 0.1 * y as f32 / H as f32;
        [(0.30 + grain) * ramp, (0.35 + grain) * ramp, (0.45 + grain) * ramp]
    }

    /// Whether (x, y) lies on a 120 × 40 block centred at (u, v), its length at
    /// `theta_deg` counter-clockwise on screen.
    fn on_block(x: u32, y: u32, (u, v, theta_deg): (f64, f64, f64)) -> bool {
        let (s, c) = theta_deg.to_radians().sin_cos();
        let (dx, dy) = (f64::from(x) + 0.5 - u, f64::from(y) + 0.5 - v);
        let (a, b) = (c * dx - s * dy, s * dx + c * dy);
        a.abs() < 60.0 && b.abs() < 20.0
    }

    /// The platform under `gain` and `offset`, the block at `pose` (wood colour), and
    /// every pixel with x ≥ `plate_from` under an orange plate, a third of the view.
    fn scene(pose: (f64, f64, f64), gain: f32, offset: f32, plate_from: u32) -> RgbImage {
        RgbImage::from_fn(W, H, |x, y| {
            let value = if x >= plate_from && y > 40 && y < 200 {
                [0.9, 0.45, 0.1]
            } else if on_block(x, y, pose) {
                // A stamp of the platform's own colour in the middle of the block.
                if (f64::from(x) + 0.5 - pose.0).hypot(f64::from(y) + 0.5 - pose.1) < 16.0 {
                    platform(x, y)
                } else {
                    [0.75, 0.6, 0.4]
                }
            } else {
                platform(x, y)
            };
            Rgb(value.map(|v| ((gain * v + offset).clamp(0.0, 1.0) * 255.0).round() as u8))
        })
    }

    /// The platform alone, as a data set's `background.png` shows it.
    fn platform_background() -> Background {
        Background::new(&RgbImage::from_fn(W, H, |x, y| Rgb(platform(x, y).map(|v| (v * 255.0).round() as u8))))
    }

    fn footprint(pose: (f64, f64, f64)) -> Footprint {
        let mask = GrayImage::from_fn(W, H, |x, y| Luma([if on_block(x, y, pose) { 255 } else { 0 }]));
        Footprint::new(&mask, (pose.0, pose.1))
    }

    #[test]
    fn a_block_half_under_a_plate_lies_on_no_bare_platform_but_slid_off_it_does() {
        let footprint = footprint((150.0, 120.0, 0.0));
        let background = platform_background();
        // Another light, the block turned 20° and its right end under the plate. Its
        // stamp looks like the platform but is enclosed by the block: not bare.
        let truth = (160.0, 115.0, 20.0);
        let map = background.compare(&scene(truth, 1.3, -0.05, 180));
        let at = |u: f64, v: f64, theta: f64| footprint.bare_share(&map, (u, v), theta, 1.0).unwrap();
        assert!(at(truth.0, truth.1, truth.2) < 0.01, "{}", at(truth.0, truth.1, truth.2));
        // Slid 30 px along itself, away from the plate: its left end on the felt. The
        // footprint is inset 4 px, the blur spreads the block's end over about 8 more,
        // so some 18 of the footprint's 112 px of length are bare.
        let (s, c) = 20f64.to_radians().sin_cos();
        let slid = at(truth.0 - 30.0 * c, truth.1 + 30.0 * s, truth.2);
        assert!((0.12..0.22).contains(&slid), "{slid}");
        // Turned 25° about its centre, the free end's corners move onto the felt, but
        // by less than the blur's reach for most of them: a weak sign of a turn.
        let turned = at(truth.0, truth.1, truth.2 + 25.0);
        assert!(turned > 0.0 && turned < slid, "{turned}");
        // Wholly on the felt.
        assert!(at(60.0, 200.0, 0.0) > 0.95);
        // Out of view: nothing to tell.
        assert_eq!(footprint.bare_share(&map, (-500.0, -500.0), 0.0, 1.0), None);
    }

    /// [`Footprint::bare_share`] with every bare region of the whole image looked at
    /// for a pixel off the object: what the square around the object must agree with.
    fn bare_share_over_the_whole_image(
        footprint: &Footprint,
        map: &BareMap,
        (u, v): (f64, f64),
        turn_deg: f64,
        scale: f64,
    ) -> Option<f64> {
        let (s, c) = turn_deg.to_radians().sin_cos();
        let (cu, cv) = (u / f64::from(DOWN), v / f64::from(DOWN));
        let mut outside = vec![false; map.count];
        for (i, &region) in map.regions.iter().enumerate() {
            let at = (i as u32 % map.width, i as u32 / map.width);
            outside[region as usize] |= region > 0 && footprint.off_object(at, (cu, cv), (s, c), scale);
        }
        let inside = |&(dx, dy): &(f32, f32)| {
            let (dx, dy) = (f64::from(dx) * scale, f64::from(dy) * scale);
            let (x, y) = (cu + c * dx + s * dy, cv - s * dx + c * dy);
            (x >= 0.0 && y >= 0.0 && x < f64::from(map.width) && y < f64::from(map.height))
                .then(|| outside[map.regions[y as usize * map.width as usize + x as usize] as usize])
        };
        let seen: Vec<bool> = footprint.points.iter().filter_map(inside).collect();
        (!seen.is_empty()).then(|| seen.iter().filter(|&&b| b).count() as f64 / seen.len() as f64)
    }

    #[test]
    fn the_square_around_the_object_tells_the_same_share_as_the_whole_image() {
        let footprint = footprint((150.0, 120.0, 0.0));
        let background = platform_background();
        // The plate cuts the platform into regions, some enclosed by the block.
        let map = background.compare(&scene((160.0, 115.0, 20.0), 0.8, 0.02, 180));
        for (u, v) in [(160.0, 115.0), (130.0, 130.0), (200.0, 100.0), (20.0, 20.0), (310.0, 230.0)] {
            for turn in [0.0, 20.0, 33.0, 90.0, 160.0] {
                for scale in [0.97, 1.0, 1.04] {
                    assert_eq!(
                        footprint.bare_share(&map, (u, v), turn, scale),
                        bare_share_over_the_whole_image(&footprint, &map, (u, v), turn, scale),
                        "at ({u}, {v}), turned {turn}°, scale {scale}"
                    );
                }
            }
        }
    }
}
