//! Executes a parsed program one control cycle at a time, as the controller does:
//! every thread runs until it uses physical time (`sync()`, `sleep`, a move or a
//! stop, `join`), then the next one; threads only yield there, so a critical section
//! is about intent and pairing (physical time inside one is an error, as it is on a
//! controller). A program that is not stepped (paused) keeps every thread, wait and
//! variable exactly as it was.

use super::parser::{Block, Expr, Line, Script, Stmt};
use super::value::Value;
use std::collections::HashMap;

/// How a move is interpolated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveKind {
    /// movel / stopl: a straight line in tool space (m/s, m/s²).
    Linear,
    /// movej / stopj: in joint space (rad/s, rad/s²).
    Joint,
}

/// Where a move goes: a pose, or joint angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    Pose([f64; 6]),
    Joints([f64; 6]),
}

/// What the program sees of the controller and does to it.
pub trait Controller {
    fn input_int(&self, address: usize) -> i64;
    fn input_float(&self, address: usize) -> f64;
    fn input_bool(&self, address: usize) -> bool;
    fn output_int(&self, address: usize) -> i64;
    fn output_float(&self, address: usize) -> f64;
    fn set_output_int(&mut self, address: usize, value: i64);
    fn set_output_float(&mut self, address: usize, value: f64);
    fn set_output_bool(&mut self, address: usize, value: bool);
    /// Starts a move; the number identifies it; an error stops the program.
    fn start_move(&mut self, kind: MoveKind, target: Target, a: f64, v: f64) -> Result<u64, String>;
    /// Whether move `id` still runs (a finished or replaced move does not).
    fn moving(&self, id: u64) -> bool;
    /// The thread that ran move `id` was killed.
    fn abandon_move(&mut self, id: u64);
    /// Decelerates whatever moves (stopl / stopj).
    fn stop(&mut self, kind: MoveKind, a: f64) -> Result<(), String>;
    /// Whether the arm stands still.
    fn still(&self) -> bool;
    fn tcp_pose(&self) -> [f64; 6];
    fn joints(&self) -> [f64; 6];
    /// The inverse kinematics solution nearest `near`, for the active TCP.
    fn inverse_kin(&self, pose: [f64; 6], near: [f64; 6]) -> Option<[f64; 6]>;
    /// Whether a pose or joint target is reachable and within the safety limits.
    fn within_safety_limits(&self, target: Target) -> bool;
    fn set_freedrive(&mut self, on: bool);
    fn set_tcp(&mut self, pose: [f64; 6]);
    fn set_payload(&mut self, mass_kg: f64, cog: Option<[f64; 3]>);
    fn log(&mut self, message: String);
}

/// A runtime error: the program stops, as a controller stops it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct RuntimeError {
    pub line: usize,
    pub message: String,
}

/// Where a program stands after a cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Running,
    /// The main program reached its end.
    Finished,
    /// `halt`.
    Halted,
    Failed(RuntimeError),
}

/// The most statements a thread may run in one cycle without using physical time.
pub const STATEMENT_BUDGET: usize = 100_000;
/// The control cycle, seconds (what `get_steptime()` returns).
pub const STEP_TIME: f64 = 0.002;

#[derive(Debug, Clone)]
enum Wait {
    None,
    /// Until the next cycle.
    Sync,
    Sleep(f64),
    Motion(u64),
    Still,
    Join(usize),
}

#[derive(Debug, Clone)]
struct Frame {
    body: Block,
    pc: usize,
    /// A loop body: when it ends, the `while` above it is evaluated again.
    looping: bool,
}

#[derive(Debug, Clone)]
struct Thread {
    name: String,
    stack: Vec<Frame>,
    locals: HashMap<String, Value>,
    wait: Wait,
    alive: bool,
    critical: usize,
}

/// A program in execution.
#[derive(Debug, Clone)]
pub struct Interpreter {
    script: Script,
    globals: HashMap<String, Value>,
    /// Thread 0 is the program itself; `run` appends.
    threads: Vec<Thread>,
    outcome: Outcome,
}

/// What a statement did to its thread's flow.
enum Flow {
    Next,
    /// The statement pushed a frame or moved the pc itself.
    Jumped,
    /// Physical time: the thread yields until the wait is over.
    Yield(Wait),
    End,
    Halt,
}

type Step<T> = Result<T, String>;

impl Interpreter {
    pub fn new(script: Script) -> Self {
        let main = Thread {
            name: script.name.clone(),
            stack: vec![Frame { body: script.body.clone(), pc: 0, looping: false }],
            locals: HashMap::new(),
            wait: Wait::None,
            alive: true,
            critical: 0,
        };
        Self { script, globals: HashMap::new(), threads: vec![main], outcome: Outcome::Running }
    }

    pub fn name(&self) -> &str {
        &self.script.name
    }

    pub fn outcome(&self) -> &Outcome {
        &self.outcome
    }

    /// The value of a program variable (tests and the simulator's log use it).
    pub fn global(&self, name: &str) -> Option<&Value> {
        self.globals.get(name)
    }

    /// Threads still alive, by name (the program first).
    pub fn live_threads(&self) -> Vec<&str> {
        self.threads.iter().filter(|t| t.alive).map(|t| t.name.as_str()).collect()
    }

    /// Runs one control cycle of `dt` seconds.
    pub fn step(&mut self, ctl: &mut dyn Controller, dt: f64) -> &Outcome {
        if self.outcome != Outcome::Running {
            return &self.outcome;
        }
        let mut i = 0;
        while i < self.threads.len() {
            if self.threads[i].alive && self.ready(i, ctl, dt) {
                if let Err((line, message)) = self.run_thread(i, ctl) {
                    self.outcome = Outcome::Failed(RuntimeError { line, message });
                    return &self.outcome;
                }
                if self.outcome != Outcome::Running {
                    return &self.outcome;
                }
            }
            i += 1;
        }
        &self.outcome
    }

    /// Whether thread `i`'s wait is over this cycle.
    fn ready(&mut self, i: usize, ctl: &dyn Controller, dt: f64) -> bool {
        let done = match &mut self.threads[i].wait {
            Wait::None | Wait::Sync => true,
            Wait::Sleep(left) => {
                *left -= dt;
                *left <= 1e-12
            }
            Wait::Motion(id) => !ctl.moving(*id),
            Wait::Still => ctl.still(),
            Wait::Join(other) => {
                let other = *other;
                !self.threads.get(other).is_some_and(|t| t.alive)
            }
        };
        if done {
            self.threads[i].wait = Wait::None;
        }
        done
    }

    /// Runs thread `i` until it yields or ends; an error names its line.
    fn run_thread(&mut self, i: usize, ctl: &mut dyn Controller) -> Result<(), (usize, String)> {
        for _ in 0..STATEMENT_BUDGET {
            let Some(frame) = self.threads[i].stack.last_mut() else {
                return self.end_thread(i);
            };
            if frame.pc >= frame.body.len() {
                let finished = self.threads[i].stack.pop().expect("a frame");
                if !finished.looping {
                    if let Some(parent) = self.threads[i].stack.last_mut() {
                        parent.pc += 1;
                    }
                }
                continue;
            }
            let line = frame.body[frame.pc].clone();
            let flow = self.execute(i, &line, ctl).map_err(|m| (line.number, m))?;
            match flow {
                Flow::Next => self.advance(i),
                Flow::Jumped => {}
                Flow::Yield(wait) => {
                    if self.threads[i].critical > 0 {
                        return Err((
                            line.number,
                            "physical time (a move, sync or sleep) inside a critical section".into(),
                        ));
                    }
                    self.advance(i);
                    self.threads[i].wait = wait;
                    return Ok(());
                }
                Flow::End => return self.end_thread(i),
                Flow::Halt => {
                    self.outcome = Outcome::Halted;
                    return Ok(());
                }
            }
            if !self.threads[i].alive {
                // The thread killed itself.
                return Ok(());
            }
        }
        let name = self.threads[i].name.clone();
        let line = self.current_line(i);
        Err((line, format!("thread `{name}` ran {STATEMENT_BUDGET} statements without using physical time (a loop without sync()?)")))
    }

    fn current_line(&self, i: usize) -> usize {
        self.threads[i].stack.last().and_then(|f| f.body.get(f.pc)).map_or(0, |l| l.number)
    }

    fn advance(&mut self, i: usize) {
        if let Some(frame) = self.threads[i].stack.last_mut() {
            frame.pc += 1;
        }
    }

    fn end_thread(&mut self, i: usize) -> Result<(), (usize, String)> {
        let t = &mut self.threads[i];
        t.alive = false;
        t.stack.clear();
        t.critical = 0;
        if i == 0 {
            self.outcome = Outcome::Finished;
        }
        Ok(())
    }

    fn execute(&mut self, i: usize, line: &Line, ctl: &mut dyn Controller) -> Step<Flow> {
        Ok(match &line.stmt {
            Stmt::Assign { name, index, value } => {
                let value = self.eval(i, value, ctl)?;
                let global = self.script.globals.contains(name);
                match index {
                    None if global => {
                        self.globals.insert(name.clone(), value);
                    }
                    None => {
                        self.threads[i].locals.insert(name.clone(), value);
                    }
                    Some(index) => {
                        let at = self.eval(i, index, ctl)?.integer()?;
                        let target =
                            if global { self.globals.get_mut(name) } else { self.threads[i].locals.get_mut(name) };
                        store_at(target.ok_or_else(|| format!("`{name}` is not defined"))?, at, value)?;
                    }
                }
                Flow::Next
            }
            Stmt::Expr(Expr::Call { name, args, named }) => return self.call_statement(i, name, args, named, ctl),
            Stmt::Expr(other) => {
                self.eval(i, other, ctl)?;
                Flow::Next
            }
            Stmt::If { arms, otherwise } => {
                let mut chosen = None;
                for (condition, body) in arms.iter() {
                    if self.eval(i, condition, ctl)?.boolean().map_err(|e| format!("if: {e}"))? {
                        chosen = Some(body.clone());
                        break;
                    }
                }
                let body = chosen.unwrap_or_else(|| otherwise.clone());
                self.threads[i].stack.push(Frame { body, pc: 0, looping: false });
                Flow::Jumped
            }
            Stmt::While { condition, body } => {
                if self.eval(i, condition, ctl)?.boolean().map_err(|e| format!("while: {e}"))? {
                    self.threads[i].stack.push(Frame { body: body.clone(), pc: 0, looping: true });
                    Flow::Jumped
                } else {
                    Flow::Next
                }
            }
            Stmt::Break | Stmt::Continue => {
                let stack = &mut self.threads[i].stack;
                loop {
                    let Some(frame) = stack.pop() else { return Err("`break` or `continue` outside a loop".into()) };
                    if frame.looping {
                        break;
                    }
                }
                if matches!(line.stmt, Stmt::Break) {
                    if let Some(parent) = stack.last_mut() {
                        parent.pc += 1;
                    }
                }
                Flow::Jumped
            }
            Stmt::Kill(handle) => {
                let target = self.handle(i, handle, ctl, "kill")?;
                let t = &mut self.threads[target];
                if t.alive {
                    t.alive = false;
                    t.stack.clear();
                    t.critical = 0;
                    if let Wait::Motion(id) = t.wait {
                        ctl.abandon_move(id);
                    }
                    t.wait = Wait::None;
                }
                if target == 0 {
                    self.outcome = Outcome::Finished;
                }
                Flow::Next
            }
            Stmt::Join(handle) => {
                let target = self.handle(i, handle, ctl, "join")?;
                if target == i {
                    return Err("a thread cannot join itself".into());
                }
                Flow::Yield(Wait::Join(target))
            }
            Stmt::Halt => Flow::Halt,
            Stmt::Return => Flow::End,
            Stmt::EnterCritical => {
                self.threads[i].critical += 1;
                Flow::Next
            }
            Stmt::ExitCritical => {
                let t = &mut self.threads[i];
                if t.critical == 0 {
                    return Err("exit_critical without enter_critical".into());
                }
                t.critical -= 1;
                Flow::Next
            }
        })
    }

    fn handle(&mut self, i: usize, e: &Expr, ctl: &mut dyn Controller, what: &str) -> Step<usize> {
        match self.eval(i, e, ctl)? {
            Value::Thread(t) => Ok(t),
            other => Err(format!("{what}: {other} is {}, not a thread handle", other.kind())),
        }
    }

    /// A call as a statement: the calls that use physical time are only allowed here.
    fn call_statement(
        &mut self,
        i: usize,
        name: &str,
        args: &[Expr],
        named: &[(String, Expr)],
        ctl: &mut dyn Controller,
    ) -> Step<Flow> {
        let (values, options) = self.arguments(i, args, named, ctl)?;
        let number = |key: &str, position: usize, default: f64| -> Step<f64> {
            match options.get(key).or(values.get(position)) {
                Some(v) => v.number().map_err(|e| format!("{name}: {key}: {e}")),
                None => Ok(default),
            }
        };
        let flow = match name {
            "sync" => Flow::Yield(Wait::Sync),
            "sleep" => Flow::Yield(Wait::Sleep(number("t", 0, f64::NAN)?)),
            "movel" | "movej" => {
                let target = values.first().ok_or_else(|| format!("{name}: no target"))?;
                let six = target.six().map_err(|e| format!("{name}: {e}"))?;
                let target = match target {
                    Value::Pose(_) => Target::Pose(six),
                    _ => Target::Joints(six),
                };
                let (kind, a, v) = if name == "movel" {
                    (MoveKind::Linear, number("a", 1, 1.2)?, number("v", 2, 0.25)?)
                } else {
                    (MoveKind::Joint, number("a", 1, 1.4)?, number("v", 2, 1.05)?)
                };
                let id = ctl.start_move(kind, target, a, v).map_err(|e| format!("{name}: {e}"))?;
                Flow::Yield(Wait::Motion(id))
            }
            "stopl" | "stopj" => {
                let kind = if name == "stopl" { MoveKind::Linear } else { MoveKind::Joint };
                ctl.stop(kind, number("a", 0, f64::NAN)?).map_err(|e| format!("{name}: {e}"))?;
                Flow::Yield(Wait::Still)
            }
            _ => {
                self.builtin(name, &values, &options, ctl)?;
                Flow::Next
            }
        };
        if let Flow::Yield(Wait::Sleep(t)) = &flow {
            if !(t.is_finite() && *t >= 0.0) {
                return Err(format!("sleep: {t} is not a time"));
            }
        }
        Ok(flow)
    }

    /// A call's positional and named arguments, evaluated left to right.
    fn arguments<'a>(
        &mut self,
        i: usize,
        args: &[Expr],
        named: &'a [(String, Expr)],
        ctl: &mut dyn Controller,
    ) -> Step<(Vec<Value>, HashMap<&'a str, Value>)> {
        let mut values = Vec::with_capacity(args.len());
        for a in args {
            values.push(self.eval(i, a, ctl)?);
        }
        let mut options = HashMap::new();
        for (key, e) in named {
            options.insert(key.as_str(), self.eval(i, e, ctl)?);
        }
        Ok((values, options))
    }

    fn eval(&mut self, i: usize, e: &Expr, ctl: &mut dyn Controller) -> Step<Value> {
        Ok(match e {
            Expr::Number { value, integer: true } => Value::Int(*value as i64),
            Expr::Number { value, .. } => Value::Float(*value),
            Expr::Bool(b) => Value::Bool(*b),
            Expr::Str(s) => Value::Str(s.clone()),
            Expr::Var(name) => self.threads[i]
                .locals
                .get(name)
                .or_else(|| self.globals.get(name))
                .cloned()
                .ok_or_else(|| format!("`{name}` is not defined"))?,
            Expr::List(items) => {
                let mut out = Vec::with_capacity(items.len());
                for item in items {
                    out.push(self.eval(i, item, ctl)?);
                }
                Value::List(out)
            }
            Expr::Pose(items) => {
                if items.len() != 6 {
                    return Err(format!("a pose has 6 numbers, not {}", items.len()));
                }
                let mut p = [0.0; 6];
                for (slot, item) in p.iter_mut().zip(items) {
                    *slot = self.eval(i, item, ctl)?.number()?;
                }
                Value::Pose(p)
            }
            Expr::Index(base, index) => {
                let base = self.eval(i, base, ctl)?;
                let at = self.eval(i, index, ctl)?.integer()?;
                index_of(&base, at)?
            }
            Expr::Neg(inner) => match self.eval(i, inner, ctl)? {
                Value::Int(v) => Value::Int(-v),
                other => Value::Float(-other.number()?),
            },
            Expr::Not(inner) => Value::Bool(!self.eval(i, inner, ctl)?.boolean()?),
            Expr::Binary(op @ ("and" | "or"), a, b) => {
                let a = self.eval(i, a, ctl)?.boolean()?;
                // Short-circuit, as URScript does.
                if (*op == "and" && !a) || (*op == "or" && a) {
                    Value::Bool(a)
                } else {
                    Value::Bool(self.eval(i, b, ctl)?.boolean()?)
                }
            }
            Expr::Binary(op, a, b) => {
                let (a, b) = (self.eval(i, a, ctl)?, self.eval(i, b, ctl)?);
                Value::binary(op, &a, &b)?
            }
            Expr::Run(name) => {
                let body = self.script.threads.get(name).cloned().ok_or_else(|| format!("run: no thread `{name}`"))?;
                self.threads.push(Thread {
                    name: name.clone(),
                    stack: vec![Frame { body, pc: 0, looping: false }],
                    locals: HashMap::new(),
                    wait: Wait::None,
                    alive: true,
                    critical: 0,
                });
                Value::Thread(self.threads.len() - 1)
            }
            Expr::Call { name, args, named } => {
                if matches!(name.as_str(), "sync" | "sleep" | "movel" | "movej" | "stopl" | "stopj") {
                    return Err(format!("{name}() uses physical time: call it as a statement"));
                }
                let (values, options) = self.arguments(i, args, named, ctl)?;
                self.builtin(name, &values, &options, ctl)?
            }
        })
    }

    /// The functions that take no physical time.
    fn builtin(
        &mut self,
        name: &str,
        args: &[Value],
        options: &HashMap<&str, Value>,
        ctl: &mut dyn Controller,
    ) -> Step<Value> {
        let arg = |n: usize| args.get(n).ok_or_else(|| format!("{name}: argument {} missing", n + 1));
        let register = |n: usize, max: usize| -> Step<usize> {
            let a = arg(n)?.integer().map_err(|e| format!("{name}: {e}"))?;
            usize::try_from(a).ok().filter(|a| *a <= max).ok_or_else(|| format!("{name}: register {a} is not 0-{max}"))
        };
        let ok = Value::Bool(true);
        Ok(match name {
            "read_input_integer_register" => Value::Int(ctl.input_int(register(0, 47)?)),
            "read_input_float_register" => Value::Float(ctl.input_float(register(0, 47)?)),
            "read_input_boolean_register" => Value::Bool(ctl.input_bool(register(0, 127)?)),
            "read_output_integer_register" => Value::Int(ctl.output_int(register(0, 47)?)),
            "read_output_float_register" => Value::Float(ctl.output_float(register(0, 47)?)),
            "write_output_integer_register" => {
                let v = arg(1)?.integer().map_err(|e| format!("{name}: {e}"))?;
                let v = i32::try_from(v).map_err(|_| format!("{name}: {v} does not fit in 32 bits"))?;
                ctl.set_output_int(register(0, 47)?, i64::from(v));
                ok
            }
            "write_output_float_register" => {
                ctl.set_output_float(register(0, 47)?, arg(1)?.number()?);
                ok
            }
            "write_output_boolean_register" => {
                ctl.set_output_bool(register(0, 127)?, arg(1)?.boolean()?);
                ok
            }
            "get_steptime" => Value::Float(STEP_TIME),
            "textmsg" => {
                let text: String = args.iter().map(|v| v.to_string()).collect();
                ctl.log(text);
                ok
            }
            "get_actual_tcp_pose" => Value::Pose(ctl.tcp_pose()),
            "get_actual_joint_positions" => Value::List(ctl.joints().iter().map(|q| Value::Float(*q)).collect()),
            "get_inverse_kin" | "get_inverse_kin_has_solution" => {
                let pose = arg(0)?.six()?;
                let near = match options.get("qnear").or(args.get(1)) {
                    Some(v) => v.six()?,
                    None => ctl.joints(),
                };
                let solution = ctl.inverse_kin(pose, near);
                if name == "get_inverse_kin_has_solution" {
                    Value::Bool(solution.is_some())
                } else {
                    let q = solution.ok_or_else(|| format!("{name}: no solution for p{pose:?}"))?;
                    Value::List(q.iter().map(|v| Value::Float(*v)).collect())
                }
            }
            "is_within_safety_limits" => {
                let target = match arg(0)? {
                    Value::Pose(p) => Target::Pose(*p),
                    other => Target::Joints(other.six()?),
                };
                Value::Bool(ctl.within_safety_limits(target))
            }
            "freedrive_mode" | "end_freedrive_mode" => {
                ctl.set_freedrive(name == "freedrive_mode");
                ok
            }
            "set_tcp" => {
                ctl.set_tcp(arg(0)?.six()?);
                ok
            }
            "set_payload" | "set_target_payload" => {
                let cog = match args.get(1) {
                    Some(Value::List(c)) if c.len() == 3 => Some([c[0].number()?, c[1].number()?, c[2].number()?]),
                    Some(other) => return Err(format!("{name}: the centre of gravity is [x, y, z], not {other}")),
                    None => None,
                };
                ctl.set_payload(arg(0)?.number()?, cog);
                ok
            }
            "norm" => match arg(0)? {
                Value::Int(v) => Value::Int(v.abs()),
                Value::Float(v) => Value::Float(v.abs()),
                other => Value::Float(other.six()?.iter().map(|x| x * x).sum::<f64>().sqrt()),
            },
            _ => return Err(format!("`{name}` is not in the simulator's URScript subset")),
        })
    }
}

fn index_of(base: &Value, at: i64) -> Step<Value> {
    let n = match base {
        Value::List(items) => items.len(),
        Value::Pose(_) => 6,
        other => return Err(format!("{other} is {}, which cannot be indexed", other.kind())),
    };
    let k = usize::try_from(at).ok().filter(|k| *k < n).ok_or_else(|| format!("index {at} out of 0..{n}"))?;
    Ok(match base {
        Value::List(items) => items[k].clone(),
        Value::Pose(p) => Value::Float(p[k]),
        _ => unreachable!(),
    })
}

fn store_at(target: &mut Value, at: i64, value: Value) -> Step<()> {
    let n = match target {
        Value::List(items) => items.len(),
        Value::Pose(_) => 6,
        other => return Err(format!("{other} is {}, which cannot be indexed", other.kind())),
    };
    let k = usize::try_from(at).ok().filter(|k| *k < n).ok_or_else(|| format!("index {at} out of 0..{n}"))?;
    match target {
        Value::List(items) => items[k] = value,
        Value::Pose(p) => p[k] = value.number()?,
        _ => unreachable!(),
    }
    Ok(())
}
