//! The parser: a program `def name(): … end` into statements and thread
//! declarations. Each statement keeps its source line for runtime errors.

use super::lexer::{tokens, Token};
use super::ParseError;
use std::collections::HashMap;
use std::sync::Arc;

#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    Number {
        value: f64,
        integer: bool,
    },
    Bool(bool),
    Str(String),
    Var(String),
    List(Vec<Expr>),
    Pose(Vec<Expr>),
    Index(Box<Expr>, Box<Expr>),
    Neg(Box<Expr>),
    Not(Box<Expr>),
    Binary(&'static str, Box<Expr>, Box<Expr>),
    Call {
        name: String,
        args: Vec<Expr>,
        named: Vec<(String, Expr)>,
    },
    /// `run name()`: starts a thread, the value is its handle.
    Run(String),
}

#[derive(Debug, Clone, PartialEq)]
pub enum Stmt {
    Assign { name: String, index: Option<Expr>, value: Expr },
    Expr(Expr),
    If { arms: Vec<(Expr, Block)>, otherwise: Block },
    While { condition: Expr, body: Block },
    Kill(Expr),
    Join(Expr),
    Halt,
    Break,
    Continue,
    Return,
    EnterCritical,
    ExitCritical,
}

/// A statement and the source line it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    pub number: usize,
    pub stmt: Stmt,
}

pub type Block = Arc<[Line]>;

/// A parsed program: its name, its body and its threads.
#[derive(Debug, Clone)]
pub struct Script {
    pub name: String,
    pub body: Block,
    pub threads: HashMap<String, Block>,
    /// Names declared `global` (anywhere): assignments to them in a thread write
    /// the program's variable, not a local one.
    pub globals: Vec<String>,
}

struct Parser {
    lines: Vec<(usize, Vec<Token>)>,
    next: usize,
    threads: HashMap<String, Block>,
    globals: Vec<String>,
}

fn error(line: usize, message: impl Into<String>) -> ParseError {
    ParseError { line, message: message.into() }
}

/// Parses a whole program.
pub fn parse(text: &str) -> Result<Script, ParseError> {
    let mut lines = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let t = tokens(l, i + 1)?;
        if !t.is_empty() {
            lines.push((i + 1, t));
        }
    }
    let mut p = Parser { lines, next: 0, threads: HashMap::new(), globals: Vec::new() };
    let Some((number, first)) = p.lines.first().cloned() else {
        return Err(error(1, "empty program"));
    };
    let name = match first.as_slice() {
        [Token::Ident(d), Token::Ident(name), Token::Punct("("), Token::Punct(")"), Token::Punct(":")]
            if d == "def" =>
        {
            name.clone()
        }
        _ => return Err(error(number, "a program starts with `def name():`")),
    };
    p.next = 1;
    let (body, end) = p.block(true)?;
    if end != "end" {
        return Err(error(p.line_number(), format!("`{end}` outside an `if`")));
    }
    if let Some((number, _)) = p.lines.get(p.next) {
        return Err(error(*number, "text after the program's final `end`"));
    }
    Ok(Script { name, body, threads: p.threads, globals: p.globals })
}

impl Parser {
    fn line_number(&self) -> usize {
        self.lines.get(self.next.saturating_sub(1)).map_or(1, |l| l.0)
    }

    /// Statements up to `end`, `elif` or `else` (which one ends it is returned; the
    /// terminating line is consumed, its condition tokens kept for `elif`).
    fn block(&mut self, top: bool) -> Result<(Block, String), ParseError> {
        let mut stmts = Vec::new();
        loop {
            let Some((number, toks)) = self.lines.get(self.next).cloned() else {
                return Err(error(self.line_number(), "missing `end`"));
            };
            self.next += 1;
            if let Some(Token::Ident(word)) = toks.first() {
                match word.as_str() {
                    "end" if toks.len() == 1 => return Ok((stmts.into(), "end".into())),
                    "else" | "elif" => {
                        self.next -= 1;
                        return Ok((stmts.into(), word.clone()));
                    }
                    _ => {}
                }
            }
            if let Some(stmt) = self.statement(number, &toks, top)? {
                stmts.push(Line { number, stmt });
            }
        }
    }

    fn statement(&mut self, number: usize, toks: &[Token], top: bool) -> Result<Option<Stmt>, ParseError> {
        let word = match toks.first() {
            Some(Token::Ident(w)) => w.as_str(),
            _ => "",
        };
        let stmt = match word {
            "thread" => {
                let name = match toks {
                    [_, Token::Ident(n), Token::Punct("("), Token::Punct(")"), Token::Punct(":")] => n.clone(),
                    _ => return Err(error(number, "expected `thread name():`")),
                };
                if !top {
                    return Err(error(number, "a thread is declared at the program's top level"));
                }
                let (body, end) = self.block(false)?;
                if end != "end" {
                    return Err(error(number, format!("`{end}` outside an `if`")));
                }
                if self.threads.insert(name.clone(), body).is_some() {
                    return Err(error(number, format!("thread `{name}` declared twice")));
                }
                return Ok(None);
            }
            "def" => {
                return Err(error(number, "functions inside the program are not in the simulator's URScript subset"))
            }
            "if" => {
                let mut arms = Vec::new();
                let mut condition = self.condition(number, &toks[1..])?;
                loop {
                    let (body, end) = self.block(false)?;
                    arms.push((condition, body));
                    match end.as_str() {
                        "end" => break Stmt::If { arms, otherwise: Arc::from(Vec::new()) },
                        "elif" => {
                            let (n, t) = self.lines[self.next].clone();
                            self.next += 1;
                            condition = self.condition(n, &t[1..])?;
                        }
                        _ => {
                            let (n, t) = self.lines[self.next].clone();
                            self.next += 1;
                            if t.len() != 2 || t[1] != Token::Punct(":") {
                                return Err(error(n, "expected `else:`"));
                            }
                            let (otherwise, end) = self.block(false)?;
                            if end != "end" {
                                return Err(error(self.line_number(), format!("`{end}` after `else`")));
                            }
                            break Stmt::If { arms, otherwise };
                        }
                    }
                }
            }
            "while" => {
                let condition = self.condition(number, &toks[1..])?;
                let (body, end) = self.block(false)?;
                if end != "end" {
                    return Err(error(number, format!("`{end}` inside a `while` without an `if`")));
                }
                Stmt::While { condition, body }
            }
            "kill" => Stmt::Kill(expression(number, &toks[1..])?),
            "join" => Stmt::Join(expression(number, &toks[1..])?),
            "halt" | "break" | "continue" | "return" | "enter_critical" | "exit_critical" => {
                if toks.len() != 1 {
                    return Err(error(number, format!("`{word}` takes nothing after it")));
                }
                match word {
                    "halt" => Stmt::Halt,
                    "break" => Stmt::Break,
                    "continue" => Stmt::Continue,
                    "return" => Stmt::Return,
                    "enter_critical" => Stmt::EnterCritical,
                    _ => Stmt::ExitCritical,
                }
            }
            _ => self.assignment_or_call(number, toks)?,
        };
        Ok(Some(stmt))
    }

    fn condition(&self, number: usize, toks: &[Token]) -> Result<Expr, ParseError> {
        match toks.split_last() {
            Some((Token::Punct(":"), rest)) => expression(number, rest),
            _ => Err(error(number, "a condition ends with `:`")),
        }
    }

    fn assignment_or_call(&mut self, number: usize, toks: &[Token]) -> Result<Stmt, ParseError> {
        let (declared, toks) = match toks.first() {
            Some(Token::Ident(w)) if w == "global" || w == "local" => (w == "global", &toks[1..]),
            _ => (false, toks),
        };
        // `=` outside brackets: a named argument `f(a=1)` is not an assignment.
        let mut depth = 0i32;
        let eq = toks.iter().position(|t| {
            match t {
                Token::Punct("(" | "[") | Token::PoseOpen => depth += 1,
                Token::Punct(")" | "]") => depth -= 1,
                _ => {}
            }
            depth == 0 && *t == Token::Punct("=")
        });
        if let Some(eq) = eq {
            let value = expression(number, &toks[eq + 1..])?;
            let (name, index) = match &toks[..eq] {
                [Token::Ident(n)] => (n.clone(), None),
                [Token::Ident(n), Token::Punct("["), inner @ .., Token::Punct("]")] => {
                    (n.clone(), Some(expression(number, inner)?))
                }
                _ => return Err(error(number, "the left side of `=` must be a name or name[index]")),
            };
            if declared && !self.globals.contains(&name) {
                self.globals.push(name.clone());
            }
            return Ok(Stmt::Assign { name, index, value });
        }
        match expression(number, toks)? {
            call @ Expr::Call { .. } => Ok(Stmt::Expr(call)),
            _ => Err(error(number, "a statement is an assignment, a call or a keyword")),
        }
    }
}

/// Parses one whole expression.
fn expression(number: usize, toks: &[Token]) -> Result<Expr, ParseError> {
    let mut e = ExprParser { toks, at: 0, line: number };
    let expr = e.or()?;
    if e.at != toks.len() {
        return Err(error(number, format!("unexpected {:?}", toks[e.at])));
    }
    Ok(expr)
}

struct ExprParser<'a> {
    toks: &'a [Token],
    at: usize,
    line: usize,
}

impl ExprParser<'_> {
    fn peek(&self) -> Option<&Token> {
        self.toks.get(self.at)
    }

    fn eat(&mut self, p: &str) -> bool {
        if matches!(self.peek(), Some(Token::Punct(q)) if *q == p) {
            self.at += 1;
            true
        } else {
            false
        }
    }

    fn eat_word(&mut self, w: &str) -> bool {
        if matches!(self.peek(), Some(Token::Ident(q)) if q == w) {
            self.at += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, p: &str) -> Result<(), ParseError> {
        if self.eat(p) {
            Ok(())
        } else {
            Err(error(self.line, format!("expected `{p}`")))
        }
    }

    fn or(&mut self) -> Result<Expr, ParseError> {
        let mut left = self.and()?;
        while self.eat_word("or") {
            left = Expr::Binary("or", Box::new(left), Box::new(self.and()?));
        }
        Ok(left)
    }

    fn and(&mut self) -> Result<Expr, ParseError> {
        let mut left = self.not()?;
        while self.eat_word("and") {
            left = Expr::Binary("and", Box::new(left), Box::new(self.not()?));
        }
        Ok(left)
    }

    fn not(&mut self) -> Result<Expr, ParseError> {
        if self.eat_word("not") {
            return Ok(Expr::Not(Box::new(self.not()?)));
        }
        self.comparison()
    }

    fn comparison(&mut self) -> Result<Expr, ParseError> {
        let left = self.sum()?;
        for op in ["==", "!=", "<=", ">=", "<", ">"] {
            if self.eat(op) {
                return Ok(Expr::Binary(op, Box::new(left), Box::new(self.sum()?)));
            }
        }
        Ok(left)
    }

    fn sum(&mut self) -> Result<Expr, ParseError> {
        self.left_associative(&["+", "-"], Self::product)
    }

    fn product(&mut self) -> Result<Expr, ParseError> {
        self.left_associative(&["*", "/", "%"], Self::unary)
    }

    /// `operand (op operand)*` for the operators of one precedence level, grouped
    /// from the left.
    fn left_associative(
        &mut self,
        ops: &[&'static str],
        operand: fn(&mut Self) -> Result<Expr, ParseError>,
    ) -> Result<Expr, ParseError> {
        let mut left = operand(self)?;
        while let Some(op) = ops.iter().copied().find(|op| self.eat(op)) {
            left = Expr::Binary(op, Box::new(left), Box::new(operand(self)?));
        }
        Ok(left)
    }

    fn unary(&mut self) -> Result<Expr, ParseError> {
        if self.eat("-") {
            return Ok(Expr::Neg(Box::new(self.unary()?)));
        }
        let mut e = self.primary()?;
        while self.eat("[") {
            let index = self.or()?;
            self.expect("]")?;
            e = Expr::Index(Box::new(e), Box::new(index));
        }
        Ok(e)
    }

    fn list(&mut self) -> Result<Vec<Expr>, ParseError> {
        let mut items = Vec::new();
        if self.eat("]") {
            return Ok(items);
        }
        loop {
            items.push(self.or()?);
            if self.eat("]") {
                return Ok(items);
            }
            self.expect(",")?;
        }
    }

    fn primary(&mut self) -> Result<Expr, ParseError> {
        let Some(token) = self.peek().cloned() else {
            return Err(error(self.line, "expected an expression"));
        };
        self.at += 1;
        match token {
            Token::Number { value, integer } => Ok(Expr::Number { value, integer }),
            Token::Str(s) => Ok(Expr::Str(s)),
            Token::PoseOpen => Ok(Expr::Pose(self.list()?)),
            Token::Punct("[") => Ok(Expr::List(self.list()?)),
            Token::Punct("(") => {
                let e = self.or()?;
                self.expect(")")?;
                Ok(e)
            }
            Token::Ident(w) if w == "True" => Ok(Expr::Bool(true)),
            Token::Ident(w) if w == "False" => Ok(Expr::Bool(false)),
            Token::Ident(w) if w == "run" => match (self.peek().cloned(), self.toks.get(self.at + 1)) {
                (Some(Token::Ident(name)), Some(Token::Punct("("))) => {
                    self.at += 2;
                    self.expect(")")?;
                    Ok(Expr::Run(name))
                }
                _ => Err(error(self.line, "expected `run name()`")),
            },
            Token::Ident(name) => {
                if !self.eat("(") {
                    return Ok(Expr::Var(name));
                }
                let (mut args, mut named) = (Vec::new(), Vec::new());
                if !self.eat(")") {
                    loop {
                        match (self.peek().cloned(), self.toks.get(self.at + 1)) {
                            (Some(Token::Ident(key)), Some(Token::Punct("="))) => {
                                self.at += 2;
                                named.push((key, self.or()?));
                            }
                            _ if !named.is_empty() => {
                                return Err(error(self.line, "a positional argument after a named one"))
                            }
                            _ => args.push(self.or()?),
                        }
                        if self.eat(")") {
                            break;
                        }
                        self.expect(",")?;
                    }
                }
                Ok(Expr::Call { name, args, named })
            }
            other => Err(error(self.line, format!("unexpected {other:?}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_program_with_threads_loops_and_branches() {
        let s = parse(
            "def prog():\n  global n = 0\n  thread t():\n    n = n + 1\n  end\n  h = run t()\n  \
             while n < 3 and not False:\n    if n == 1:\n      sync()\n    elif n == 2:\n      \
             break\n    else:\n      movel(p[0, 0, 0.1, 0, 0, 0], a=1.2, v=0.25)\n    end\n  end\n  kill h\nend\n",
        )
        .unwrap();
        assert_eq!(s.name, "prog");
        assert_eq!(s.globals, vec!["n".to_string()]);
        assert!(s.threads.contains_key("t"));
        assert_eq!(s.body.len(), 4);
        assert_eq!(s.body[3].number, 16);
        let Stmt::While { body, .. } = &s.body[2].stmt else { panic!("{:?}", s.body[2]) };
        let Stmt::If { arms, otherwise } = &body[0].stmt else { panic!() };
        assert_eq!((arms.len(), otherwise.len()), (2, 1));
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse("def prog():\n  x = (1 + \n  sync()\nend\n").unwrap_err();
        assert_eq!(e.line, 2, "{e}");
        let e = parse("def prog():\n  while True:\n    sync()\nend\n").unwrap_err();
        assert!(e.message.contains("missing `end`"), "{e}");
        let e = parse("def prog():\n  sync()\nend\nsync()\n").unwrap_err();
        assert_eq!(e.line, 4);
        let e = parse("def prog():\n  if x\n  end\nend\n").unwrap_err();
        assert_eq!((e.line, e.message.as_str()), (2, "a condition ends with `:`"));
        let e = parse("def prog():\n  def f():\n  end\nend\n").unwrap_err();
        assert_eq!(e.line, 2);
    }
}
