//! Closed-form inverse kinematics of the UR arms (three parallel middle axes and a
//! spherical-free wrist), after Hawkins: θ1 from the wrist centre's projection (two
//! branches), θ5 from the flange axis (two), θ6 from the orientation, then a planar
//! two-link solution for θ2, θ3 (two) and θ4 by subtraction: up to 8 solutions.

use crate::dh::DhParams;
use crate::Joints;
use nalgebra::{Isometry3, Matrix4, Vector4};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// The UR5e's joint range, every joint: ±360°.
pub const JOINT_LIMIT_RAD: f64 = TAU;
/// Slack for cosines a rounding step beyond ±1.
const EPS: f64 = 1e-10;
/// |sin θ5| under this is the wrist singularity, where θ6 is free.
const SINGULAR: f64 = 1e-9;

/// Why no joint solution exists.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The pose is out of the arm's reach (or needs the wrist through itself).
    #[error("TCP pose {pose:?} is out of reach: {why}")]
    Unreachable { pose: [f64; 6], why: &'static str },
    /// Solutions exist but none within the joint limits.
    #[error("TCP pose {pose:?}: all {count} solutions leave the joint limits (±{limit_deg}°)")]
    OutsideLimits { pose: [f64; 6], count: usize, limit_deg: f64 },
}

impl DhParams {
    /// Every joint solution for the flange pose `flange`, angles in (−π, π].
    /// `q6_free` is used for θ6 at the wrist singularity (sin θ5 = 0).
    pub fn inverse_all(&self, flange: &Isometry3<f64>, q6_free: f64) -> Result<Vec<Joints>, IkError> {
        let pose = crate::TcpPose::from_isometry(flange).0;
        let t = flange.to_homogeneous();
        let (d4, d6) = (self.d[3], self.d[5]);
        let (a2, a3) = (self.a[1], self.a[2]);
        // Wrist centre: back from the flange along its z axis.
        let p05 = t * Vector4::new(0.0, 0.0, -d6, 1.0);
        let r = p05.x.hypot(p05.y);
        if r < d4 - EPS {
            return Err(IkError::Unreachable {
                pose,
                why: "the wrist centre lies inside the shoulder offset cylinder",
            });
        }
        let psi = p05.y.atan2(p05.x);
        let phi = (d4 / r).min(1.0).acos();
        let mut out = Vec::with_capacity(8);
        for q1 in [psi + phi + FRAC_PI_2, psi - phi + FRAC_PI_2] {
            let (s1, c1) = q1.sin_cos();
            let cos5 = (t[(0, 3)] * s1 - t[(1, 3)] * c1 - d4) / d6;
            if cos5.abs() > 1.0 + EPS {
                continue;
            }
            let q5_base = cos5.clamp(-1.0, 1.0).acos();
            for q5 in [q5_base, -q5_base] {
                let s5 = q5.sin();
                let q6 = if s5.abs() < SINGULAR {
                    q6_free
                } else {
                    // The flange's x and y axes (base frame) against the direction
                    // (s1, −c1) across the shoulder, over sin θ5 (Hawkins' θ6).
                    let (x, y) = (t.column(0), t.column(1));
                    ((-y.x * s1 + y.y * c1) / s5).atan2((x.x * s1 - x.y * c1) / s5)
                };
                // The planar part: frame 4 seen from frame 1.
                let t14 = inv(&self.link(0, q1)) * t * inv(&self.link(5, q6)) * inv(&self.link(4, q5));
                let (px, py) = (t14[(0, 3)], t14[(1, 3)]);
                let cos3 = (px * px + py * py - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
                if cos3.abs() > 1.0 + EPS {
                    continue;
                }
                let q3_base = cos3.clamp(-1.0, 1.0).acos();
                for q3 in [q3_base, -q3_base] {
                    let q2 = py.atan2(px) - (a3 * q3.sin()).atan2(a2 + a3 * q3.cos());
                    let t34 = inv(&(self.link(1, q2) * self.link(2, q3))) * t14;
                    let q4 = t34[(1, 0)].atan2(t34[(0, 0)]);
                    out.push([q1, q2, q3, q4, q5, q6].map(wrap));
                }
            }
        }
        if out.is_empty() {
            return Err(IkError::Unreachable { pose, why: "beyond the reach of the upper arm and forearm" });
        }
        Ok(out)
    }

    /// Every solution with each joint at its 2π-equivalent nearest `reference`
    /// within the limits (solutions that cannot be left out), or why there is none.
    fn solutions_near(&self, flange: &Isometry3<f64>, reference: &Joints) -> Result<Vec<Joints>, IkError> {
        let all = self.inverse_all(flange, reference[5])?;
        let count = all.len();
        let near: Vec<Joints> = all
            .into_iter()
            .filter_map(|q| {
                let mut near = [0.0; 6];
                for j in 0..6 {
                    near[j] = nearest_equivalent(q[j], reference[j])?;
                }
                Some(near)
            })
            .collect();
        if near.is_empty() {
            return Err(IkError::OutsideLimits {
                pose: crate::TcpPose::from_isometry(flange).0,
                count,
                limit_deg: JOINT_LIMIT_RAD.to_degrees(),
            });
        }
        Ok(near)
    }

    /// The solution nearest `current` (largest single joint move smallest), each
    /// joint taken at the 2π-equivalent nearest its current angle within the limits.
    pub fn inverse_nearest(&self, flange: &Isometry3<f64>, current: &Joints) -> Result<Joints, IkError> {
        let cost = |q: &Joints| q.iter().zip(current).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let near = self.solutions_near(flange, current)?;
        Ok(*near.iter().min_by(|a, b| cost(a).total_cmp(&cost(b))).expect("not empty"))
    }

    /// The solution in the configuration of `taught`: the same elbow (sign of θ3)
    /// and wrist (sign of sin θ5) branch, and of those the one whose shoulder,
    /// elbow and wrist 1-2 joints change least (so the shoulder branch stays too),
    /// base and wrist 3 taken at their 2π-equivalents nearest `taught`. It is where
    /// a straight-line move from a pose in that configuration ends, however far
    /// base and wrist 3 turn on the way (which [`Self::inverse_nearest`], ranking by
    /// the largest move of any joint, trades for a flip of the arm). When no
    /// solution has the taught branch, the nearest of the others is returned: the
    /// caller sees the flip in its signs.
    pub fn inverse_in_configuration(&self, flange: &Isometry3<f64>, taught: &Joints) -> Result<Joints, IkError> {
        let near = self.solutions_near(flange, taught)?;
        let branch = |q: &Joints| (q[2] >= 0.0, q[4].sin() >= 0.0);
        let change =
            |q: &Joints, joints: std::ops::Range<usize>| joints.map(|j| (q[j] - taught[j]).abs()).fold(0.0, f64::max);
        let rank = |a: &&Joints, b: &&Joints| {
            change(a, 1..5).total_cmp(&change(b, 1..5)).then(change(a, 0..6).total_cmp(&change(b, 0..6)))
        };
        let same_branch = near.iter().filter(|q| branch(q) == branch(taught)).min_by(rank);
        Ok(*same_branch.or_else(|| near.iter().min_by(rank)).expect("not empty"))
    }
}

/// The angle q + 2πk nearest `current` inside the joint limits, if any.
fn nearest_equivalent(q: f64, current: f64) -> Option<f64> {
    let k = ((current - q) / TAU).round();
    [k - 1.0, k, k + 1.0]
        .into_iter()
        .map(|k| q + k * TAU)
        .filter(|a| a.abs() <= JOINT_LIMIT_RAD + 1e-12)
        .min_by(|a, b| (a - current).abs().total_cmp(&(b - current).abs()))
}

fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

fn inv(m: &Matrix4<f64>) -> Matrix4<f64> {
    // Rigid: transpose the rotation, rotate the translation back.
    let r = m.fixed_view::<3, 3>(0, 0).transpose();
    let p = -(r * m.fixed_view::<3, 1>(0, 3));
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&p);
    out
}
