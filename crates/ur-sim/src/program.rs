//! The program running on the simulated controller, stepped every control cycle.
//!
//! So far one program is understood: the control script that `ur_rtde` uploads
//! (`def rtde_control(): … end`), by its register protocol (`ur-interfaces.md`
//! §8.3): `input_int_register_0` carries a command, `output_int_register_0` the
//! script's state (1 ready, 2 done); the client clears the command with 0.

use crate::state::ControllerState;
use nalgebra::Isometry3;
use ur_kinematics::{TcpPose, UR5E};
use ur_rtde::modes::{RobotMode, RuntimeState};
use ur_rtde::Value;

/// Commands of ur_rtde's control script that the simulator executes.
const MOVEJ: i32 = 1;
const MOVEL: i32 = 3;
const STOP_SCRIPT: i32 = 255;

/// A program the controller runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Program {
    /// ur_rtde's control script.
    UrRtdeControl,
    /// Any other program: it "runs" but does nothing the simulator models.
    Other,
}

/// A motion in progress.
#[derive(Debug, Clone)]
pub struct Motion {
    from_pose: Isometry3<f64>,
    to_pose: Isometry3<f64>,
    from_q: [f64; 6],
    to_q: Option<[f64; 6]>,
    duration: f64,
    elapsed: f64,
}

impl Program {
    /// Which program a script text is.
    pub fn of_script(text: &str) -> Self {
        if text.contains("def rtde_control():") {
            Self::UrRtdeControl
        } else {
            Self::Other
        }
    }
}

fn int_input(s: &ControllerState, name: &str) -> i32 {
    match s.inputs.get(name) {
        Some(Value::Int32(v)) => *v,
        _ => 0,
    }
}

fn double_inputs(s: &ControllerState, first: usize, n: usize) -> Vec<f64> {
    (first..first + n)
        .map(|i| match s.inputs.get(&format!("input_double_register_{i}")) {
            Some(Value::Double(v)) => *v,
            _ => 0.0,
        })
        .collect()
}

fn set_state_word(s: &mut ControllerState, word: i32) {
    s.outputs.insert("output_int_register_0".into(), Value::Int32(word));
}

/// Advances the running program by one cycle of `dt` seconds.
pub fn step(s: &mut ControllerState, dt: f64) {
    if s.runtime_state != RuntimeState::Playing || s.program != Some(Program::UrRtdeControl) {
        return;
    }
    if let Some(mut motion) = s.motion.take() {
        if !s.safety_mode.allows_motion() || s.robot_mode != RobotMode::Running {
            // A protective or emergency stop halts the arm where it is; without power
            // and released brakes it does not move at all.
            s.actual_tcp_speed = [0.0; 6];
            s.motion = Some(motion);
            return;
        }
        motion.elapsed = (motion.elapsed + dt).min(motion.duration);
        let a = if motion.duration > 0.0 { motion.elapsed / motion.duration } else { 1.0 };
        match motion.to_q {
            Some(to_q) => {
                for j in 0..6 {
                    s.actual_q[j] = motion.from_q[j] + a * (to_q[j] - motion.from_q[j]);
                }
                s.actual_tcp_pose = TcpPose::from_isometry(&UR5E.forward(&s.actual_q)).0;
            }
            None => {
                let pose = motion.from_pose.lerp_slerp(&motion.to_pose, a);
                match UR5E.inverse_nearest(&pose, &s.actual_q) {
                    Ok(q) => {
                        s.actual_q = q;
                        s.actual_tcp_pose = TcpPose::from_isometry(&pose).0;
                    }
                    Err(_) => {
                        // The path leaves the workspace: the program stops, as a real
                        // script does on an inverse-kinematics failure.
                        s.runtime_state = RuntimeState::Stopped;
                        set_state_word(s, 0);
                        return;
                    }
                }
            }
        }
        if motion.elapsed >= motion.duration {
            s.actual_tcp_speed = [0.0; 6];
            set_state_word(s, 2);
        } else {
            s.motion = Some(motion);
        }
        return;
    }
    let command = int_input(s, "input_int_register_0");
    let state_word = match s.outputs.get("output_int_register_0") {
        Some(Value::Int32(v)) => *v,
        _ => 0,
    };
    match command {
        0 => set_state_word(s, 1),
        STOP_SCRIPT => {
            s.runtime_state = RuntimeState::Stopped;
            set_state_word(s, 0);
        }
        _ if state_word != 1 => {}
        MOVEL | MOVEJ => {
            let args = double_inputs(s, 0, 8);
            let speed = args[6].max(1e-6);
            let from_pose = TcpPose(s.actual_tcp_pose).to_isometry();
            let motion = if command == MOVEL {
                let to_pose = TcpPose([args[0], args[1], args[2], args[3], args[4], args[5]]).to_isometry();
                let distance = (to_pose.translation.vector - from_pose.translation.vector).norm();
                Motion { from_pose, to_pose, from_q: s.actual_q, to_q: None, duration: distance / speed, elapsed: 0.0 }
            } else {
                let to_q = [args[0], args[1], args[2], args[3], args[4], args[5]];
                let largest = to_q.iter().zip(&s.actual_q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                let to_pose = UR5E.forward(&to_q);
                Motion {
                    from_pose,
                    to_pose,
                    from_q: s.actual_q,
                    to_q: Some(to_q),
                    duration: largest / speed,
                    elapsed: 0.0,
                }
            };
            s.motion = Some(motion);
        }
        // Commands the simulator does not model are acknowledged as done.
        _ => set_state_word(s, 2),
    }
}
