//! The program running on the simulated controller, stepped every control cycle.
//!
//! A program sent to a script port is parsed and executed by the URScript
//! interpreter ([`crate::urscript`]), text and all: the project's own
//! `pr3_control.script` runs exactly as written. The one exception is the control
//! script `ur_rtde` uploads (`def rtde_control(): … end`, far outside the subset):
//! it is recognised by name and emulated by its register protocol
//! (`ur-interfaces.md` §8.3: `input_int_register_0` carries a command,
//! `output_int_register_0` the script's state, 1 ready, 2 done), so that the
//! third-party client can drive the simulator.

use crate::motion::{Motion, Space, Step};
use crate::state::ControllerState;
use crate::urscript::{self, Controller, Interpreter, MoveKind, Outcome, Target};
use ur_kinematics::{TcpPose, JOINT_LIMIT_RAD, UR5E};
use ur_rtde::modes::{RobotMode, RuntimeState};
use ur_rtde::Value;

/// Commands of ur_rtde's control script that the simulator executes.
const MOVEJ: i32 = 1;
const MOVEL: i32 = 3;
const STOPL: i32 = 33;
const STOPJ: i32 = 34;
const STOP_SCRIPT: i32 = 255;
/// ur_rtde's async progress word: bit 15 while an asynchronous operation runs.
const ASYNC_RUNNING: i32 = 1 << 15;

/// A program the controller runs.
#[derive(Debug, Clone)]
pub enum Program {
    /// ur_rtde's control script, emulated.
    UrRtdeControl,
    /// Any other program, interpreted.
    Script(Box<Interpreter>),
}

impl Program {
    /// The program of a script text, or why the controller refuses it.
    pub fn of_script(text: &str) -> Result<Self, urscript::ParseError> {
        if text.contains("def rtde_control():") {
            return Ok(Self::UrRtdeControl);
        }
        Ok(Self::Script(Box::new(Interpreter::new(urscript::parse(text)?))))
    }

    /// The program's name (`def name():`).
    pub fn name(&self) -> &str {
        match self {
            Self::UrRtdeControl => "rtde_control",
            Self::Script(i) => i.name(),
        }
    }
}

/// Advances the controller by one cycle of `dt` seconds: the program's threads,
/// then the arm. Nothing runs while the program is paused or stopped.
pub fn step(s: &mut ControllerState, dt: f64) {
    if s.runtime_state != RuntimeState::Playing {
        return;
    }
    match s.program.take() {
        Some(Program::UrRtdeControl) => {
            s.program = Some(Program::UrRtdeControl);
            step_ur_rtde(s, dt);
        }
        Some(Program::Script(mut program)) => {
            let outcome = program.step(&mut Host(s), dt).clone();
            match outcome {
                Outcome::Running => s.program = Some(Program::Script(program)),
                Outcome::Finished => s.stop_program("the program ended"),
                Outcome::Halted => s.stop_program("halt"),
                Outcome::Failed(e) => s.stop_program(&format!("runtime error in {}: {e}", program.name())),
            }
            if s.runtime_state == RuntimeState::Playing {
                if let Progress::Failed = advance(s, dt) {
                    // As on a controller, a path out of reach stops the program.
                    s.stop_program("the path left the arm's reach (inverse kinematics failed)");
                }
            }
        }
        None => {}
    }
}

/// Where the arm's motion stands after one cycle.
enum Progress {
    Idle,
    Moving,
    Done,
    Failed,
}

/// Moves the arm along `s.motion` for `dt` at the speed slider's fraction; without
/// power, released brakes and a safety mode that allows motion it does not move.
fn advance(s: &mut ControllerState, dt: f64) -> Progress {
    let Some(mut motion) = s.motion.take() else { return Progress::Idle };
    if !s.safety_mode.allows_motion() || s.robot_mode != RobotMode::Running {
        s.actual_tcp_speed = [0.0; 6];
        s.motion = Some(motion);
        return Progress::Moving;
    }
    let tcp = s.tcp();
    let before = s.target_tcp_pose;
    let q_before = s.target_q;
    let (step, q) = motion.advance(dt, s.speed_slider, s.target_q, &tcp);
    if let Step::Unreachable = step {
        return Progress::Failed;
    }
    s.set_target(q);
    s.actual_qd = std::array::from_fn(|j| (q[j] - q_before[j]) / dt);
    s.actual_tcp_speed = std::array::from_fn(|j| if j < 3 { (s.target_tcp_pose[j] - before[j]) / dt } else { 0.0 });
    match step {
        Step::Done => {
            s.actual_tcp_speed = [0.0; 6];
            s.actual_qd = [0.0; 6];
            Progress::Done
        }
        _ => {
            s.motion = Some(motion);
            Progress::Moving
        }
    }
}

fn space(kind: MoveKind) -> Space {
    match kind {
        MoveKind::Linear => Space::Tool,
        MoveKind::Joint => Space::Joint,
    }
}

/// The simulated controller as the interpreter sees it.
struct Host<'a>(&'a mut ControllerState);

type Registers = std::collections::HashMap<String, Value>;

/// An integer register's value (0 until written).
fn int_at(registers: &Registers, name: &str) -> i32 {
    match registers.get(name) {
        Some(Value::Int32(v)) => *v,
        _ => 0,
    }
}

/// A double register's value (0 until written).
fn double_at(registers: &Registers, name: &str) -> f64 {
    match registers.get(name) {
        Some(Value::Double(v)) => *v,
        _ => 0.0,
    }
}

fn positive(what: &str, x: f64) -> Result<f64, String> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(format!("{what}={x}: must be a number above 0"))
    }
}

impl Controller for Host<'_> {
    fn input_int(&self, a: usize) -> i64 {
        i64::from(int_at(&self.0.inputs, &format!("input_int_register_{a}")))
    }

    fn input_float(&self, a: usize) -> f64 {
        double_at(&self.0.inputs, &format!("input_double_register_{a}"))
    }

    fn input_bool(&self, a: usize) -> bool {
        matches!(self.0.inputs.get(&format!("input_bit_register_{a}")), Some(Value::Bool(true)))
    }

    fn output_int(&self, a: usize) -> i64 {
        i64::from(int_at(&self.0.outputs, &format!("output_int_register_{a}")))
    }

    fn output_float(&self, a: usize) -> f64 {
        double_at(&self.0.outputs, &format!("output_double_register_{a}"))
    }

    fn set_output_int(&mut self, a: usize, v: i64) {
        self.0.outputs.insert(format!("output_int_register_{a}"), Value::Int32(v as i32));
    }

    fn set_output_float(&mut self, a: usize, v: f64) {
        self.0.outputs.insert(format!("output_double_register_{a}"), Value::Double(v));
    }

    fn set_output_bool(&mut self, a: usize, v: bool) {
        self.0.outputs.insert(format!("output_bit_register_{a}"), Value::Bool(v));
    }

    fn start_move(&mut self, kind: MoveKind, target: Target, a: f64, v: f64) -> Result<u64, String> {
        let (a, v) = (positive("a", a)?, positive("v", v)?);
        let s = &mut *self.0;
        let tcp = s.tcp();
        let goal = match (kind, target) {
            (MoveKind::Linear, Target::Pose(p)) => {
                if self.inverse_kin(p, self.0.target_q).is_none() {
                    return Err(format!("no inverse kinematics solution for p{p:?}"));
                }
                p
            }
            (MoveKind::Linear, Target::Joints(q)) => TcpPose::from_isometry(&(UR5E.forward(&q) * tcp)).0,
            (MoveKind::Joint, Target::Joints(q)) => q,
            (MoveKind::Joint, Target::Pose(p)) => self
                .inverse_kin(p, self.0.target_q)
                .ok_or_else(|| format!("no inverse kinematics solution for p{p:?}"))?,
        };
        let s = &mut *self.0;
        let id = s.next_motion;
        s.next_motion += 1;
        s.motion = Some(Motion::new(id, space(kind), s.target_q, &s.tcp(), goal, v, a));
        Ok(id)
    }

    fn moving(&self, id: u64) -> bool {
        self.0.motion.as_ref().is_some_and(|m| m.id == id)
    }

    fn abandon_move(&mut self, id: u64) {
        // The thread that commanded it is gone; the arm brakes as its own profile
        // would have (a stop that follows may brake harder).
        if let Some(m) = self.0.motion.as_mut().filter(|m| m.id == id) {
            m.abandon();
        }
    }

    fn stop(&mut self, kind: MoveKind, a: f64) -> Result<(), String> {
        let a = positive("a", a)?;
        let s = &mut *self.0;
        s.last_stop = Some((space(kind), a));
        let tool_speed = s.actual_tcp_speed[..3].iter().map(|v| v * v).sum::<f64>().sqrt();
        let joint_speed = s.actual_qd.iter().map(|v| v.abs()).fold(0.0, f64::max);
        if let Some(m) = s.motion.as_mut() {
            let other = if m.space == Space::Tool { joint_speed } else { tool_speed };
            m.brake(space(kind), a, other);
        }
        Ok(())
    }

    fn still(&self) -> bool {
        self.0.motion.is_none()
    }

    fn tcp_pose(&self) -> [f64; 6] {
        self.0.actual_tcp_pose
    }

    fn joints(&self) -> [f64; 6] {
        self.0.actual_q
    }

    fn inverse_kin(&self, pose: [f64; 6], near: [f64; 6]) -> Option<[f64; 6]> {
        let flange = TcpPose(pose).to_isometry() * self.0.tcp().inverse();
        UR5E.inverse_nearest(&flange, &near).ok()
    }

    fn within_safety_limits(&self, target: Target) -> bool {
        match target {
            Target::Pose(p) => self.inverse_kin(p, self.0.actual_q).is_some(),
            Target::Joints(q) => q.iter().all(|x| x.is_finite() && x.abs() <= JOINT_LIMIT_RAD),
        }
    }

    fn set_freedrive(&mut self, on: bool) {
        self.0.freedrive = on;
    }

    fn set_tcp(&mut self, pose: [f64; 6]) {
        self.0.set_tcp_offset(pose);
    }

    fn set_payload(&mut self, mass_kg: f64, cog: Option<[f64; 3]>) {
        self.0.payload = (mass_kg, cog.unwrap_or(self.0.payload.1));
    }

    fn log(&mut self, message: String) {
        self.0.log(message);
    }
}

fn double_inputs(s: &ControllerState, first: usize, n: usize) -> Vec<f64> {
    (first..first + n).map(|i| double_at(&s.inputs, &format!("input_double_register_{i}"))).collect()
}

fn set_state_word(s: &mut ControllerState, word: i32) {
    s.outputs.insert("output_int_register_0".into(), Value::Int32(word));
}

/// ur_rtde's control script: `input_int_register_0` = command, doubles 0..7 = target,
/// speed, acceleration, `input_int_register_1` = asynchronous; `output_int_register_0`
/// = 1 ready, 2 done. An asynchronous move is "done" at once and runs on while the
/// script takes commands (a stop, say); `output_int_register_2` shows it running
/// (bit 15) until it ends, as ur_rtde's async progress word does.
fn step_ur_rtde(s: &mut ControllerState, dt: f64) {
    let running_async = int_at(&s.outputs, "output_int_register_2") & ASYNC_RUNNING != 0;
    match advance(s, dt) {
        Progress::Moving if !running_async => return,
        Progress::Moving => {}
        Progress::Done if running_async => set_int(s, "output_int_register_2", 0),
        Progress::Done => return set_state_word(s, 2),
        Progress::Failed => {
            // As a real script does on an inverse-kinematics failure: it stops.
            s.stop_program("rtde_control: inverse kinematics failed");
            return set_state_word(s, 0);
        }
        Progress::Idle => {}
    }
    let command = int_at(&s.inputs, "input_int_register_0");
    let state_word = int_at(&s.outputs, "output_int_register_0");
    match command {
        0 => set_state_word(s, 1),
        STOP_SCRIPT => {
            s.stop_program("rtde_control: stopScript");
            set_state_word(s, 0);
        }
        _ if state_word != 1 => {}
        MOVEL | MOVEJ => {
            let args = double_inputs(s, 0, 8);
            let target = [args[0], args[1], args[2], args[3], args[4], args[5]];
            let space = if command == MOVEL { Space::Tool } else { Space::Joint };
            let id = s.next_motion;
            s.next_motion += 1;
            s.motion = Some(Motion::new(id, space, s.target_q, &s.tcp(), target, args[6], args[7]));
            if int_at(&s.inputs, "input_int_register_1") != 0 {
                set_int(s, "output_int_register_2", ASYNC_RUNNING);
                set_state_word(s, 2);
            }
        }
        STOPL | STOPJ => {
            let a = double_inputs(s, 0, 1)[0];
            let space = if command == STOPL { Space::Tool } else { Space::Joint };
            if let Some(m) = s.motion.as_mut() {
                m.brake(space, a.max(1e-3), 0.0);
            }
            set_state_word(s, 2);
        }
        // Commands the simulator does not model are acknowledged as done.
        _ => set_state_word(s, 2),
    }
}

fn set_int(s: &mut ControllerState, name: &str, value: i32) {
    s.outputs.insert(name.into(), Value::Int32(value));
}
