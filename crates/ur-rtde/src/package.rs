//! RTDE v2 packages (`ur-interfaces.md` §2.2-2.3) and their wire form.

use crate::error::{context, CodecError};
use crate::frame::{split_frame, Frame, HEADER_LEN, MAX_PACKAGE_LEN};
use crate::types::FieldType;

/// The protocol version this codec speaks.
pub const PROTOCOL_VERSION: u16 = 2;
/// The controller's limit on the name list of one setup request.
const MAX_NAMES_LEN: usize = 2048;

/// Which way a package travels; request and reply share a type letter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Client to controller: requests, input data, client text messages.
    ToController,
    /// Controller to client: replies, output data, controller text messages.
    FromController,
}

/// Severity of a text message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WarningLevel {
    Exception,
    Error,
    Warning,
    Info,
    /// A level this codec does not know, kept as sent.
    Other(u8),
}

impl WarningLevel {
    fn from_byte(b: u8) -> Self {
        match b {
            0 => Self::Exception,
            1 => Self::Error,
            2 => Self::Warning,
            3 => Self::Info,
            other => Self::Other(other),
        }
    }

    fn byte(self) -> u8 {
        match self {
            Self::Exception => 0,
            Self::Error => 1,
            Self::Warning => 2,
            Self::Info => 3,
            Self::Other(b) => b,
        }
    }
}

/// The controller's answer for one requested field of a setup request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetupAnswer {
    Type(FieldType),
    /// No such field.
    NotFound,
    /// An input that another client or a fieldbus adapter already writes.
    InUse,
}

impl SetupAnswer {
    fn name(self) -> &'static str {
        match self {
            Self::Type(t) => t.name(),
            Self::NotFound => "NOT_FOUND",
            Self::InUse => "IN_USE",
        }
    }
}

/// One RTDE package.
#[derive(Debug, Clone, PartialEq)]
pub enum Package {
    /// `V` request.
    RequestProtocolVersion { version: u16 },
    /// `V` reply.
    ProtocolVersionReply { accepted: bool },
    /// `v` request.
    GetControllerVersion,
    /// `v` reply.
    ControllerVersion { major: u32, minor: u32, bugfix: u32, build: u32 },
    /// `M`, either way.
    TextMessage { message: String, source: String, level: WarningLevel },
    /// `O` request: output frequency (Hz) and field names.
    SetupOutputs { frequency: f64, names: Vec<String> },
    /// `O` reply: recipe id and one answer per requested name.
    SetupOutputsReply { recipe_id: u8, answers: Vec<SetupAnswer> },
    /// `I` request: field names.
    SetupInputs { names: Vec<String> },
    /// `I` reply (recipe id 0 when any answer is NOT_FOUND or IN_USE).
    SetupInputsReply { recipe_id: u8, answers: Vec<SetupAnswer> },
    /// `S` request.
    Start,
    /// `S` reply.
    StartReply { accepted: bool },
    /// `P` request.
    Pause,
    /// `P` reply.
    PauseReply { accepted: bool },
    /// `U`, either way: the recipe id and the packed field bytes (see
    /// [`crate::Recipe`] to read or write them).
    Data { recipe_id: u8, payload: Vec<u8> },
}

impl Package {
    /// The type letter on the wire.
    pub fn letter(&self) -> u8 {
        match self {
            Self::RequestProtocolVersion { .. } | Self::ProtocolVersionReply { .. } => b'V',
            Self::GetControllerVersion | Self::ControllerVersion { .. } => b'v',
            Self::TextMessage { .. } => b'M',
            Self::SetupOutputs { .. } | Self::SetupOutputsReply { .. } => b'O',
            Self::SetupInputs { .. } | Self::SetupInputsReply { .. } => b'I',
            Self::Start | Self::StartReply { .. } => b'S',
            Self::Pause | Self::PauseReply { .. } => b'P',
            Self::Data { .. } => b'U',
        }
    }

    /// The package's name in errors.
    fn name(letter: u8, direction: Direction) -> &'static str {
        use Direction::*;
        match (letter, direction) {
            (b'V', ToController) => "request protocol version",
            (b'V', FromController) => "protocol version reply",
            (b'v', ToController) => "get controller version",
            (b'v', FromController) => "controller version reply",
            (b'M', _) => "text message",
            (b'O', ToController) => "setup outputs",
            (b'O', FromController) => "setup outputs reply",
            (b'I', ToController) => "setup inputs",
            (b'I', FromController) => "setup inputs reply",
            (b'S', ToController) => "start",
            (b'S', FromController) => "start reply",
            (b'P', ToController) => "pause",
            (b'P', FromController) => "pause reply",
            (b'U', _) => "data package",
            _ => "package",
        }
    }
}

/// Encodes a package with its header.
pub fn encode(package: &Package) -> Result<Vec<u8>, CodecError> {
    let mut out = vec![0, 0, package.letter()];
    match package {
        Package::RequestProtocolVersion { version } => out.extend_from_slice(&version.to_be_bytes()),
        Package::ProtocolVersionReply { accepted }
        | Package::StartReply { accepted }
        | Package::PauseReply { accepted } => out.push(u8::from(*accepted)),
        Package::GetControllerVersion | Package::Start | Package::Pause => {}
        Package::ControllerVersion { major, minor, bugfix, build } => {
            for v in [major, minor, bugfix, build] {
                out.extend_from_slice(&v.to_be_bytes());
            }
        }
        Package::TextMessage { message, source, level } => {
            for (what, text) in [("message", message), ("source", source)] {
                let len = u8::try_from(text.len()).map_err(|_| CodecError::TooLarge {
                    package: "text message",
                    what: format!("{what} is {} bytes, at most 255 fit", text.len()),
                })?;
                out.push(len);
                out.extend_from_slice(text.as_bytes());
            }
            out.push(level.byte());
        }
        Package::SetupOutputs { frequency, names } => {
            out.extend_from_slice(&frequency.to_be_bytes());
            write_names("setup outputs", names, &mut out)?;
        }
        Package::SetupInputs { names } => write_names("setup inputs", names, &mut out)?,
        Package::SetupOutputsReply { recipe_id, answers } | Package::SetupInputsReply { recipe_id, answers } => {
            out.push(*recipe_id);
            let joined: Vec<&str> = answers.iter().map(|a| a.name()).collect();
            out.extend_from_slice(joined.join(",").as_bytes());
        }
        Package::Data { recipe_id, payload } => {
            out.push(*recipe_id);
            out.extend_from_slice(payload);
        }
    }
    let size = u16::try_from(out.len()).map_err(|_| CodecError::TooLarge {
        package: Package::name(package.letter(), Direction::ToController),
        what: format!("{} bytes, at most {MAX_PACKAGE_LEN} fit the size field", out.len()),
    })?;
    out[..2].copy_from_slice(&size.to_be_bytes());
    Ok(out)
}

fn write_names(package: &'static str, names: &[String], out: &mut Vec<u8>) -> Result<(), CodecError> {
    let joined = names.join(",");
    if let Some(bad) = names.iter().find(|n| n.is_empty() || n.contains(',') || !n.is_ascii()) {
        return Err(CodecError::TooLarge {
            package,
            what: format!("field name {bad:?} is empty, non-ASCII or has a comma"),
        });
    }
    if joined.len() > MAX_NAMES_LEN {
        return Err(CodecError::TooLarge {
            package,
            what: format!("names take {} bytes, the controller accepts at most {MAX_NAMES_LEN}", joined.len()),
        });
    }
    out.extend_from_slice(joined.as_bytes());
    Ok(())
}

/// Decodes the first package of `buf` travelling `direction`: `Ok(None)` while it is
/// incomplete, otherwise the package and the bytes it took.
pub fn decode(direction: Direction, buf: &[u8]) -> Result<Option<(Package, usize)>, CodecError> {
    let Some(frame) = split_frame(buf)? else { return Ok(None) };
    decode_frame(direction, &frame, &buf[..frame.len]).map(|p| Some((p, frame.len)))
}

fn decode_frame(direction: Direction, frame: &Frame<'_>, whole: &[u8]) -> Result<Package, CodecError> {
    let p = frame.payload;
    let name = Package::name(frame.letter, direction);
    let bad = |what: String| CodecError::BadPayload { package: name, what, context: context(p) };
    let exact = |n: usize| {
        if p.len() == n {
            Ok(())
        } else {
            Err(bad(format!("{} payload bytes, expected {n}", p.len())))
        }
    };
    use Direction::*;
    Ok(match (frame.letter, direction) {
        (b'V', ToController) => {
            exact(2)?;
            Package::RequestProtocolVersion { version: u16::from_be_bytes([p[0], p[1]]) }
        }
        (b'V', FromController) => {
            exact(1)?;
            Package::ProtocolVersionReply { accepted: p[0] != 0 }
        }
        (b'v', ToController) => {
            exact(0)?;
            Package::GetControllerVersion
        }
        (b'v', FromController) => {
            exact(16)?;
            let at = |i: usize| u32::from_be_bytes(p[4 * i..4 * i + 4].try_into().expect("4 bytes"));
            Package::ControllerVersion { major: at(0), minor: at(1), bugfix: at(2), build: at(3) }
        }
        (b'M', _) => {
            let mut rest = p;
            let mut text = |what: &str| {
                let (&len, tail) = rest.split_first().ok_or_else(|| bad(format!("no {what} length")))?;
                if tail.len() < len as usize {
                    return Err(bad(format!("{what} length {len} but {} bytes follow", tail.len())));
                }
                let (s, tail) = tail.split_at(len as usize);
                rest = tail;
                // Log text: never fail on it, show what cannot be shown.
                Ok(String::from_utf8_lossy(s).into_owned())
            };
            let message = text("message")?;
            let source = text("source")?;
            match rest {
                [level] => Package::TextMessage { message, source, level: WarningLevel::from_byte(*level) },
                _ => return Err(bad(format!("{} bytes after the source, expected the 1-byte level", rest.len()))),
            }
        }
        (b'O', ToController) => {
            if p.len() < 8 {
                return Err(bad(format!("{} payload bytes, the frequency alone takes 8", p.len())));
            }
            let frequency = f64::from_be_bytes(p[..8].try_into().expect("8 bytes"));
            Package::SetupOutputs { frequency, names: read_names(&p[8..]).map_err(bad)? }
        }
        (b'I', ToController) => Package::SetupInputs { names: read_names(p).map_err(bad)? },
        (b'O' | b'I', FromController) => {
            let (&recipe_id, list) = p.split_first().ok_or_else(|| bad("no recipe id".into()))?;
            let answers = read_names(list)
                .map_err(&bad)?
                .iter()
                .map(|n| match n.as_str() {
                    "NOT_FOUND" => Ok(SetupAnswer::NotFound),
                    "IN_USE" => Ok(SetupAnswer::InUse),
                    other => FieldType::from_name(other)
                        .map(SetupAnswer::Type)
                        .ok_or_else(|| bad(format!("unknown field type {other:?}"))),
                })
                .collect::<Result<Vec<_>, _>>()?;
            if frame.letter == b'O' {
                Package::SetupOutputsReply { recipe_id, answers }
            } else {
                Package::SetupInputsReply { recipe_id, answers }
            }
        }
        (b'S', ToController) => {
            exact(0)?;
            Package::Start
        }
        (b'S', FromController) => {
            exact(1)?;
            Package::StartReply { accepted: p[0] != 0 }
        }
        (b'P', ToController) => {
            exact(0)?;
            Package::Pause
        }
        (b'P', FromController) => {
            exact(1)?;
            Package::PauseReply { accepted: p[0] != 0 }
        }
        (b'U', _) => {
            let (&recipe_id, payload) = p.split_first().ok_or_else(|| bad("no recipe id".into()))?;
            Package::Data { recipe_id, payload: payload.to_vec() }
        }
        (letter, _) => {
            return Err(CodecError::UnknownType { letter, context: context(&whole[..HEADER_LEN.min(whole.len())]) })
        }
    })
}

/// A comma-separated ASCII name list. Tolerates what real clients send: a trailing
/// comma, surrounding whitespace and CR/LF, empty entries (`ur-interfaces.md` §2.7).
fn read_names(bytes: &[u8]) -> Result<Vec<String>, String> {
    let text = std::str::from_utf8(bytes).map_err(|_| "field names are not ASCII".to_string())?;
    if !text.is_ascii() {
        return Err("field names are not ASCII".into());
    }
    Ok(text.split(',').map(str::trim).filter(|n| !n.is_empty()).map(String::from).collect())
}
