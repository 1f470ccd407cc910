//! The scene's textures as float planes, sampled bilinearly at the nominal view's
//! pixel coordinates (pixel centres at integer + 0.5, as everywhere in PR3).

use image::{GrayImage, RgbImage};
use pr3_types::GrayFrame;

pub(super) struct Textures {
    object: [GrayFrame; 3],
    /// Object coverage in [0, 1].
    mask: GrayFrame,
    background: [GrayFrame; 3],
}

impl Textures {
    pub(super) fn new(object: &RgbImage, mask: &GrayImage, background: &RgbImage) -> Self {
        let alpha = GrayFrame {
            width: mask.width(),
            height: mask.height(),
            data: mask.pixels().map(|p| f32::from(p.0[0]) / 255.0).collect(),
        };
        Self { object: channels(object), mask: alpha, background: channels(background) }
    }

    /// The annotated image's colour (0-255); black outside it, where the mask is 0.
    pub(super) fn object(&self, u: f32, v: f32) -> [f64; 3] {
        self.object.each_ref().map(|c| f64::from(c.sample_zero(u, v)))
    }

    pub(super) fn mask(&self, u: f32, v: f32) -> f64 {
        f64::from(self.mask.sample_zero(u, v))
    }

    /// The platform's colour (0-255), mirrored beyond the background image so the
    /// platform goes on seamlessly wherever the camera looks.
    pub(super) fn background(&self, u: f32, v: f32) -> [f64; 3] {
        self.background.each_ref().map(|c| f64::from(c.sample_reflect(u, v)))
    }
}

fn channels(image: &RgbImage) -> [GrayFrame; 3] {
    [0, 1, 2].map(|c| GrayFrame {
        width: image.width(),
        height: image.height(),
        data: image.pixels().map(|p| f32::from(p.0[c])).collect(),
    })
}
