//! The motion API: move_l / move_j to a target through the project's control
//! program (`pr3_control.script`, register map `ur_rtde::control_program`), with a
//! timeout on every move and a specific error for every way a move can end badly.
//!
//! A task drains the RTDE stream all the time, so the state the client reports and
//! decides on is always the newest package, never one that waited in a socket buffer
//! while the client was idle.

use crate::session::{RtdeConfig, RtdeError, RtdeSession, SessionWriter, StateSample};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;
use tokio::task::JoinHandle;
use ur_kinematics::{Joints, TcpPose, UR5E};
use ur_rtde::control_program as reg;
use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};
use ur_rtde::Value;

/// The project's control program, to send to the script port before moving.
pub const CONTROL_PROGRAM: &str = include_str!("pr3_control.script");

/// How close a finished move must come to its target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    pub position_m: f64,
    pub angle_rad: f64,
}

impl Default for Tolerance {
    /// 0.1 mm and 0.05°.
    fn default() -> Self {
        Self { position_m: 1e-4, angle_rad: 0.05f64.to_radians() }
    }
}

/// Why a move did not reach its target.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    #[error(transparent)]
    Rtde(#[from] RtdeError),
    #[error("the arm is not ready to move: robot mode {0:?} (power it on and release the brakes)")]
    NotReady(RobotMode),
    #[error("the arm may not move: safety mode {0:?}")]
    Unsafe(SafetyMode),
    #[error("the control program is not running (runtime state {0:?}): send CONTROL_PROGRAM first")]
    ProgramNotRunning(RuntimeState),
    #[error("protective stop during the move; the arm stopped at {at:?}")]
    ProtectiveStop { at: [f64; 6] },
    #[error("emergency stop during the move; the arm stopped at {at:?}")]
    EmergencyStop { at: [f64; 6] },
    #[error("the control program stopped during the move (runtime state {0:?})")]
    ProgramStopped(RuntimeState),
    #[error("the control program halted: its watchdog saw no update from this client for {timeout_s} s")]
    Watchdog { timeout_s: f64 },
    #[error("the control program does not know command {0}")]
    UnknownCommand(i32),
    #[error("move finished {position_m:.6} m / {angle_deg:.4}° from its target (tolerance {tolerance:?})")]
    NotReached { position_m: f64, angle_deg: f64, tolerance: Tolerance },
    #[error("move did not finish within {seconds:.1} s")]
    Timeout { seconds: f64 },
    #[error("target {0:?}: not a finite pose")]
    BadTarget([f64; 6]),
    #[error("deceleration {0}: must be a finite number above 0")]
    BadDeceleration(f64),
}

/// A connection that moves the arm.
pub struct MotionClient {
    writer: SessionWriter,
    /// The newest data package, as the reader task last received it.
    state: watch::Receiver<Arc<StateSample>>,
    /// The reader task; it ends with the error that ended the stream.
    reader: Option<JoinHandle<RtdeError>>,
    /// Why the stream ended, once it has.
    ended: Option<String>,
    address: String,
    sequence: i32,
    watchdog: i32,
}

impl Drop for MotionClient {
    fn drop(&mut self) {
        if let Some(reader) = &self.reader {
            reader.abort();
        }
    }
}

/// The outputs the motion client reads.
fn outputs() -> Vec<String> {
    ["timestamp", "actual_q", "actual_TCP_pose", "robot_mode", "safety_mode", "safety_status_bits", "runtime_state"]
        .iter()
        .map(|s| s.to_string())
        .chain([reg::OUT_STATE.to_string(), reg::OUT_SEQUENCE.to_string()])
        .collect()
}

fn int(sample: &StateSample, name: &str) -> i64 {
    match sample.get(name) {
        Some(Value::Int32(v)) => i64::from(*v),
        Some(Value::Uint32(v)) => i64::from(*v),
        _ => 0,
    }
}

fn six(sample: &StateSample, name: &str) -> [f64; 6] {
    match sample.get(name) {
        Some(Value::Vector6d(v)) => *v,
        _ => [f64::NAN; 6],
    }
}

impl MotionClient {
    /// Opens an RTDE session that owns the control program's input registers.
    pub async fn connect(address: &str, timeout: Duration) -> Result<Self, MotionError> {
        let inputs = [reg::IN_COMMAND, reg::IN_SEQUENCE, reg::IN_WATCHDOG]
            .iter()
            .map(|s| s.to_string())
            .chain(reg::target_registers())
            .collect();
        let cfg = RtdeConfig {
            address: address.into(),
            frequency: 500.0,
            outputs: outputs(),
            inputs: vec![inputs],
            timeout,
            stale_after: Duration::from_millis(200),
        };
        let mut session = RtdeSession::connect(&cfg).await?;
        let first = session.next().await?;
        // Continue the program's sequence numbers rather than repeat one.
        let sequence = int(&first, reg::OUT_SEQUENCE) as i32;
        let (mut reader, writer) = session.into_split();
        let (tx, state) = watch::channel(Arc::new(first));
        let reader = tokio::spawn(async move {
            loop {
                match reader.next().await {
                    Ok(sample) => {
                        if tx.send(Arc::new(sample)).is_err() {
                            return RtdeError::Protocol { address: String::new(), what: "client dropped".into() };
                        }
                    }
                    Err(e) => return e,
                }
            }
        });
        Ok(Self { writer, state, reader: Some(reader), ended: None, address: address.into(), sequence, watchdog: 0 })
    }

    /// The newest state.
    fn latest(&self) -> Arc<StateSample> {
        Arc::clone(&self.state.borrow())
    }

    /// The TCP pose of the newest state.
    pub fn tcp_pose(&self) -> TcpPose {
        TcpPose(six(&self.latest(), "actual_TCP_pose"))
    }

    /// The joint angles of the newest state.
    pub fn joints(&self) -> Joints {
        six(&self.latest(), "actual_q")
    }

    pub fn robot_mode(&self) -> RobotMode {
        RobotMode::from_number(int(&self.latest(), "robot_mode")).unwrap_or(RobotMode::Disconnected)
    }

    pub fn safety_mode(&self) -> SafetyMode {
        SafetyMode::from_number(int(&self.latest(), "safety_mode")).unwrap_or(SafetyMode::UndefinedSafetyMode)
    }

    /// The runtime state of the controller's program.
    pub fn runtime_state(&self) -> RuntimeState {
        RuntimeState::from_number(int(&self.latest(), "runtime_state")).unwrap_or(RuntimeState::Stopped)
    }

    /// Waits for a package newer than the last one this client acted on.
    async fn next(&mut self) -> Result<Arc<StateSample>, MotionError> {
        if self.state.changed().await.is_ok() {
            return Ok(Arc::clone(&self.state.borrow_and_update()));
        }
        // The reader ended: its error the first time, a reminder after that.
        if let Some(reader) = self.reader.take() {
            let error = reader.await.unwrap_or_else(|e| RtdeError::Protocol {
                address: self.address.clone(),
                what: format!("the receive task failed: {e}"),
            });
            self.ended = Some(error.to_string());
            return Err(MotionError::Rtde(error));
        }
        Err(MotionError::Rtde(RtdeError::Protocol {
            address: self.address.clone(),
            what: format!("the session ended earlier ({}); connect again", self.ended.as_deref().unwrap_or("?")),
        }))
    }

    /// Moves the TCP in a straight line to `target` (m/s, m/s²).
    pub async fn move_l(
        &mut self,
        target: TcpPose,
        v: f64,
        a: f64,
        tol: Tolerance,
        timeout: Duration,
    ) -> Result<(), MotionError> {
        self.run(reg::CMD_MOVEL, target.0, v, a, timeout).await?;
        self.check_reached(target, tol)
    }

    /// Moves the joints to `target` (rad/s, rad/s²).
    pub async fn move_j(
        &mut self,
        target: Joints,
        v: f64,
        a: f64,
        tol: Tolerance,
        timeout: Duration,
    ) -> Result<(), MotionError> {
        self.run(reg::CMD_MOVEJ, target, v, a, timeout).await?;
        self.check_reached(TcpPose::from_isometry(&UR5E.forward(&target)), tol)
    }

    /// Stops the arm: it decelerates along its path at `deceleration` (m/s² after a
    /// move_l, rad/s² after a move_j) to a standstill; returns where it stopped.
    ///
    /// A move ends early by dropping its future (a `tokio::select!` against a stop
    /// signal, say) and then calling `stop` at once: a dropped move no longer kicks
    /// the control program's watchdog, which otherwise halts the program with a hard
    /// stop after 0.1 s. With the program not running, the arm not powered or held by
    /// a safety stop, nothing moves under this client's control, and `stop` returns
    /// the pose at once.
    pub async fn stop(&mut self, deceleration: f64, timeout: Duration) -> Result<TcpPose, MotionError> {
        if !(deceleration.is_finite() && deceleration > 0.0) {
            return Err(MotionError::BadDeceleration(deceleration));
        }
        self.next().await?;
        let held = !self.safety_mode().allows_motion();
        if held || self.robot_mode() != RobotMode::Running || self.runtime_state() != RuntimeState::Playing {
            return Ok(self.tcp_pose());
        }
        self.run(reg::CMD_STOP, self.tcp_pose().0, 0.0, deceleration, timeout).await?;
        Ok(self.tcp_pose())
    }

    fn check_reached(&self, target: TcpPose, tol: Tolerance) -> Result<(), MotionError> {
        let (position_m, angle) = self.tcp_pose().error_to(&target);
        if position_m <= tol.position_m && angle <= tol.angle_rad {
            Ok(())
        } else {
            Err(MotionError::NotReached { position_m, angle_deg: angle.to_degrees(), tolerance: tol })
        }
    }

    /// Sends one command and follows it to its end, kicking the watchdog with every
    /// package; any stop, a stopped program or silence ends it with its error.
    async fn run(
        &mut self,
        command: i32,
        target: [f64; 6],
        v: f64,
        a: f64,
        timeout: Duration,
    ) -> Result<(), MotionError> {
        if target.iter().chain([&v, &a]).any(|x| !x.is_finite()) {
            return Err(MotionError::BadTarget(target));
        }
        // Decide on the newest state, and follow only packages newer than it.
        self.state.borrow_and_update();
        let mode = self.robot_mode();
        if mode != RobotMode::Running {
            return Err(MotionError::NotReady(mode));
        }
        let safety = self.safety_mode();
        if !safety.allows_motion() {
            return Err(MotionError::Unsafe(safety));
        }
        let runtime = self.runtime_state();
        if runtime != RuntimeState::Playing {
            return Err(MotionError::ProgramNotRunning(runtime));
        }
        self.sequence = self.sequence.wrapping_add(1);
        let deadline = tokio::time::Instant::now() + timeout;
        let result = loop {
            if tokio::time::Instant::now() > deadline {
                break Err(MotionError::Timeout { seconds: timeout.as_secs_f64() });
            }
            self.send(command, target, v, a).await?;
            let sample = self.next().await?;
            let bits = int(&sample, "safety_status_bits");
            let at = six(&sample, "actual_TCP_pose");
            if bits & (1 << 7) != 0 {
                break Err(MotionError::EmergencyStop { at });
            }
            if bits & (1 << 2) != 0 {
                break Err(MotionError::ProtectiveStop { at });
            }
            let state = int(&sample, reg::OUT_STATE) as i32;
            let runtime = self.runtime_state();
            if runtime != RuntimeState::Playing {
                break Err(if state == reg::STATE_WATCHDOG {
                    MotionError::Watchdog { timeout_s: reg::WATCHDOG_TIMEOUT_S }
                } else {
                    MotionError::ProgramStopped(runtime)
                });
            }
            if int(&sample, reg::OUT_SEQUENCE) as i32 == self.sequence {
                match state {
                    reg::STATE_DONE => break Ok(()),
                    reg::STATE_UNKNOWN_COMMAND => break Err(MotionError::UnknownCommand(command)),
                    _ => {}
                }
            }
        };
        // Clear the command whatever happened, so that it never runs twice.
        self.send(reg::CMD_NONE, target, v, a).await?;
        result
    }

    async fn send(&mut self, command: i32, target: [f64; 6], v: f64, a: f64) -> Result<(), RtdeError> {
        self.watchdog = self.watchdog.wrapping_add(1);
        let mut values = vec![Value::Int32(command), Value::Int32(self.sequence), Value::Int32(self.watchdog)];
        values.extend(target.iter().chain([&v, &a]).map(|x| Value::Double(*x)));
        self.writer.send_inputs(0, &values).await
    }
}
