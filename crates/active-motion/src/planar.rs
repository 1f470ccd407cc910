//! Placements on the platform and the planar rigid motion D between two of them
//! (eq. 11), applied to TCP poses (eq. 12).

use nalgebra::{Isometry3, Rotation2, Translation3, UnitQuaternion, Vector2, Vector3};
use ur_kinematics::TcpPose;

/// An object's placement: its reference point (x, y, metres, base frame) and its
/// forward axis' angle α about the base z axis (rad, from +x toward +y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose {
    pub x: f64,
    pub y: f64,
    pub alpha: f64,
}

/// D: a rotation by `angle` about the base z axis, then a translation in the
/// platform plane; p ↦ R(angle)·p + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarMotion {
    pub angle: f64,
    pub translation: Vector2<f64>,
}

fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

impl PlanarMotion {
    pub const IDENTITY: Self = Self { angle: 0.0, translation: Vector2::new(0.0, 0.0) };

    /// The motion that takes the object from its taught placement `reference`
    /// (T) to the measured one `current` (R), eq. 11: Δα = α_R − α_T (taken in
    /// (−180°, 180°]), t = p_R − R(Δα)·p_T. For a symmetric object the caller
    /// chooses which of its equivalent angles α_R is.
    pub fn between(reference: &PlanarPose, current: &PlanarPose) -> Self {
        let angle = wrap_pi(current.alpha - reference.alpha);
        let r = Rotation2::new(angle);
        let translation = Vector2::new(current.x, current.y) - r * Vector2::new(reference.x, reference.y);
        Self { angle, translation }
    }

    pub fn apply_point(&self, p: Vector2<f64>) -> Vector2<f64> {
        Rotation2::new(self.angle) * p + self.translation
    }

    pub fn apply_placement(&self, p: &PlanarPose) -> PlanarPose {
        let xy = self.apply_point(Vector2::new(p.x, p.y));
        PlanarPose { x: xy.x, y: xy.y, alpha: wrap_pi(p.alpha + self.angle) }
    }

    /// D as a transform of space: the rotation about the base z axis, the
    /// translation in the plane, z unchanged.
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.translation.x, self.translation.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.angle),
        )
    }

    /// The adapted viewpoint P_A = D·P_T (eq. 12): the taught TCP pose moved with
    /// the object, position (p_A = R p_T + t) and orientation (every axis turned by
    /// R, n_A = R n_T among them), so the camera sees the object as it was taught.
    pub fn adapt(&self, taught: &TcpPose) -> TcpPose {
        TcpPose::from_isometry(&(self.isometry() * taught.to_isometry()))
    }

    /// `self` after `first`: p ↦ self(first(p)).
    pub fn after(&self, first: &PlanarMotion) -> PlanarMotion {
        let r = Rotation2::new(self.angle);
        PlanarMotion { angle: wrap_pi(self.angle + first.angle), translation: r * first.translation + self.translation }
    }

    pub fn inverse(&self) -> PlanarMotion {
        let r_inv = Rotation2::new(-self.angle);
        PlanarMotion { angle: -self.angle, translation: -(r_inv * self.translation) }
    }
}
