//! The affine camera at P0 (eq. 9) and the angle conversion (eq. 10).

use crate::PlanarPose;
use nalgebra::{Isometry3, Matrix2, Point3, Vector2};
use pr3_types::ImagePose;

/// Why a camera model cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("K = {k:?} is singular (det {det:.3e}): the image does not determine a platform point")]
    Singular { k: [[f64; 2]; 2], det: f64 },
    #[error("the camera does not see the platform plane z = {plane_z} m (the optical axis is parallel to it or points away)")]
    PlaneNotSeen { plane_z: f64 },
}

/// [u v]ᵀ = K·[x y]ᵀ + [u0 v0]ᵀ for points of the platform plane at P0 (x, y in the
/// robot base frame, metres; u, v in pixels, v down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AffineCamera {
    pub k: Matrix2<f64>,
    pub offset: Vector2<f64>,
}

/// Below this |det K| (px²/m²) the map is taken as singular; a real camera at half
/// a metre has |det K| around 10⁶.
const SINGULAR_DET: f64 = 1e-9;

impl AffineCamera {
    /// A camera model; K must be invertible.
    pub fn new(k: Matrix2<f64>, offset: Vector2<f64>) -> Result<Self, CameraError> {
        let det = k.determinant();
        if !(det.is_finite() && det.abs() > SINGULAR_DET) {
            return Err(CameraError::Singular { k: [[k[(0, 0)], k[(0, 1)]], [k[(1, 0)], k[(1, 1)]]], det });
        }
        Ok(Self { k, offset })
    }

    /// The affine approximation of a pinhole camera (intrinsics `fx, fy, cx, cy`,
    /// camera frame x right, y down, z along the optical axis; `camera` its pose in
    /// the base frame at P0) for the plane z = `plane_z`: the projection's
    /// linearisation where the optical axis meets the plane (exact when the camera
    /// looks straight down). What the recipe's heights give before any calibration.
    pub fn from_pinhole(
        (fx, fy, cx, cy): (f64, f64, f64, f64),
        camera: &Isometry3<f64>,
        plane_z: f64,
    ) -> Result<Self, CameraError> {
        let origin = camera.translation.vector;
        let axis = camera.rotation * nalgebra::Vector3::z();
        if axis.z.abs() < 1e-9 || (plane_z - origin.z) / axis.z <= 0.0 {
            return Err(CameraError::PlaneNotSeen { plane_z });
        }
        let hit = origin + axis * ((plane_z - origin.z) / axis.z);
        let to_camera = camera.inverse();
        let project = |x: f64, y: f64| {
            let p = to_camera * Point3::new(x, y, plane_z);
            Vector2::new(fx * p.x / p.z + cx, fy * p.y / p.z + cy)
        };
        // The Jacobian in closed form: d(fx X/Z)/dx = fx (X_x Z - X Z_x) / Z².
        let p = to_camera * Point3::new(hit.x, hit.y, plane_z);
        let r = to_camera.rotation.to_rotation_matrix();
        let column = |j: usize| {
            let d = r.matrix().column(j);
            Vector2::new(fx * (d.x * p.z - p.x * d.z) / (p.z * p.z), fy * (d.y * p.z - p.y * d.z) / (p.z * p.z))
        };
        let k = Matrix2::from_columns(&[column(0), column(1)]);
        let at = project(hit.x, hit.y);
        Self::new(k, at - k * Vector2::new(hit.x, hit.y))
    }

    /// The image point of platform point `xy`.
    pub fn project(&self, xy: Vector2<f64>) -> Vector2<f64> {
        self.k * xy + self.offset
    }

    /// The platform point seen at image point `uv`.
    pub fn unproject(&self, uv: Vector2<f64>) -> Vector2<f64> {
        self.k.try_inverse().expect("checked invertible") * (uv - self.offset)
    }

    /// The platform angle α (rad, from base +x toward +y) of an image direction θ
    /// (degrees, counter-clockwise on screen from +u): the direction vector maps
    /// through K⁻¹ as every displacement does. Eq. 10 is this for the paper's K,
    /// written with tangents.
    pub fn platform_angle(&self, theta_deg: f64) -> f64 {
        let t = theta_deg.to_radians();
        let d = self.k.try_inverse().expect("checked invertible") * Vector2::new(t.cos(), -t.sin());
        d.y.atan2(d.x)
    }

    /// The image angle (degrees in [0, 360)) of platform angle `alpha` (rad).
    pub fn image_angle(&self, alpha: f64) -> f64 {
        let d = self.k * Vector2::new(alpha.cos(), alpha.sin());
        pr3_types::wrap_deg_360((-d.y).atan2(d.x).to_degrees())
    }

    /// The object's placement on the platform from its image pose at P0.
    pub fn placement(&self, seen: &ImagePose) -> PlanarPose {
        let xy = self.unproject(Vector2::new(seen.u, seen.v));
        PlanarPose { x: xy.x, y: xy.y, alpha: self.platform_angle(seen.theta_deg) }
    }

    /// The image pose of a placement.
    pub fn image_pose(&self, placement: &PlanarPose) -> ImagePose {
        let uv = self.project(Vector2::new(placement.x, placement.y));
        ImagePose::new(uv.x, uv.y, self.image_angle(placement.alpha))
    }
}
