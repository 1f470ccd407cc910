//! The pinhole camera: intrinsics, projection of camera-frame points to pixels and
//! the ray through a pixel. Camera frame: x right, y down, z along the optical axis;
//! pixel coordinates as in the data sets: u right, v down, origin at the top-left
//! pixel corner, so pixel (i, j) has its centre at (i + 0.5, j + 0.5).

use nalgebra::{Point3, Vector3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Pinhole {
    /// The pixel a camera-frame point projects to; `None` behind the camera (or on
    /// its plane), where a pinhole sees nothing.
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-9).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The direction (camera frame, z = 1) of the ray through pixel position (u, v).
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Whether pixel position (u, v) lies on the sensor.
    pub fn contains(&self, u: f64, v: f64) -> bool {
        (0.0..self.width as f64).contains(&u) && (0.0..self.height as f64).contains(&v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAMERA: Pinhole = Pinhole { fx: 2400.0, fy: 2300.0, cx: 448.0, cy: 300.0, width: 896, height: 600 };

    #[test]
    fn projects_by_the_pinhole_equations() {
        // 0.1 m right, 0.05 m down, 1 m ahead: u = 2400 * 0.1 + 448, v = 2300 * 0.05 + 300.
        let (u, v) = CAMERA.project(&Point3::new(0.1, 0.05, 1.0)).unwrap();
        assert!((u - 688.0).abs() < 1e-9 && (v - 415.0).abs() < 1e-9, "({u}, {v})");
        assert_eq!(CAMERA.project(&Point3::new(0.1, 0.05, -1.0)), None);
    }

    #[test]
    fn a_point_on_a_pixel_ray_projects_back_to_that_pixel() {
        for (u, v) in [(0.5, 0.5), (895.5, 599.5), (123.25, 456.75)] {
            let p = Point3::from(CAMERA.ray(u, v) * 0.87);
            let (pu, pv) = CAMERA.project(&p).unwrap();
            assert!((pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9);
        }
    }
}
