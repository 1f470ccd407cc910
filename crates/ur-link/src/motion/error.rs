//! Why a move did not reach its target, and how close is close enough.

use crate::session::RtdeError;
use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};

/// How close a finished move must come to its target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// After move_l: TCP position, metres.
    pub position_m: f64,
    /// After move_l: TCP orientation, radians.
    pub angle_rad: f64,
    /// After move_j: every joint, radians.
    pub joint_rad: f64,
}

impl Default for Tolerance {
    /// 0.1 mm and 0.05° for a TCP pose, 0.001 rad (0.06°) per joint.
    fn default() -> Self {
        Self { position_m: 1e-4, angle_rad: 0.05f64.to_radians(), joint_rad: 1e-3 }
    }
}

/// Why a move (or a stop) did not end as asked. Every variant that follows a
/// commanded move means the move is over: the program has let go of it and it will
/// not run again, whatever happens to the controller afterwards.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    #[error(transparent)]
    Rtde(#[from] RtdeError),
    #[error("the arm is not ready to move: robot mode {0:?} (power it on and release the brakes)")]
    NotReady(RobotMode),
    #[error("the arm may not move: safety mode {0:?}")]
    Unsafe(SafetyMode),
    #[error(
        "the control program is not running (runtime state {0:?}): upload it first (ur_link::upload_control_program)"
    )]
    ProgramNotRunning(RuntimeState),
    #[error("the program that runs is not the PR3 control program ({0}): another client's script? upload ours")]
    NotOurProgram(String),
    #[error("protective stop during the move; the arm stopped at {at:?}")]
    ProtectiveStop { at: [f64; 6] },
    #[error("emergency stop during the move; the arm stopped at {at:?}")]
    EmergencyStop { at: [f64; 6] },
    #[error("safeguard stop during the move; the arm stopped at {at:?}")]
    SafeguardStop { at: [f64; 6] },
    #[error("safety violation during the move; the arm stopped at {at:?}")]
    Violation { at: [f64; 6] },
    #[error("safety fault during the move; the arm stopped at {at:?}")]
    Fault { at: [f64; 6] },
    #[error("stopped by the safety system (safety mode {mode:?}) during the move; the arm stopped at {at:?}")]
    SafetyStop { mode: SafetyMode, at: [f64; 6] },
    #[error("the robot left RUNNING during the move (robot mode {0:?})")]
    RobotModeChanged(RobotMode),
    #[error("the control program stopped during the move (runtime state {0:?})")]
    ProgramStopped(RuntimeState),
    #[error("the control program's watchdog saw no update from this client for {timeout_s} s and stopped the arm")]
    Watchdog { timeout_s: f64 },
    #[error("the move was stopped on request (a stop came while it ran)")]
    Stopped,
    #[error("the control program abandoned the move (the command was withdrawn)")]
    Aborted,
    #[error("freedrive is on: the arm follows a hand, not a trajectory (end freedrive first)")]
    Freedrive,
    #[error("{what} {value:?}: {why}")]
    BadArgument { what: &'static str, value: Vec<f64>, why: &'static str },
    #[error("the control program does not know command {0}")]
    UnknownCommand(i32),
    #[error("move finished {position_m:.6} m / {angle_deg:.4}° from its target (tolerance {tolerance:?})")]
    NotReached { position_m: f64, angle_deg: f64, tolerance: Tolerance },
    #[error("joint move finished {joint_rad:.5} rad from its target on joint {joint} (tolerance {tolerance:?})")]
    JointsNotReached { joint: usize, joint_rad: f64, tolerance: Tolerance },
    #[error(
        "move did not finish within {seconds:.1} s (at full speed; the speed slider stretches it); the arm was stopped"
    )]
    Timeout { seconds: f64 },
    #[error("the robot state is {age_ms} ms old (limit {limit_ms} ms): no command goes out on it")]
    StaleState { age_ms: u128, limit_ms: u128 },
    #[error("target {0:?}: not a finite pose")]
    BadTarget([f64; 6]),
    #[error("{what} {value}: must be above 0 and at most {max} {unit}")]
    OutOfRange { what: &'static str, value: f64, max: f64, unit: &'static str },
    #[error("target out of reach: {0}")]
    Unreachable(String),
}
