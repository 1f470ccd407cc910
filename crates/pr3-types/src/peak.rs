//! Locating the peak of a heatmap with sub-pixel precision.

use crate::GrayFrame;

/// A located heatmap peak: sub-pixel position (continuous coordinates) and height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Peak {
    pub u: f64,
    pub v: f64,
    pub value: f32,
}

/// Finds the global maximum and refines it to sub-pixel precision. Along each axis
/// a parabola through the logarithms of the three values around the maximum gives
/// the exact centre of a sampled Gaussian; where a neighbour is not positive (a
/// flat or clipped network output) the intensity-weighted centroid of the `radius`
/// neighbourhood is used instead. `None` for an empty frame.
pub fn find_peak(frame: &GrayFrame, radius: i64) -> Option<Peak> {
    let (best, &value) = frame.data.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    let (px, py) = ((best as u32 % frame.width) as i64, (best as u32 / frame.width) as i64);
    let get = |x: i64, y: i64| -> Option<f64> {
        let inside = x >= 0 && y >= 0 && x < frame.width as i64 && y < frame.height as i64;
        inside.then(|| frame.at(x as u32, y as u32) as f64).filter(|v| *v > 1e-6)
    };
    let log_parabola = |a: Option<f64>, b: Option<f64>, c: Option<f64>| -> Option<f64> {
        let (a, b, c) = (a?.ln(), b?.ln(), c?.ln());
        let curvature = a - 2.0 * b + c;
        (curvature < -1e-9).then(|| (0.5 * (a - c) / curvature).clamp(-0.5, 0.5))
    };
    let du = log_parabola(get(px - 1, py), get(px, py), get(px + 1, py));
    let dv = log_parabola(get(px, py - 1), get(px, py), get(px, py + 1));
    if let (Some(du), Some(dv)) = (du, dv) {
        return Some(Peak { u: px as f64 + 0.5 + du, v: py as f64 + 0.5 + dv, value });
    }
    let (mut sw, mut su, mut sv) = (0.0f64, 0.0f64, 0.0f64);
    for y in (py - radius).max(0)..=(py + radius).min(frame.height as i64 - 1) {
        for x in (px - radius).max(0)..=(px + radius).min(frame.width as i64 - 1) {
            let w = frame.at(x as u32, y as u32).max(0.0) as f64;
            sw += w;
            su += w * (x as f64 + 0.5);
            sv += w * (y as f64 + 0.5);
        }
    }
    if sw <= 0.0 {
        return Some(Peak { u: px as f64 + 0.5, v: py as f64 + 0.5, value });
    }
    Some(Peak { u: su / sw, v: sv / sw, value })
}
