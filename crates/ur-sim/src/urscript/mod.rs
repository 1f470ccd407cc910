//! The URScript subset that the project's control program uses, executed the way a
//! controller executes it (`ur-interfaces.md` §5): a program `def name(): … end`
//! with globals, threads (`run`, `kill`, `join`), `if`/`while`, register reads and
//! writes, `sync()`, `sleep`, movel/movej/stopl/stopj, critical sections and `halt`.
//! The simulator runs the program's own text with it, so a syntax error or a race
//! in the script shows in the tests instead of passing against a re-implementation.
//! A text outside the subset is refused with its line named, as the controller's
//! log names it.

mod interpreter;
mod lexer;
mod parser;
mod value;

pub use interpreter::{Controller, Interpreter, MoveKind, Outcome, RuntimeError, Target, STATEMENT_BUDGET, STEP_TIME};
pub use parser::{parse, Script};
pub use value::Value;

/// A program the interpreter cannot run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct ParseError {
    pub line: usize,
    pub message: String,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// A controller whose moves take a fixed number of cycles.
    #[derive(Default)]
    struct Fake {
        inputs: HashMap<usize, i64>,
        outputs: HashMap<usize, i64>,
        /// (id, cycles left) of the move in progress.
        motion: Option<(u64, u32)>,
        next_id: u64,
        abandoned: Vec<u64>,
        stops: Vec<(MoveKind, f64)>,
        log: Vec<String>,
    }

    impl Fake {
        fn tick(&mut self) {
            if let Some((id, left)) = self.motion {
                self.motion = (left > 1).then_some((id, left - 1));
            }
        }
    }

    impl Controller for Fake {
        fn input_int(&self, a: usize) -> i64 {
            self.inputs.get(&a).copied().unwrap_or(0)
        }
        fn input_float(&self, a: usize) -> f64 {
            self.input_int(a) as f64
        }
        fn input_bool(&self, a: usize) -> bool {
            self.input_int(a) != 0
        }
        fn output_int(&self, a: usize) -> i64 {
            self.outputs.get(&a).copied().unwrap_or(0)
        }
        fn output_float(&self, a: usize) -> f64 {
            self.output_int(a) as f64
        }
        fn set_output_int(&mut self, a: usize, v: i64) {
            self.outputs.insert(a, v);
        }
        fn set_output_float(&mut self, a: usize, v: f64) {
            self.outputs.insert(a, v as i64);
        }
        fn set_output_bool(&mut self, a: usize, v: bool) {
            self.outputs.insert(a, i64::from(v));
        }
        fn start_move(&mut self, _: MoveKind, _: Target, _: f64, _: f64) -> Result<u64, String> {
            self.next_id += 1;
            self.motion = Some((self.next_id, 10));
            Ok(self.next_id)
        }
        fn moving(&self, id: u64) -> bool {
            self.motion.is_some_and(|(m, _)| m == id)
        }
        fn abandon_move(&mut self, id: u64) {
            self.abandoned.push(id);
        }
        fn stop(&mut self, kind: MoveKind, a: f64) -> Result<(), String> {
            self.stops.push((kind, a));
            self.motion = self.motion.map(|(id, left)| (id, left.min(2)));
            Ok(())
        }
        fn still(&self) -> bool {
            self.motion.is_none()
        }
        fn tcp_pose(&self) -> [f64; 6] {
            [0.0; 6]
        }
        fn joints(&self) -> [f64; 6] {
            [0.0; 6]
        }
        fn inverse_kin(&self, pose: [f64; 6], _: [f64; 6]) -> Option<[f64; 6]> {
            (pose[0] < 1.0).then_some(pose)
        }
        fn within_safety_limits(&self, _: Target) -> bool {
            true
        }
        fn set_freedrive(&mut self, _: bool) {}
        fn set_tcp(&mut self, _: [f64; 6]) {}
        fn set_payload(&mut self, _: f64, _: Option<[f64; 3]>) {}
        fn log(&mut self, m: String) {
            self.log.push(m);
        }
    }

    fn run(text: &str, fake: &mut Fake, cycles: usize) -> (Interpreter, Outcome) {
        let mut program = Interpreter::new(parse(text).unwrap());
        let mut outcome = Outcome::Running;
        for _ in 0..cycles {
            outcome = program.step(fake, STEP_TIME).clone();
            fake.tick();
            if outcome != Outcome::Running {
                break;
            }
        }
        (program, outcome)
    }

    #[test]
    fn threads_share_globals_and_yield_at_sync() {
        let text = "def prog():\n  global n = 0\n  thread counter():\n    while True:\n      n = n + 1\n      \
                    sync()\n    end\n  end\n  t = run counter()\n  sleep(0.01)\n  kill t\n  \
                    write_output_integer_register(24, n)\nend\n";
        let mut fake = Fake::default();
        let (_, outcome) = run(text, &mut fake, 100);
        assert_eq!(outcome, Outcome::Finished);
        // The counter ran in the cycle it started and in each cycle of the sleep:
        // 10 ms is 5 cycles, and in the 6th the program (thread 0, first in every
        // cycle) woke and killed it before it ran again.
        assert_eq!(fake.outputs[&24], 5);
    }

    #[test]
    fn a_move_blocks_its_thread_and_a_kill_abandons_it() {
        let text = "def prog():\n  thread mover():\n    movel(p[0.1, 0, 0, 0, 0, 0], a=1.2, v=0.25)\n    \
                    write_output_integer_register(24, 2)\n  end\n  m = run mover()\n  sleep(0.006)\n  \
                    kill m\n  stopl(3.0)\n  write_output_integer_register(25, 7)\nend\n";
        let mut fake = Fake::default();
        let (_, outcome) = run(text, &mut fake, 100);
        assert_eq!(outcome, Outcome::Finished);
        assert_eq!(fake.abandoned, vec![1]);
        assert_eq!(fake.stops, vec![(MoveKind::Linear, 3.0)]);
        assert_eq!(fake.outputs.get(&24), None, "the killed thread never reported the move done");
        assert_eq!(fake.outputs[&25], 7);
    }

    #[test]
    fn a_program_that_is_not_stepped_keeps_its_place() {
        let text = "def prog():\n  global i = 0\n  while i < 5:\n    i = i + 1\n    sync()\n  end\nend\n";
        let mut fake = Fake::default();
        let mut program = Interpreter::new(parse(text).unwrap());
        program.step(&mut fake, STEP_TIME);
        program.step(&mut fake, STEP_TIME);
        // Paused for any number of cycles: nothing runs, so i stays.
        assert_eq!(program.global("i"), Some(&Value::Int(2)));
        for _ in 0..3 {
            assert_eq!(program.step(&mut fake, STEP_TIME), &Outcome::Running);
        }
        assert_eq!(program.step(&mut fake, STEP_TIME), &Outcome::Finished);
        assert_eq!(program.global("i"), Some(&Value::Int(5)));
    }

    #[test]
    fn runtime_errors_name_their_line() {
        let mut fake = Fake::default();
        let (_, outcome) = run("def prog():\n  x = 1\n  y = x + z\nend\n", &mut fake, 3);
        assert_eq!(outcome, Outcome::Failed(RuntimeError { line: 3, message: "`z` is not defined".into() }));
        let (_, outcome) = run("def prog():\n  enter_critical\n  sync()\n  exit_critical\nend\n", &mut fake, 3);
        assert!(matches!(&outcome, Outcome::Failed(e) if e.line == 3 && e.message.contains("critical")), "{outcome:?}");
        let (_, outcome) = run("def prog():\n  while True:\n    x = 1\n  end\nend\n", &mut fake, 3);
        assert!(matches!(&outcome, Outcome::Failed(e) if e.message.contains("without using physical time")));
        let (_, outcome) = run("def prog():\n  write_output_integer_register(48, 1)\nend\n", &mut fake, 3);
        assert!(matches!(&outcome, Outcome::Failed(e) if e.message.contains("register 48")), "{outcome:?}");
        let (_, outcome) = run("def prog():\n  x = sync()\nend\n", &mut fake, 3);
        assert!(matches!(&outcome, Outcome::Failed(e) if e.message.contains("as a statement")), "{outcome:?}");
        let (_, outcome) = run("def prog():\n  if 1:\n    halt\n  end\nend\n", &mut fake, 3);
        assert!(matches!(&outcome, Outcome::Failed(e) if e.message.contains("boolean")), "{outcome:?}");
    }

    #[test]
    fn halt_break_and_lists() {
        let text = "def prog():\n  q = [1, 2, 3]\n  q[1] = 5\n  i = 0\n  while True:\n    i = i + 1\n    \
                    if i == 3:\n      break\n    end\n  end\n  write_output_integer_register(1, q[1] * 10 + i)\n  \
                    if get_inverse_kin_has_solution(p[2, 0, 0, 0, 0, 0]):\n    textmsg(\"reachable\")\n  \
                    else:\n    textmsg(\"not \", \"reachable\")\n  end\n  halt\n  \
                    write_output_integer_register(2, 1)\nend\n";
        let mut fake = Fake::default();
        let (_, outcome) = run(text, &mut fake, 3);
        assert_eq!(outcome, Outcome::Halted);
        assert_eq!(fake.outputs[&1], 53);
        assert_eq!(fake.outputs.get(&2), None);
        assert_eq!(fake.log, vec!["not reachable".to_string()]);
    }
}
