//! The program running on the simulated controller, stepped every control cycle.
//!
//! Two programs are understood, by their register protocols: the control script that
//! `ur_rtde` uploads (`def rtde_control(): … end`, `ur-interfaces.md` §8.3:
//! `input_int_register_0` carries a command, `output_int_register_0` the script's
//! state, 1 ready, 2 done) and the project's own `def pr3_control(): … end`
//! (module [`pr3`]).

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
    /// The project's own control program (registers 24-47, watchdog).
    Pr3Control,
    /// Any other program: it "runs" but does nothing the simulator models.
    Other,
}

/// The controller's limits on commanded speed and acceleration (UR5e; ur_rtde
/// validates the same ranges).
const MAX_TOOL_SPEED: f64 = 3.0;
const MAX_TOOL_ACCEL: f64 = 150.0;
const MAX_JOINT_SPEED: f64 = std::f64::consts::PI;
const MAX_JOINT_ACCEL: f64 = 40.0;

/// A motion in progress: a straight line in tool space (moveL) or joint space
/// (moveJ), timed by a trapezoidal speed profile.
#[derive(Debug, Clone)]
pub struct Motion {
    from_pose: Isometry3<f64>,
    to_pose: Isometry3<f64>,
    from_q: [f64; 6],
    to_q: Option<[f64; 6]>,
    profile: Trapezoid,
    elapsed: f64,
    /// Set by a stop command: the arm decelerates along its path from then on.
    braking: Option<Braking>,
}

/// A stop in progress: from `covered` along the path at `speed`, decelerating at `a`.
#[derive(Debug, Clone, Copy)]
struct Braking {
    since: f64,
    covered: f64,
    speed: f64,
    a: f64,
}

impl Motion {
    fn duration(&self) -> f64 {
        match self.braking {
            Some(b) => b.since + b.speed / b.a,
            None => self.profile.duration(),
        }
    }

    /// The fraction of the path covered at the motion's elapsed time.
    fn fraction(&self) -> f64 {
        let Some(b) = self.braking else { return self.profile.fraction(self.elapsed) };
        if self.profile.distance <= 0.0 {
            return 1.0;
        }
        let t = (self.elapsed - b.since).clamp(0.0, b.speed / b.a);
        ((b.covered + b.speed * t - 0.5 * b.a * t * t) / self.profile.distance).clamp(0.0, 1.0)
    }

    /// Decelerates to a standstill at `a` (m/s² for moveL, rad/s² for moveJ) along
    /// the path, as stopl/stopj do; a second stop does not change the first.
    fn brake(&mut self, a: f64) {
        if self.braking.is_some() {
            return;
        }
        let a_max = if self.to_q.is_some() { MAX_JOINT_ACCEL } else { MAX_TOOL_ACCEL };
        let covered = self.profile.fraction(self.elapsed) * self.profile.distance;
        let speed = self.profile.speed(self.elapsed);
        self.braking = Some(Braking { since: self.elapsed, covered, speed, a: a.clamp(1e-3, a_max) });
    }
}

/// Accelerate at `a` to `v`, cruise, decelerate at `a`, over `distance` (a
/// triangle when the distance is too short to reach `v`).
#[derive(Debug, Clone, Copy)]
struct Trapezoid {
    distance: f64,
    v: f64,
    a: f64,
}

impl Trapezoid {
    fn new(distance: f64, v: f64, a: f64, v_max: f64, a_max: f64) -> Self {
        Self { distance, v: v.clamp(1e-6, v_max), a: a.clamp(1e-6, a_max) }
    }

    /// The peak speed actually reached.
    fn peak(&self) -> f64 {
        self.v.min((self.distance * self.a).sqrt())
    }

    fn duration(&self) -> f64 {
        if self.distance <= 0.0 {
            return 0.0;
        }
        let peak = self.peak();
        let ramp = peak / self.a;
        ramp * 2.0 + (self.distance - peak * ramp) / peak
    }

    /// The path speed after `t` seconds.
    fn speed(&self, t: f64) -> f64 {
        let total = self.duration();
        if t <= 0.0 || t >= total {
            return 0.0;
        }
        (self.a * t).min(self.peak()).min(self.a * (total - t))
    }

    /// The fraction of the distance covered after `t` seconds.
    fn fraction(&self, t: f64) -> f64 {
        let total = self.duration();
        if total <= 0.0 || t >= total {
            return 1.0;
        }
        let peak = self.peak();
        let ramp = peak / self.a;
        let covered = if t < ramp {
            0.5 * self.a * t * t
        } else if t < total - ramp {
            0.5 * peak * ramp + peak * (t - ramp)
        } else {
            let left = total - t;
            self.distance - 0.5 * self.a * left * left
        };
        (covered / self.distance).clamp(0.0, 1.0)
    }
}

impl Program {
    /// Which program a script text is.
    pub fn of_script(text: &str) -> Self {
        if text.contains("def rtde_control():") {
            Self::UrRtdeControl
        } else if text.contains("def pr3_control():") {
            Self::Pr3Control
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
    if s.runtime_state != RuntimeState::Playing {
        return;
    }
    match s.program {
        Some(Program::UrRtdeControl) => step_ur_rtde(s, dt),
        Some(Program::Pr3Control) => step_pr3(s, dt),
        _ => {}
    }
}

/// Where the arm's motion stands after one cycle.
enum Progress {
    Idle,
    Moving,
    Done,
    /// The path left the workspace (no inverse kinematics solution).
    Failed,
}

/// Moves the arm along `s.motion` for `dt`; a protective or emergency stop holds it
/// where it is, and without power and released brakes it does not move at all.
fn advance(s: &mut ControllerState, dt: f64) -> Progress {
    let Some(mut motion) = s.motion.take() else { return Progress::Idle };
    if !s.safety_mode.allows_motion() || s.robot_mode != RobotMode::Running {
        s.actual_tcp_speed = [0.0; 6];
        s.motion = Some(motion);
        return Progress::Moving;
    }
    let duration = motion.duration();
    motion.elapsed = (motion.elapsed + dt).min(duration);
    let a = motion.fraction();
    match motion.to_q {
        Some(to_q) => {
            for (j, q) in s.actual_q.iter_mut().enumerate() {
                *q = motion.from_q[j] + a * (to_q[j] - motion.from_q[j]);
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
                Err(_) => return Progress::Failed,
            }
        }
    }
    if motion.elapsed >= duration {
        s.actual_tcp_speed = [0.0; 6];
        Progress::Done
    } else {
        s.motion = Some(motion);
        Progress::Moving
    }
}

/// Starts a linear (tool space) or joint move to `target` at speed `v`,
/// acceleration `a` (m/s, m/s² or rad/s, rad/s²).
fn start_motion(s: &mut ControllerState, linear: bool, target: [f64; 6], v: f64, a: f64) {
    let from_pose = TcpPose(s.actual_tcp_pose).to_isometry();
    let motion = if linear {
        let to_pose = TcpPose(target).to_isometry();
        let distance = (to_pose.translation.vector - from_pose.translation.vector).norm();
        let profile = Trapezoid::new(distance, v, a, MAX_TOOL_SPEED, MAX_TOOL_ACCEL);
        Motion { from_pose, to_pose, from_q: s.actual_q, to_q: None, profile, elapsed: 0.0, braking: None }
    } else {
        // The joint that moves farthest sets the pace; the others follow in step.
        let largest = target.iter().zip(&s.actual_q).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        let to_pose = UR5E.forward(&target);
        let profile = Trapezoid::new(largest, v, a, MAX_JOINT_SPEED, MAX_JOINT_ACCEL);
        Motion { from_pose, to_pose, from_q: s.actual_q, to_q: Some(target), profile, elapsed: 0.0, braking: None }
    };
    s.motion = Some(motion);
}

fn six(v: &[f64]) -> [f64; 6] {
    [v[0], v[1], v[2], v[3], v[4], v[5]]
}

/// ur_rtde's control script: `input_int_register_0` = command, doubles 0..7 = target,
/// speed, acceleration; `output_int_register_0` = 1 ready, 2 done.
fn step_ur_rtde(s: &mut ControllerState, dt: f64) {
    match advance(s, dt) {
        Progress::Moving => return,
        Progress::Done => return set_state_word(s, 2),
        Progress::Failed => {
            // As a real script does on an inverse-kinematics failure: it stops.
            s.runtime_state = RuntimeState::Stopped;
            return set_state_word(s, 0);
        }
        Progress::Idle => {}
    }
    let command = int_input(s, "input_int_register_0");
    let state_word = int_output(s, "output_int_register_0");
    match command {
        0 => set_state_word(s, 1),
        STOP_SCRIPT => {
            s.runtime_state = RuntimeState::Stopped;
            set_state_word(s, 0);
        }
        _ if state_word != 1 => {}
        MOVEL | MOVEJ => {
            let args = double_inputs(s, 0, 8);
            start_motion(s, command == MOVEL, six(&args), args[6], args[7]);
        }
        // Commands the simulator does not model are acknowledged as done.
        _ => set_state_word(s, 2),
    }
}

/// The project's own control program (`ur_link::control`, `pr3_control.script`),
/// by its register protocol (module [`pr3`]).
fn step_pr3(s: &mut ControllerState, dt: f64) {
    use pr3::*;
    let watchdog = int_input(s, IN_WATCHDOG);
    if watchdog != s.pr3_watchdog.0 {
        s.pr3_watchdog = (watchdog, s.timestamp);
    }
    if s.motion.is_some() && s.timestamp - s.pr3_watchdog.1 > WATCHDOG_TIMEOUT_S {
        // The client went quiet during a move: the program reports it and halts.
        s.motion = None;
        s.actual_tcp_speed = [0.0; 6];
        set_int(s, OUT_STATE, STATE_WATCHDOG);
        s.runtime_state = RuntimeState::Stopped;
        return;
    }
    match advance(s, dt) {
        Progress::Moving => return brake_on_stop_command(s),
        Progress::Done => return set_int(s, OUT_STATE, STATE_DONE),
        // An unreachable path halts the program, as on a real controller.
        Progress::Failed => {
            s.runtime_state = RuntimeState::Stopped;
            return;
        }
        Progress::Idle => {}
    }
    let command = int_input(s, IN_COMMAND);
    let sequence = int_input(s, IN_SEQUENCE);
    if command == CMD_NONE || sequence == int_output(s, OUT_SEQUENCE) {
        return;
    }
    // A new command: its sequence number differs from the last one acknowledged.
    set_int(s, OUT_SEQUENCE, sequence);
    match command {
        CMD_MOVEL | CMD_MOVEJ => {
            let args = double_inputs(s, IN_TARGET_FIRST, 8);
            set_int(s, OUT_STATE, STATE_MOVING);
            start_motion(s, command == CMD_MOVEL, six(&args), args[6], args[7]);
        }
        CMD_STOP => set_int(s, OUT_STATE, STATE_DONE),
        _ => set_int(s, OUT_STATE, STATE_UNKNOWN_COMMAND),
    }
}

/// During a move the control program acts on one command only: stop, which brakes
/// the arm at the acceleration in the last target register. Others wait for the end.
fn brake_on_stop_command(s: &mut ControllerState) {
    use pr3::*;
    let sequence = int_input(s, IN_SEQUENCE);
    if int_input(s, IN_COMMAND) != CMD_STOP || sequence == int_output(s, OUT_SEQUENCE) {
        return;
    }
    set_int(s, OUT_SEQUENCE, sequence);
    let a = double_inputs(s, IN_TARGET_FIRST + 7, 1)[0];
    if let Some(motion) = s.motion.as_mut() {
        motion.brake(a);
    }
}

fn int_output(s: &ControllerState, name: &str) -> i32 {
    match s.outputs.get(name) {
        Some(Value::Int32(v)) => *v,
        _ => 0,
    }
}

fn set_int(s: &mut ControllerState, name: &str, value: i32) {
    s.outputs.insert(name.into(), Value::Int32(value));
}

pub use ur_rtde::control_program as pr3;

#[cfg(test)]
mod tests {
    use super::Trapezoid;

    #[test]
    fn trapezoid_and_triangle_profiles() {
        // 0.1 m at 0.25 m/s, 1.2 m/s²: ramps of 0.208 s cover 0.052 m, cruise 0.192 s.
        let p = Trapezoid::new(0.1, 0.25, 1.2, 3.0, 150.0);
        let ramp = 0.25 / 1.2;
        assert!((p.duration() - (2.0 * ramp + (0.1 - 0.25 * ramp) / 0.25)).abs() < 1e-12);
        assert!((p.fraction(ramp) * 0.1 - 0.5 * 1.2 * ramp * ramp).abs() < 1e-12);
        assert_eq!(p.fraction(p.duration()), 1.0);
        assert!(p.fraction(0.5 * p.duration()) > 0.49 && p.fraction(0.5 * p.duration()) < 0.51);
        // Too short to reach the speed: a triangle of 2·sqrt(d/a).
        let t = Trapezoid::new(0.01, 1.0, 1.0, 3.0, 150.0);
        assert!((t.duration() - 2.0 * (0.01f64 / 1.0).sqrt()).abs() < 1e-12);
        // Speeds beyond the controller's limit are clamped to it.
        let fast = Trapezoid::new(1.0, 10.0, 150.0, 3.0, 150.0);
        assert!((fast.peak() - 3.0).abs() < 1e-12);
    }

    #[test]
    fn speed_follows_the_profile() {
        let p = Trapezoid::new(0.1, 0.25, 1.2, 3.0, 150.0);
        assert!((p.speed(0.1) - 0.12).abs() < 1e-12);
        assert!((p.speed(0.5 * p.duration()) - 0.25).abs() < 1e-12);
        assert!((p.speed(p.duration() - 0.1) - 0.12).abs() < 1e-9);
        assert_eq!((p.speed(0.0), p.speed(p.duration())), (0.0, 0.0));
    }
}
