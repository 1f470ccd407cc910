//! UR5e kinematics: forward kinematics from the standard DH parameters, the
//! closed-form inverse (all up-to-8 solutions, the one nearest the current joints),
//! joint limits, and TCP poses p[x, y, z, rx, ry, rz] (metres, rotation vector) as the
//! controller writes them. Nominal parameters, `ur-interfaces.md` §7; a real arm's
//! factory calibration differs by small deltas.

mod dh;
mod ik;
mod pose;

pub use dh::{DhParams, UR5E};
pub use ik::{IkError, JOINT_LIMIT_RAD};
pub use pose::TcpPose;

/// Joint angles, radians: base, shoulder, elbow, wrist 1, wrist 2, wrist 3.
pub type Joints = [f64; 6];
