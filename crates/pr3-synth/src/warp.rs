//! Warping grayscale frames by a similarity transform.

use crate::Similarity;
use pr3_types::GrayFrame;

/// What a warp shows where the source has no pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Border {
    /// Mirror the source (textures such as the platform background).
    Reflect,
    /// Zero (masks and heatmaps).
    Zero,
}

/// Warps `src` into a `width`×`height` frame so that a source point p lands at
/// `transform(p)`. Sampling is bilinear at pixel centres.
pub fn warp(src: &GrayFrame, transform: &Similarity, width: u32, height: u32, border: Border) -> GrayFrame {
    // Inverse mapping: every output pixel centre looks up its source position. The
    // source position is affine in the output position, so step it incrementally.
    let inv = transform.inverse();
    let m = inv.matrix();
    let (a, b, c) = (m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32);
    let (d, e, f) = (m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32);
    let mut out = Vec::with_capacity((width * height) as usize);
    for y in 0..height {
        let yc = y as f32 + 0.5;
        for x in 0..width {
            let xc = x as f32 + 0.5;
            let sx = a * xc + b * yc + c;
            let sy = d * xc + e * yc + f;
            out.push(match border {
                Border::Reflect => src.sample_reflect(sx, sy),
                Border::Zero => src.sample_zero(sx, sy),
            });
        }
    }
    GrayFrame { width, height, data: out }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_warp_is_exact_and_shift_moves_content() {
        let mut src = GrayFrame::filled(8, 6, 0.0);
        src.data[2 * 8 + 3] = 1.0; // pixel (3, 2)
        let same = warp(&src, &Similarity::identity(), 8, 6, Border::Zero);
        assert_eq!(same, src);
        let shift = Similarity::about((0.0, 0.0), (2.0, 1.0), 0.0, 1.0);
        let moved = warp(&src, &shift, 8, 6, Border::Zero);
        assert!((moved.at(5, 3) - 1.0).abs() < 1e-6);
        assert!(moved.at(3, 2).abs() < 1e-6);
    }
}
