//! Keypoint heatmaps: rendering Gaussians and locating their peaks.

use pr3_types::GrayFrame;

/// Renders an unnormalised Gaussian (peak 1) of standard deviation `sigma` pixels
/// centred at continuous image coordinates `(u, v)`.
pub fn render_gaussian(width: u32, height: u32, u: f64, v: f64, sigma: f64) -> GrayFrame {
    let inv = 1.0 / (2.0 * sigma * sigma);
    let mut frame = GrayFrame::filled(width, height, 0.0);
    for y in 0..height {
        let dy = y as f64 + 0.5 - v;
        for x in 0..width {
            let dx = x as f64 + 0.5 - u;
            frame.data[(y * width + x) as usize] = (-(dx * dx + dy * dy) * inv).exp() as f32;
        }
    }
    frame
}

pub use pr3_types::peak::{find_peak, Peak};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_of_rendered_gaussian_is_sub_pixel_exact() {
        let h = render_gaussian(40, 30, 17.3, 11.8, 2.0);
        let p = find_peak(&h, 4).unwrap();
        assert!((p.u - 17.3).abs() < 1e-3, "u {}", p.u);
        assert!((p.v - 11.8).abs() < 1e-3, "v {}", p.v);
        assert!(p.value > 0.9);
    }
}
