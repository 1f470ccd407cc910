//! TCP poses as the controller writes them.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// p[x, y, z, rx, ry, rz]: position in metres and a rotation vector (axis × angle,
/// radians) in the robot base frame, the layout of RTDE `actual_TCP_pose` and URScript.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TcpPose(pub [f64; 6]);

impl TcpPose {
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let r = iso.rotation.scaled_axis();
        Self([t.x, t.y, t.z, r.x, r.y, r.z])
    }

    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [x, y, z, rx, ry, rz] = self.0;
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_scaled_axis(Vector3::new(rx, ry, rz)))
    }

    /// Distance (m) and rotation angle (rad) between two poses.
    pub fn error_to(&self, other: &TcpPose) -> (f64, f64) {
        let (a, b) = (self.to_isometry(), other.to_isometry());
        ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation))
    }
}
