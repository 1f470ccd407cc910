//! One-click annotation: the annotated image's foreground mask derived from the
//! image and the empty platform (background) taken from the same viewpoint, so
//! that a person only clicks the pose.
//!
//! The object is where the image differs from the background, except, in a colour
//! image, where it only darkens it evenly in every channel: that is the object's
//! shadow, which must not become part of the template (a monochrome image cannot
//! tell a shadow from a dark part, and keeps both). The largest such region, closed and with its holes
//! filled, is the object.

use image::{DynamicImage, GenericImageView, GrayImage, Luma, RgbImage};
use imageproc::distance_transform::Norm;
use imageproc::region_labelling::{connected_components, Connectivity};

/// Smallest difference (8-bit levels, after smoothing) counted as a change, so
/// that sensor noise on an empty platform never makes an object.
const MIN_CHANGE: u8 = 20;
/// A shadow keeps the platform's colour and darkens it: every channel's ratio to
/// the background lies in this range and the ratios agree to `SHADOW_SPREAD`.
/// Darker than the lower bound is a dark part of the object (shape_b's dark band
/// is lost to the "shadow" at 0.3, kept from 0.4); the five data sets' annotated
/// images give the same masks for bounds from 0.4 to 0.6 (IoU 0.988-0.996 with
/// the drawn masks, `examples/derive_mask.rs`).
const SHADOW_RATIO: std::ops::Range<f32> = 0.45..0.97;
const SHADOW_SPREAD: f32 = 0.1;
/// Noise suppression before differencing (px).
const SMOOTHING_SIGMA: f32 = 1.5;

/// Why no mask could be derived.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MaskError {
    #[error("the image is {image:?} but the background is {background:?}: they must come from the same camera")]
    SizeMismatch { image: (u32, u32), background: (u32, u32) },
    #[error(
        "the image differs from the background in only {pixels} pixels: is the object in view, and the background \
         the empty platform of the same viewpoint?"
    )]
    NoObject { pixels: usize },
    #[error(
        "{percent:.0}% of the image differs from the background: the background is probably not the empty \
         platform of this viewpoint (lighting or camera moved); upload a mask instead"
    )]
    TooLarge { percent: f64 },
}

/// The foreground mask (255 = object) of `image` against the empty platform
/// `background`.
pub fn derive_mask(image: &DynamicImage, background: &DynamicImage) -> Result<GrayImage, MaskError> {
    let (w, h) = image.dimensions();
    if background.dimensions() != (w, h) {
        return Err(MaskError::SizeMismatch { image: (w, h), background: background.dimensions() });
    }
    let smooth = |i: &DynamicImage| -> RgbImage { imageproc::filter::gaussian_blur_f32(&i.to_rgb8(), SMOOTHING_SIGMA) };
    let (object, platform) = (smooth(image), smooth(background));
    // A shadow is told from a dark part only by colour: in a monochrome view every
    // darker pixel may be the object.
    let colour = is_colour(&platform);
    let change = GrayImage::from_fn(w, h, |x, y| {
        Luma([change_at(&object.get_pixel(x, y).0, &platform.get_pixel(x, y).0, colour)])
    });
    let area = (w as usize * h as usize).max(1);
    // Most of the view changed: not this viewpoint's empty platform (or the light
    // changed), and Otsu's split of it would be meaningless.
    let changed_anywhere = change.pixels().filter(|p| p.0[0] >= MIN_CHANGE).count();
    if changed_anywhere * 2 > area {
        return Err(MaskError::TooLarge { percent: 100.0 * changed_anywhere as f64 / area as f64 });
    }
    let level = imageproc::contrast::otsu_level(&change).max(MIN_CHANGE);
    let mut changed = imageproc::contrast::threshold(&change, level, imageproc::contrast::ThresholdType::Binary);
    // Close gaps, then drop specks, at radii that follow the image size (3 and 2 px
    // at 600 rows) so that a small image keeps its object's thin parts.
    let radius = |per_rows: u32| (h / per_rows).clamp(1, 4) as u8;
    imageproc::morphology::close_mut(&mut changed, Norm::LInf, radius(200));
    imageproc::morphology::open_mut(&mut changed, Norm::LInf, radius(300));
    let mask = fill_holes(&largest_region(&changed));
    let pixels = mask.pixels().filter(|p| p.0[0] > 0).count();
    if pixels < area / 2000 + 16 {
        return Err(MaskError::NoObject { pixels });
    }
    if pixels * 2 > area {
        return Err(MaskError::TooLarge { percent: 100.0 * pixels as f64 / area as f64 });
    }
    Ok(mask)
}

/// Whether an image has colour: its channels differ by at least 3 levels on
/// average (a grey platform seen in colour still does; a monochrome camera's
/// image, stored as RGB, does not).
fn is_colour(image: &RgbImage) -> bool {
    let spread: u64 = image.pixels().map(|p| (p.0.iter().max().unwrap() - p.0.iter().min().unwrap()) as u64).sum();
    spread >= 3 * (image.width() as u64 * image.height() as u64)
}

/// How much a pixel changed from the background; 0 where, in colour, the change
/// is a shadow.
fn change_at(object: &[u8; 3], platform: &[u8; 3], colour: bool) -> u8 {
    let difference = (0..3).map(|c| object[c].abs_diff(platform[c])).max().unwrap_or(0);
    if !colour {
        return difference;
    }
    let ratios = [0, 1, 2].map(|c| (object[c] as f32 + 1.0) / (platform[c] as f32 + 1.0));
    let (lo, hi) = ratios.iter().fold((f32::MAX, f32::MIN), |(a, b), &r| (a.min(r), b.max(r)));
    let mean = ratios.iter().sum::<f32>() / 3.0;
    if SHADOW_RATIO.contains(&mean) && hi - lo < SHADOW_SPREAD * mean.max(0.5) {
        return 0;
    }
    difference
}

/// The largest 8-connected foreground region of a binary image.
fn largest_region(binary: &GrayImage) -> GrayImage {
    let labels = connected_components(binary, Connectivity::Eight, Luma([0u8]));
    let mut sizes = std::collections::HashMap::<u32, usize>::new();
    for label in labels.pixels().map(|p| p.0[0]).filter(|&l| l > 0) {
        *sizes.entry(label).or_default() += 1;
    }
    let Some((&biggest, _)) = sizes.iter().max_by_key(|(label, size)| (**size, std::cmp::Reverse(**label))) else {
        return GrayImage::new(binary.width(), binary.height());
    };
    GrayImage::from_fn(binary.width(), binary.height(), |x, y| {
        Luma([if labels.get_pixel(x, y).0[0] == biggest { 255 } else { 0 }])
    })
}

/// The region with every background pocket that does not reach the border filled.
fn fill_holes(region: &GrayImage) -> GrayImage {
    let (w, h) = region.dimensions();
    let outside = GrayImage::from_fn(w, h, |x, y| Luma([255 - region.get_pixel(x, y).0[0]]));
    let labels = connected_components(&outside, Connectivity::Four, Luma([0u8]));
    let mut open = std::collections::HashSet::new();
    for x in 0..w {
        open.extend([labels.get_pixel(x, 0).0[0], labels.get_pixel(x, h - 1).0[0]]);
    }
    for y in 0..h {
        open.extend([labels.get_pixel(0, y).0[0], labels.get_pixel(w - 1, y).0[0]]);
    }
    GrayImage::from_fn(w, h, |x, y| {
        let label = labels.get_pixel(x, y).0[0];
        Luma([if label == 0 || !open.contains(&label) { 255 } else { 0 }])
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn duck() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/duck")
    }

    /// Intersection over union of two masks (pixels >= 128 are the object).
    fn iou(a: &GrayImage, b: &GrayImage) -> f64 {
        let (mut both, mut either) = (0usize, 0usize);
        for (p, q) in a.pixels().zip(b.pixels()) {
            let (p, q) = (p.0[0] >= 128, q.0[0] >= 128);
            both += (p && q) as usize;
            either += (p || q) as usize;
        }
        both as f64 / either.max(1) as f64
    }

    #[test]
    fn the_derived_mask_of_the_sample_matches_its_drawn_mask_without_the_shadow() {
        let image = image::open(duck().join("annotated/image.png")).unwrap();
        let background = image::open(duck().join("background.png")).unwrap();
        let drawn = image::open(duck().join("annotated/mask.png")).unwrap().to_luma8();
        let derived = derive_mask(&image, &background).unwrap();
        let overlap = iou(&derived, &drawn);
        assert!(overlap > 0.98, "IoU {overlap:.3} with the drawn mask");
    }

    #[test]
    fn an_empty_platform_or_a_wrong_background_is_refused_with_the_reason() {
        let background = image::open(duck().join("background.png")).unwrap();
        let error = derive_mask(&background, &background).unwrap_err();
        assert!(matches!(error, MaskError::NoObject { .. }), "{error}");
        let small = DynamicImage::new_rgb8(10, 10);
        let error = derive_mask(&small, &background).unwrap_err();
        assert!(error.to_string().contains("same camera"), "{error}");
        let white = DynamicImage::ImageRgb8(RgbImage::from_pixel(
            background.width(),
            background.height(),
            image::Rgb([255; 3]),
        ));
        let error = derive_mask(&white, &background).map(|_| ()).unwrap_err();
        assert!(matches!(error, MaskError::TooLarge { .. }), "{error}");
    }
}
