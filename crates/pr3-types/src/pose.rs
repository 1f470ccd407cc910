//! The 3-DoF object pose in an image.

use serde::{Deserialize, Serialize};

/// An object's pose in image space: the reference point (u right, v down, pixels,
/// origin at the top-left pixel corner) and the forward-axis direction `theta_deg`,
/// counter-clockwise on screen from +u toward -v, in [0, 360).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImagePose {
    pub u: f64,
    pub v: f64,
    pub theta_deg: f64,
}

impl ImagePose {
    /// Creates a pose, wrapping the angle into [0, 360).
    pub fn new(u: f64, v: f64, theta_deg: f64) -> Self {
        Self { u, v, theta_deg: crate::wrap_deg_360(theta_deg) }
    }

    /// Rescales the position from one image size to another (per axis, as a plain
    /// resize does) and corrects the angle for a non-uniform aspect change, so that a
    /// direction in the source image stays the same physical direction.
    pub fn rescaled(&self, from: (u32, u32), to: (u32, u32)) -> Self {
        let sx = to.0 as f64 / from.0 as f64;
        let sy = to.1 as f64 / from.1 as f64;
        let t = self.theta_deg.to_radians();
        // Direction (cos t, -sin t) in (u, v); scaling stretches it per axis.
        let theta = (t.sin() * sy).atan2(t.cos() * sx).to_degrees();
        Self::new(self.u * sx, self.v * sy, theta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rescale_uniform_keeps_angle_and_scales_position() {
        let p = ImagePose::new(448.0, 300.0, 33.0).rescaled((896, 600), (224, 150));
        assert!((p.u - 112.0).abs() < 1e-9 && (p.v - 75.0).abs() < 1e-9);
        assert!((p.theta_deg - 33.0).abs() < 1e-9);
    }

    #[test]
    fn rescale_non_uniform_bends_diagonal() {
        // Halving only the height flattens a 45 degree direction.
        let p = ImagePose::new(10.0, 10.0, 45.0).rescaled((100, 100), (100, 50));
        assert!((p.theta_deg - 0.5f64.atan().to_degrees()).abs() < 1e-9);
        let back = p.rescaled((100, 50), (100, 100));
        assert!((back.theta_deg - 45.0).abs() < 1e-9);
    }
}
