//! Standard (classic) Denavit-Hartenberg parameters and forward kinematics.

use crate::Joints;
use nalgebra::{Isometry3, Matrix4};
use std::f64::consts::FRAC_PI_2;

/// One arm's DH table: A_i = Rot_z(θ_i)·Trans_z(d_i)·Trans_x(a_i)·Rot_x(α_i).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhParams {
    pub a: [f64; 6],
    pub d: [f64; 6],
    pub alpha: [f64; 6],
}

/// The UR5e's nominal parameters.
pub const UR5E: DhParams = DhParams {
    a: [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0],
    d: [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996],
    alpha: [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0],
};

impl DhParams {
    /// The transform of joint `i` at angle `theta`.
    pub fn link(&self, i: usize, theta: f64) -> Matrix4<f64> {
        let (st, ct) = theta.sin_cos();
        let (sa, ca) = self.alpha[i].sin_cos();
        Matrix4::new(
            ct,
            -st * ca,
            st * sa,
            self.a[i] * ct,
            st,
            ct * ca,
            -ct * sa,
            self.a[i] * st,
            0.0,
            sa,
            ca,
            self.d[i],
            0.0,
            0.0,
            0.0,
            1.0,
        )
    }

    /// The flange pose in the base frame.
    pub fn forward(&self, q: &Joints) -> Isometry3<f64> {
        let m = (0..6).fold(Matrix4::identity(), |m, i| m * self.link(i, q[i]));
        to_isometry(&m)
    }
}

/// A rigid 4×4 matrix as an isometry.
pub(crate) fn to_isometry(m: &Matrix4<f64>) -> Isometry3<f64> {
    let rotation = nalgebra::Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
    let translation = nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Isometry3::from_parts(translation, nalgebra::UnitQuaternion::from_rotation_matrix(&rotation))
}
