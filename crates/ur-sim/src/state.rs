//! The simulated controller's state, shared by its servers.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex};
use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};
use ur_rtde::{FieldType, Value};

/// What the controller knows at one instant.
#[derive(Debug, Clone)]
pub struct ControllerState {
    pub timestamp: f64,
    pub actual_q: [f64; 6],
    /// Where the motion planner has the joints (and the TCP) this cycle; the arm's
    /// servos follow with a lag (`tracking_s`), so actual trails target in motion.
    pub target_q: [f64; 6],
    pub target_tcp_pose: [f64; 6],
    /// The servos' time constant, seconds (0: actual is target).
    pub tracking_s: f64,
    /// Actual has not caught up with target yet.
    settling: bool,
    pub actual_tcp_pose: [f64; 6],
    pub actual_tcp_speed: [f64; 6],
    pub robot_mode: RobotMode,
    pub safety_mode: SafetyMode,
    pub runtime_state: RuntimeState,
    /// Input fields as clients last wrote them.
    pub inputs: HashMap<String, Value>,
    /// Output registers the control program writes.
    pub outputs: HashMap<String, Value>,
    /// Input names owned by a connection (RTDE: one writer per input).
    pub owners: HashMap<String, u64>,
    /// Inputs a fieldbus adapter holds (reported IN_USE to every client).
    pub fieldbus: HashSet<String>,
    /// Fault injection: while set, the RTDE server sends no data packages.
    pub stall_stream: bool,
    /// Fault injection: raising it closes every RTDE connection open at the time.
    pub drop_generation: u64,
    /// Fault injection: a slow controller. The RTDE server waits this long before
    /// each setup reply, the dashboard server before each reply.
    pub reply_delay: std::time::Duration,
    /// Data packages the RTDE server has written, all sessions.
    pub packages_sent: u64,
    /// The program the dashboard loaded.
    pub loaded_program: Option<String>,
    /// Controller time of the last protective stop (for the 5 s unlock rule).
    pub protective_stop_at: Option<f64>,
    /// Whether the teach pendant has the robot in remote control.
    pub remote_control: bool,
    /// The last URScript received on a script port.
    pub script: Option<String>,
    /// The running (or paused) program.
    pub program: Option<crate::program::Program>,
    /// The arm's motion in progress, if any.
    pub motion: Option<crate::motion::Motion>,
    /// The number the next motion gets.
    pub next_motion: u64,
    /// Joint speeds of the last cycle, rad/s.
    pub actual_qd: [f64; 6],
    /// The active TCP in the flange frame, p[x, y, z, rx, ry, rz].
    pub tcp_offset: [f64; 6],
    /// Payload mass (kg) and centre of gravity (m, flange frame).
    pub payload: (f64, [f64; 3]),
    /// The speed slider (0-1): every motion runs at this fraction of its speed.
    pub speed_slider: f64,
    /// Freedrive (teach) mode: the arm follows a hand, not the program.
    pub freedrive: bool,
    /// The last stop a program commanded (stopl or stopj, its deceleration).
    pub last_stop: Option<(crate::motion::Space, f64)>,
    /// The controller's log: program errors, dropped scripts, `textmsg` (newest last).
    pub log: Vec<String>,
}

/// The simulated servos' time constant: at 0.25 m/s the TCP trails its target by
/// about 0.5 mm, and a move that ends at rest settles to within 0.02 mm of it.
pub const TRACKING_S: f64 = 0.002;

/// How many log lines the controller keeps.
const LOG_LINES: usize = 200;

impl Default for ControllerState {
    fn default() -> Self {
        // A ready pose: elbow up, flange pointing down, in front of the base.
        let q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0];
        Self {
            timestamp: 0.0,
            actual_q: q,
            target_q: q,
            target_tcp_pose: ur_kinematics::TcpPose::from_isometry(&ur_kinematics::UR5E.forward(&q)).0,
            tracking_s: TRACKING_S,
            settling: false,
            actual_tcp_pose: ur_kinematics::TcpPose::from_isometry(&ur_kinematics::UR5E.forward(&q)).0,
            actual_tcp_speed: [0.0; 6],
            robot_mode: RobotMode::PowerOff,
            safety_mode: SafetyMode::Normal,
            runtime_state: RuntimeState::Stopped,
            inputs: HashMap::new(),
            outputs: HashMap::new(),
            owners: HashMap::new(),
            fieldbus: HashSet::new(),
            stall_stream: false,
            drop_generation: 0,
            reply_delay: std::time::Duration::ZERO,
            packages_sent: 0,
            loaded_program: None,
            protective_stop_at: None,
            remote_control: true,
            script: None,
            program: None,
            motion: None,
            next_motion: 1,
            actual_qd: [0.0; 6],
            tcp_offset: [0.0; 6],
            payload: (0.0, [0.0; 3]),
            speed_slider: 1.0,
            freedrive: false,
            last_stop: None,
            log: Vec::new(),
        }
    }
}

impl ControllerState {
    /// Writes a line to the controller's log (and to tracing).
    pub fn log(&mut self, line: impl Into<String>) {
        let line = line.into();
        tracing::info!(target: "ur_sim::controller", "{line}");
        self.log.push(line);
        if self.log.len() > LOG_LINES {
            self.log.remove(0);
        }
    }

    /// The active TCP as a transform of the flange frame.
    pub fn tcp(&self) -> nalgebra::Isometry3<f64> {
        ur_kinematics::TcpPose(self.tcp_offset).to_isometry()
    }

    /// The flange pose in the base frame (where a camera on the flange is).
    pub fn flange_pose(&self) -> nalgebra::Isometry3<f64> {
        ur_kinematics::UR5E.forward(&self.actual_q)
    }

    /// Puts the arm at joints `q`, target and actual (the TCP pose follows).
    pub fn set_joints(&mut self, q: [f64; 6]) {
        self.actual_q = q;
        self.actual_tcp_pose = ur_kinematics::TcpPose::from_isometry(&(self.flange_pose() * self.tcp())).0;
        self.target_q = q;
        self.target_tcp_pose = self.actual_tcp_pose;
        self.settling = false;
    }

    /// A new active TCP: both TCP poses refer to it from now on.
    pub fn set_tcp_offset(&mut self, tcp: [f64; 6]) {
        self.tcp_offset = tcp;
        let tcp = self.tcp();
        self.actual_tcp_pose = ur_kinematics::TcpPose::from_isometry(&(self.flange_pose() * tcp)).0;
        self.target_tcp_pose =
            ur_kinematics::TcpPose::from_isometry(&(ur_kinematics::UR5E.forward(&self.target_q) * tcp)).0;
    }

    /// The motion planner puts the joints' target at `q`; the arm follows it.
    pub fn set_target(&mut self, q: [f64; 6]) {
        self.target_q = q;
        self.target_tcp_pose = ur_kinematics::TcpPose::from_isometry(&(ur_kinematics::UR5E.forward(&q) * self.tcp())).0;
        if self.tracking_s <= 0.0 {
            self.actual_q = q;
            self.actual_tcp_pose = self.target_tcp_pose;
        } else {
            self.settling = true;
        }
    }

    /// The servos' step: actual joints move toward target by a first-order lag.
    pub fn track(&mut self, dt: f64) {
        if !self.settling {
            return;
        }
        let k = 1.0 - (-dt / self.tracking_s).exp();
        let mut left = 0.0f64;
        for j in 0..6 {
            self.actual_q[j] += k * (self.target_q[j] - self.actual_q[j]);
            left = left.max((self.target_q[j] - self.actual_q[j]).abs());
        }
        if left < 1e-12 {
            self.actual_q = self.target_q;
            self.settling = false;
        }
        self.actual_tcp_pose = ur_kinematics::TcpPose::from_isometry(&(self.flange_pose() * self.tcp())).0;
    }

    /// The arm stands: speeds zero.
    fn halt_arm(&mut self) {
        self.actual_tcp_speed = [0.0; 6];
        self.actual_qd = [0.0; 6];
    }

    /// The program pauses where it is (its threads and waits frozen, the arm stops
    /// and the motion is kept, to continue on `resume`).
    pub fn pause(&mut self) {
        if self.runtime_state == RuntimeState::Playing {
            self.runtime_state = RuntimeState::Paused;
        }
        self.halt_arm();
    }

    /// Play on a paused program: it continues exactly where it was, including the
    /// motion it was doing (planned again from standstill), as a controller does.
    pub fn resume(&mut self) -> Result<(), &'static str> {
        if self.runtime_state != RuntimeState::Paused {
            return Err("the program is not paused");
        }
        if !self.safety_mode.allows_motion() || self.robot_mode != RobotMode::Running {
            return Err("the arm may not move");
        }
        let tcp = self.tcp();
        self.motion = self.motion.take().and_then(|m| m.resumed(self.target_q, &tcp));
        self.runtime_state = RuntimeState::Playing;
        Ok(())
    }

    /// The program stops for good: its threads end, the arm stops.
    pub fn stop_program(&mut self, why: &str) {
        if self.program.is_some() {
            self.log(format!("program stopped: {why}"));
        }
        self.runtime_state = RuntimeState::Stopped;
        self.program = None;
        self.motion = None;
        self.freedrive = false;
        self.halt_arm();
    }

    /// Fault injection: an emergency stop (the arm stops and loses power, the
    /// program stops).
    pub fn emergency_stop(&mut self) {
        self.safety_mode = SafetyMode::SystemEmergencyStop;
        self.robot_mode = RobotMode::PowerOff;
        self.stop_program("emergency stop");
    }

    /// Fault injection: closes every open RTDE connection (as a network cut would).
    pub fn drop_connections(&mut self) {
        self.drop_generation += 1;
    }

    /// Fault injection: a protective stop now. The arm stops, the program pauses
    /// (a controller pauses it: unlock, then play, resumes it), unlocking is refused
    /// for 5 s.
    pub fn protective_stop(&mut self) {
        self.safety_mode = SafetyMode::ProtectiveStop;
        self.protective_stop_at = Some(self.timestamp);
        self.pause();
    }

    /// Fault injection: a safeguard stop (a light curtain, a door): the arm stops
    /// and the program pauses until the safeguard is reset and play is pressed.
    pub fn safeguard_stop(&mut self) {
        self.safety_mode = SafetyMode::SafeguardStop;
        self.pause();
    }

    /// Resets what the operator can reset from outside: a safeguard stop and a
    /// released emergency stop (the arm stays powered off); a protective stop needs
    /// its unlock.
    pub fn clear_faults(&mut self) {
        if matches!(
            self.safety_mode,
            SafetyMode::SafeguardStop | SafetyMode::SystemEmergencyStop | SafetyMode::RobotEmergencyStop
        ) {
            self.safety_mode = SafetyMode::Normal;
        }
        self.stall_stream = false;
        self.reply_delay = std::time::Duration::ZERO;
    }

    /// The current value of output field `name` of type `t`.
    pub fn output(&self, name: &str, t: FieldType) -> Value {
        // Guide: bit 0 power on, 1 program running, 2 teach (freedrive) button.
        let powered =
            matches!(self.robot_mode, RobotMode::PowerOn | RobotMode::Idle | RobotMode::Backdrive | RobotMode::Running);
        let status_bits = u32::from(powered)
            | (u32::from(self.runtime_state == RuntimeState::Playing) << 1)
            | (u32::from(self.freedrive) << 2);
        let safety_bits = match self.safety_mode {
            SafetyMode::Normal => 1,
            SafetyMode::Reduced => 1 << 1,
            SafetyMode::ProtectiveStop => 1 << 2 | 1 << 10,
            SafetyMode::Recovery => 1 << 3,
            SafetyMode::SafeguardStop | SafetyMode::AutomaticModeSafeguardStop => 1 << 4 | 1 << 10,
            SafetyMode::SystemEmergencyStop => 1 << 5 | 1 << 7 | 1 << 10,
            SafetyMode::RobotEmergencyStop => 1 << 6 | 1 << 7 | 1 << 10,
            SafetyMode::Violation => 1 << 8 | 1 << 10,
            SafetyMode::Fault => 1 << 9 | 1 << 10,
            _ => 1 << 10,
        };
        let scaling = if self.runtime_state == RuntimeState::Playing { self.speed_slider } else { 0.0 };
        match name {
            "timestamp" => Value::Double(self.timestamp),
            "actual_q" => Value::Vector6d(self.actual_q),
            "target_q" => Value::Vector6d(self.target_q),
            "actual_TCP_pose" => Value::Vector6d(self.actual_tcp_pose),
            "target_TCP_pose" => Value::Vector6d(self.target_tcp_pose),
            "actual_TCP_speed" => Value::Vector6d(self.actual_tcp_speed),
            "robot_mode" => Value::Int32(self.robot_mode.number() as i32),
            "safety_mode" | "safety_status" => Value::Int32(self.safety_mode.number() as i32),
            "runtime_state" => Value::Uint32(self.runtime_state.number() as u32),
            "robot_status_bits" => Value::Uint32(status_bits),
            "safety_status_bits" => Value::Uint32(safety_bits),
            "actual_qd" | "target_qd" => Value::Vector6d(self.actual_qd),
            "tcp_offset" => Value::Vector6d(self.tcp_offset),
            "payload" => Value::Double(self.payload.0),
            "payload_cog" => Value::Vector3d(self.payload.1),
            "speed_scaling" => Value::Double(scaling),
            "target_speed_fraction" => Value::Double(self.speed_slider),
            _ => self.outputs.get(name).or_else(|| self.inputs.get(name)).copied().unwrap_or_else(|| zero(t)),
        }
    }
}

/// A value of type `t` with every component 0.
pub fn zero(t: FieldType) -> Value {
    match t {
        FieldType::Bool => Value::Bool(false),
        FieldType::Uint8 => Value::Uint8(0),
        FieldType::Uint32 => Value::Uint32(0),
        FieldType::Uint64 => Value::Uint64(0),
        FieldType::Int32 => Value::Int32(0),
        FieldType::Double => Value::Double(0.0),
        FieldType::Vector3d => Value::Vector3d([0.0; 3]),
        FieldType::Vector6d => Value::Vector6d([0.0; 6]),
        FieldType::Vector6Int32 => Value::Vector6Int32([0; 6]),
        FieldType::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
    }
}

/// The state as the servers share it.
pub type SharedState = Arc<Mutex<ControllerState>>;
