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
    /// What the running (or last) program is.
    pub program: Option<crate::program::Program>,
    /// The arm's motion in progress, if any.
    pub motion: Option<crate::program::Motion>,
    /// The control program's watchdog register: last value seen and when it changed.
    pub pr3_watchdog: (i32, f64),
}

impl Default for ControllerState {
    fn default() -> Self {
        // A ready pose: elbow up, flange pointing down, in front of the base.
        let q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0];
        Self {
            timestamp: 0.0,
            actual_q: q,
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
            pr3_watchdog: (0, 0.0),
        }
    }
}

impl ControllerState {
    /// Fault injection: an emergency stop (the arm stops and loses power, the
    /// program stops).
    pub fn emergency_stop(&mut self) {
        self.safety_mode = SafetyMode::SystemEmergencyStop;
        self.robot_mode = RobotMode::PowerOff;
        self.runtime_state = RuntimeState::Stopped;
        self.motion = None;
        self.actual_tcp_speed = [0.0; 6];
    }

    /// Fault injection: closes every open RTDE connection (as a network cut would).
    pub fn drop_connections(&mut self) {
        self.drop_generation += 1;
    }

    /// Fault injection: a protective stop now (the arm stops, the program keeps
    /// its state, unlocking is refused for 5 s).
    pub fn protective_stop(&mut self) {
        self.safety_mode = SafetyMode::ProtectiveStop;
        self.protective_stop_at = Some(self.timestamp);
        self.actual_tcp_speed = [0.0; 6];
    }

    /// The current value of output field `name` of type `t`.
    pub fn output(&self, name: &str, t: FieldType) -> Value {
        let status_bits = u32::from(self.robot_mode == RobotMode::Running)
            | (u32::from(self.runtime_state == RuntimeState::Playing) << 1);
        let safety_bits = match self.safety_mode {
            SafetyMode::Normal => 1,
            SafetyMode::Reduced => 1 << 1,
            SafetyMode::ProtectiveStop => 1 << 2 | 1 << 10,
            SafetyMode::SystemEmergencyStop => 1 << 5 | 1 << 7 | 1 << 10,
            SafetyMode::RobotEmergencyStop => 1 << 6 | 1 << 7 | 1 << 10,
            _ => 1 << 10,
        };
        match name {
            "timestamp" => Value::Double(self.timestamp),
            "actual_q" | "target_q" => Value::Vector6d(self.actual_q),
            "actual_TCP_pose" | "target_TCP_pose" => Value::Vector6d(self.actual_tcp_pose),
            "actual_TCP_speed" => Value::Vector6d(self.actual_tcp_speed),
            "robot_mode" => Value::Int32(self.robot_mode.number() as i32),
            "safety_mode" | "safety_status" => Value::Int32(self.safety_mode.number() as i32),
            "runtime_state" => Value::Uint32(self.runtime_state.number() as u32),
            "robot_status_bits" => Value::Uint32(status_bits),
            "safety_status_bits" => Value::Uint32(safety_bits),
            "speed_scaling" | "target_speed_fraction" => Value::Double(1.0),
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
