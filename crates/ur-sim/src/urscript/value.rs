//! URScript values and their operators.

use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Int(i64),
    Float(f64),
    Bool(bool),
    Str(String),
    List(Vec<Value>),
    /// p[x, y, z, rx, ry, rz]
    Pose([f64; 6]),
    /// What `run` returns: the thread's number.
    Thread(usize),
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Int(v) => write!(f, "{v}"),
            Value::Float(v) => write!(f, "{v}"),
            Value::Bool(v) => write!(f, "{}", if *v { "True" } else { "False" }),
            Value::Str(s) => write!(f, "{s}"),
            Value::List(items) => {
                let items: Vec<String> = items.iter().map(|v| v.to_string()).collect();
                write!(f, "[{}]", items.join(", "))
            }
            Value::Pose(p) => write!(f, "p{p:?}"),
            Value::Thread(t) => write!(f, "<thread {t}>"),
        }
    }
}

impl Value {
    pub fn kind(&self) -> &'static str {
        match self {
            Value::Int(_) => "an integer",
            Value::Float(_) => "a float",
            Value::Bool(_) => "a boolean",
            Value::Str(_) => "a string",
            Value::List(_) => "a list",
            Value::Pose(_) => "a pose",
            Value::Thread(_) => "a thread handle",
        }
    }

    pub fn number(&self) -> Result<f64, String> {
        match self {
            Value::Int(v) => Ok(*v as f64),
            Value::Float(v) => Ok(*v),
            other => Err(format!("expected a number, got {} ({other})", other.kind())),
        }
    }

    pub fn integer(&self) -> Result<i64, String> {
        match self {
            Value::Int(v) => Ok(*v),
            Value::Float(v) if v.fract() == 0.0 => Ok(*v as i64),
            other => Err(format!("expected an integer, got {} ({other})", other.kind())),
        }
    }

    pub fn boolean(&self) -> Result<bool, String> {
        match self {
            Value::Bool(b) => Ok(*b),
            other => Err(format!("expected a boolean, got {} ({other})", other.kind())),
        }
    }

    /// Six numbers, from a pose or a list of six.
    pub fn six(&self) -> Result<[f64; 6], String> {
        match self {
            Value::Pose(p) => Ok(*p),
            Value::List(items) if items.len() == 6 => {
                let mut out = [0.0; 6];
                for (o, v) in out.iter_mut().zip(items) {
                    *o = v.number()?;
                }
                Ok(out)
            }
            other => Err(format!("expected a pose or six joint angles, got {} ({other})", other.kind())),
        }
    }

    pub fn binary(op: &str, a: &Value, b: &Value) -> Result<Value, String> {
        use Value::*;
        match op {
            "==" => return Ok(Bool(equal(a, b))),
            "!=" => return Ok(Bool(!equal(a, b))),
            _ => {}
        }
        if let (Int(x), Int(y)) = (a, b) {
            return Ok(match op {
                "+" => Int(x.wrapping_add(*y)),
                "-" => Int(x.wrapping_sub(*y)),
                "*" => Int(x.wrapping_mul(*y)),
                "/" if *y == 0 => return Err("division by zero".into()),
                "/" if x % y == 0 => Int(x / y),
                "/" => Float(*x as f64 / *y as f64),
                "%" if *y == 0 => return Err("division by zero".into()),
                "%" => Int(x.rem_euclid(*y)),
                "<" => Bool(x < y),
                "<=" => Bool(x <= y),
                ">" => Bool(x > y),
                ">=" => Bool(x >= y),
                _ => return Err(format!("`{op}` does not apply to integers")),
            });
        }
        let (x, y) = (a.number()?, b.number()?);
        Ok(match op {
            "+" => Float(x + y),
            "-" => Float(x - y),
            "*" => Float(x * y),
            "/" => Float(x / y),
            "%" => Float(x.rem_euclid(y)),
            "<" => Bool(x < y),
            "<=" => Bool(x <= y),
            ">" => Bool(x > y),
            ">=" => Bool(x >= y),
            _ => return Err(format!("`{op}` does not apply to numbers")),
        })
    }
}

fn equal(a: &Value, b: &Value) -> bool {
    match (a.number(), b.number()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}
