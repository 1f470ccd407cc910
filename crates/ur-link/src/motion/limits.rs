//! The checks every command passes before it is sent: speeds and accelerations in
//! the controller's ranges, targets the arm can reach on a path it can follow.

use super::MotionError;
use nalgebra::Isometry3;
use ur_kinematics::{Joints, TcpPose, JOINT_LIMIT_RAD, UR5E};

/// Tool-space limits the controller (and ur_rtde) accepts: m/s, m/s².
pub const TOOL_SPEED_MAX: f64 = 3.0;
pub const TOOL_ACCELERATION_MAX: f64 = 150.0;
/// Joint-space limits: rad/s, rad/s².
pub const JOINT_SPEED_MAX: f64 = std::f64::consts::PI;
pub const JOINT_ACCELERATION_MAX: f64 = 40.0;

/// Points checked along a straight tool path (every 2 % of it).
const PATH_SAMPLES: usize = 50;
/// A joint that turns more than this between two path samples means the path runs
/// through a singularity or a wrist flip the arm cannot follow on a straight line.
const JOINT_JUMP_RAD: f64 = 0.5;

fn in_range(what: &'static str, value: f64, max: f64, unit: &'static str) -> Result<(), MotionError> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(())
    } else {
        Err(MotionError::OutOfRange { what, value, max, unit })
    }
}

pub fn tool(v: f64, a: f64) -> Result<(), MotionError> {
    in_range("tool speed", v, TOOL_SPEED_MAX, "m/s")?;
    in_range("tool acceleration", a, TOOL_ACCELERATION_MAX, "m/s²")
}

pub fn joint(v: f64, a: f64) -> Result<(), MotionError> {
    in_range("joint speed", v, JOINT_SPEED_MAX, "rad/s")?;
    in_range("joint acceleration", a, JOINT_ACCELERATION_MAX, "rad/s²")
}

pub fn finite(target: &[f64; 6]) -> Result<(), MotionError> {
    if target.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(MotionError::BadTarget(*target))
    }
}

/// A straight TCP path from `from` (joints `q`) to `target`, with the active TCP
/// `tcp`: every sample has an inverse kinematics solution near the previous one.
/// Nominal kinematics: a real arm's calibration differs by millimetres, so a pose at
/// the very edge of the reach is for the controller's check
/// ([`super::MotionClient::check_pose`]) to judge.
pub fn linear_path(q: &Joints, tcp: &Isometry3<f64>, target: &TcpPose) -> Result<(), MotionError> {
    let from = UR5E.forward(q) * tcp;
    let to = target.to_isometry();
    let mut near = *q;
    for i in 1..=PATH_SAMPLES {
        let f = i as f64 / PATH_SAMPLES as f64;
        let flange = from.lerp_slerp(&to, f) * tcp.inverse();
        let next = UR5E
            .inverse_nearest(&flange, &near)
            .map_err(|e| MotionError::Unreachable(format!("{:.0} % along the straight line: {e}", f * 100.0)))?;
        if let Some(j) = (0..6).find(|&j| (next[j] - near[j]).abs() > JOINT_JUMP_RAD) {
            return Err(MotionError::Unreachable(format!(
                "{:.0} % along the straight line joint {j} would turn {:.2} rad at once (a singularity on the path)",
                f * 100.0,
                (next[j] - near[j]).abs()
            )));
        }
        near = next;
    }
    Ok(())
}

/// Joint targets inside the joint range (±360°).
pub fn joints(target: &Joints) -> Result<(), MotionError> {
    match target.iter().position(|q| q.abs() > JOINT_LIMIT_RAD) {
        Some(j) => Err(MotionError::Unreachable(format!(
            "joint {j} at {:.3} rad is outside the joint range ±{:.3} rad",
            target[j], JOINT_LIMIT_RAD
        ))),
        None => Ok(()),
    }
}
