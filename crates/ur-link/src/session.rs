//! One RTDE session over TCP.

use std::collections::HashMap;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::TcpStream;
use ur_rtde::{decode, encode, CodecError, Direction, Package, Recipe, Value, PROTOCOL_VERSION};

/// What to ask the controller for.
#[derive(Debug, Clone)]
pub struct RtdeConfig {
    /// host:port (a controller listens on 30004).
    pub address: String,
    /// Output frequency, Hz (e-Series: up to 500).
    pub frequency: f64,
    pub outputs: Vec<String>,
    /// Input recipes, each a list of input names.
    pub inputs: Vec<Vec<String>>,
    /// Longest wait for a connection or a reply.
    pub timeout: Duration,
    /// A stream without a data package for this long is stale.
    pub stale_after: Duration,
}

impl RtdeConfig {
    /// The outputs an orchestrator watches, at `frequency`, from `address`.
    pub fn orchestrator(address: &str, frequency: f64) -> Self {
        let outputs = [
            "timestamp",
            "actual_q",
            "actual_TCP_pose",
            "actual_TCP_speed",
            "robot_mode",
            "safety_mode",
            "safety_status_bits",
            "runtime_state",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain((24..28).map(|i| format!("output_int_register_{i}")))
        .collect();
        Self {
            address: address.into(),
            frequency,
            outputs,
            inputs: vec![],
            timeout: Duration::from_secs(2),
            stale_after: stale_after_for(frequency),
        }
    }
}

/// How long a stream at `frequency` Hz may go without a package before it counts as
/// stale: ten periods, and never under 100 ms (scheduling jitter on a busy client
/// host is tens of milliseconds; a 10 Hz stream gets a second).
pub fn stale_after_for(frequency: f64) -> Duration {
    let periods = if frequency.is_finite() && frequency > 0.0 { 10.0 / frequency } else { 1.0 };
    Duration::from_secs_f64(periods.max(0.1))
}

/// Why a session failed.
#[derive(Debug, thiserror::Error)]
pub enum RtdeError {
    #[error("RTDE at {address}: {source}")]
    Io { address: String, source: std::io::Error },
    #[error("RTDE at {address}: {what} timed out after {seconds:.2} s")]
    Timeout { address: String, what: String, seconds: f64 },
    #[error("RTDE at {address}: the controller closed the connection during {what}")]
    Closed { address: String, what: String },
    #[error("RTDE at {address}: {0}", address = .1)]
    Codec(CodecError, String),
    #[error("RTDE at {address}: the controller refused protocol version {PROTOCOL_VERSION}")]
    VersionRefused { address: String },
    #[error("RTDE at {address}: {what}")]
    Protocol { address: String, what: String },
    /// An output or input recipe the controller refused (names the fields).
    #[error("RTDE at {address}: {what} recipe: {source}")]
    Recipe { address: String, what: &'static str, source: CodecError },
    #[error("RTDE at {address}: no data package for {seconds:.3} s (stale stream)")]
    Stale { address: String, seconds: f64 },
    /// Inputs another client (or a fieldbus adapter) writes; a connection that just
    /// closed keeps its inputs a moment longer.
    #[error("RTDE at {address}: inputs in use by another client or a fieldbus adapter: {}", fields.join(", "))]
    InUse { address: String, fields: Vec<String> },
}

impl RtdeError {
    /// A failed read or write: a reset or broken connection is the peer closing it
    /// (which one the OS reports depends on timing), anything else an I/O error.
    fn transport(address: String, what: &str, source: std::io::Error) -> Self {
        use std::io::ErrorKind::*;
        match source.kind() {
            ConnectionReset | ConnectionAborted | BrokenPipe | UnexpectedEof => {
                Self::Closed { address, what: what.into() }
            }
            _ => Self::Io { address, source },
        }
    }
}

/// One data package of the output recipe, by field name.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSample {
    pub values: HashMap<String, Value>,
}

impl StateSample {
    pub fn get(&self, name: &str) -> Option<&Value> {
        self.values.get(name)
    }
}

/// A started session: outputs stream in, inputs can be written.
pub struct RtdeSession {
    reader: SessionReader,
    writer: SessionWriter,
    pub controller_version: (u32, u32, u32, u32),
}

/// The receiving half of a session ([`RtdeSession::into_split`]): data packages in,
/// so that a task can drain the stream while another writes inputs.
pub struct SessionReader {
    address: String,
    read: OwnedReadHalf,
    buf: Vec<u8>,
    timeout: Duration,
    stale_after: Duration,
    output: Recipe,
}

/// The sending half of a session: input data packages out.
pub struct SessionWriter {
    address: String,
    write: OwnedWriteHalf,
    timeout: Duration,
    inputs: Vec<Recipe>,
}

impl RtdeSession {
    /// Connects and runs the handshake: protocol version, controller version,
    /// output recipe, input recipes, start.
    pub async fn connect(cfg: &RtdeConfig) -> Result<Self, RtdeError> {
        let address = cfg.address.clone();
        let stream = tokio::time::timeout(cfg.timeout, TcpStream::connect(&address))
            .await
            .map_err(|_| RtdeError::Timeout {
                address: address.clone(),
                what: "connect".into(),
                seconds: cfg.timeout.as_secs_f64(),
            })?
            .map_err(|source| RtdeError::Io { address: address.clone(), source })?;
        let _ = stream.set_nodelay(true);
        let (read, write) = stream.into_split();
        let mut s = Self {
            reader: SessionReader {
                address: address.clone(),
                read,
                buf: Vec::new(),
                timeout: cfg.timeout,
                stale_after: cfg.stale_after,
                output: Recipe { id: 0, fields: vec![] },
            },
            writer: SessionWriter { address, write, timeout: cfg.timeout, inputs: vec![] },
            controller_version: (0, 0, 0, 0),
        };
        match s.request(Package::RequestProtocolVersion { version: PROTOCOL_VERSION }, "protocol version").await? {
            Package::ProtocolVersionReply { accepted: true } => {}
            Package::ProtocolVersionReply { accepted: false } => {
                return Err(RtdeError::VersionRefused { address: s.reader.address })
            }
            other => return Err(s.reader.unexpected("protocol version", &other)),
        }
        match s.request(Package::GetControllerVersion, "controller version").await? {
            Package::ControllerVersion { major, minor, bugfix, build } => {
                s.controller_version = (major, minor, bugfix, build)
            }
            other => return Err(s.reader.unexpected("controller version", &other)),
        }
        let setup = Package::SetupOutputs { frequency: cfg.frequency, names: cfg.outputs.clone() };
        match s.request(setup, "output setup").await? {
            Package::SetupOutputsReply { recipe_id, answers } => {
                s.reader.output = Recipe::from_setup(&cfg.outputs, recipe_id, &answers).map_err(|source| {
                    RtdeError::Recipe { address: s.reader.address.clone(), what: "output", source }
                })?;
            }
            other => return Err(s.reader.unexpected("output setup", &other)),
        }
        for names in &cfg.inputs {
            match s.request(Package::SetupInputs { names: names.clone() }, "input setup").await? {
                Package::SetupInputsReply { recipe_id, answers } => {
                    let in_use: Vec<String> = names
                        .iter()
                        .zip(&answers)
                        .filter(|(_, a)| matches!(a, ur_rtde::SetupAnswer::InUse))
                        .map(|(n, _)| n.clone())
                        .collect();
                    if !in_use.is_empty() {
                        return Err(RtdeError::InUse { address: s.reader.address.clone(), fields: in_use });
                    }
                    let recipe = Recipe::from_setup(names, recipe_id, &answers).map_err(|source| {
                        RtdeError::Recipe { address: s.reader.address.clone(), what: "input", source }
                    })?;
                    s.writer.inputs.push(recipe);
                }
                other => return Err(s.reader.unexpected("input setup", &other)),
            }
        }
        match s.request(Package::Start, "start").await? {
            Package::StartReply { accepted: true } => Ok(s),
            Package::StartReply { accepted: false } => Err(RtdeError::Protocol {
                address: s.reader.address,
                what: "the controller refused to start streaming".into(),
            }),
            other => Err(s.reader.unexpected("start", &other)),
        }
    }

    /// The next data package of the output recipe ([`SessionReader::next`]).
    pub async fn next(&mut self) -> Result<StateSample, RtdeError> {
        self.reader.next().await
    }

    /// Writes the values of input recipe `index` ([`SessionWriter::send_inputs`]).
    pub async fn send_inputs(&mut self, index: usize, values: &[Value]) -> Result<(), RtdeError> {
        self.writer.send_inputs(index, values).await
    }

    /// The output recipe the controller set up.
    pub fn output(&self) -> &Recipe {
        &self.reader.output
    }

    /// The two halves, to read and write from different tasks.
    pub fn into_split(self) -> (SessionReader, SessionWriter) {
        (self.reader, self.writer)
    }

    /// Sends a request and returns its reply. The guide lets a controller send a
    /// text message at any time, the handshake included: it is logged and skipped,
    /// as UR's own client skips it.
    async fn request(&mut self, package: Package, what: &str) -> Result<Package, RtdeError> {
        self.writer.write(&package, what).await?;
        let deadline = tokio::time::Instant::now() + self.reader.timeout;
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            // A timeout names the whole wait, not what was left of it after messages.
            let reply = self.reader.read_package(what, left).await.map_err(|e| match e {
                RtdeError::Timeout { address, what, .. } => {
                    RtdeError::Timeout { address, what, seconds: self.reader.timeout.as_secs_f64() }
                }
                other => other,
            })?;
            match reply {
                Package::TextMessage { message, source, level } => {
                    tracing::warn!(address = %self.reader.address, ?level, %source, "controller during {what}: {message}");
                }
                reply => return Ok(reply),
            }
        }
    }
}

impl SessionReader {
    /// The next data package of the output recipe; text messages are logged and
    /// skipped. A stream silent for `stale_after` is an error.
    pub async fn next(&mut self) -> Result<StateSample, RtdeError> {
        loop {
            let package = self.read_package("data", self.stale_after).await.map_err(|e| match e {
                RtdeError::Timeout { address, seconds, .. } => RtdeError::Stale { address, seconds },
                other => other,
            })?;
            match package {
                Package::Data { recipe_id, payload } => {
                    let values = self
                        .output
                        .decode(recipe_id, &payload)
                        .map_err(|e| RtdeError::Codec(e, self.address.clone()))?;
                    let values = self.output.fields.iter().map(|(n, _)| n.clone()).zip(values).collect();
                    return Ok(StateSample { values });
                }
                Package::TextMessage { message, source, level } => {
                    tracing::warn!(address = %self.address, ?level, %source, "controller: {message}");
                }
                other => return Err(self.unexpected("data", &other)),
            }
        }
    }

    async fn read_package(&mut self, what: &str, limit: Duration) -> Result<Package, RtdeError> {
        let deadline = tokio::time::Instant::now() + limit;
        loop {
            if let Some((package, used)) =
                decode(Direction::FromController, &self.buf).map_err(|e| RtdeError::Codec(e, self.address.clone()))?
            {
                self.buf.drain(..used);
                return Ok(package);
            }
            let mut chunk = [0u8; 8192];
            let n = tokio::time::timeout_at(deadline, self.read.read(&mut chunk))
                .await
                .map_err(|_| RtdeError::Timeout {
                    address: self.address.clone(),
                    what: what.into(),
                    seconds: limit.as_secs_f64(),
                })?
                .map_err(|source| RtdeError::transport(self.address.clone(), what, source))?;
            if n == 0 {
                return Err(RtdeError::Closed { address: self.address.clone(), what: what.into() });
            }
            self.buf.extend_from_slice(&chunk[..n]);
        }
    }

    fn unexpected(&self, what: &str, package: &Package) -> RtdeError {
        RtdeError::Protocol {
            address: self.address.clone(),
            what: format!("expected the {what} reply, got {package:?}"),
        }
    }
}

impl SessionWriter {
    /// Writes the values of input recipe `index` (in the order of its names).
    pub async fn send_inputs(&mut self, index: usize, values: &[Value]) -> Result<(), RtdeError> {
        let recipe = self.inputs.get(index).ok_or_else(|| RtdeError::Protocol {
            address: self.address.clone(),
            what: format!("no input recipe {index} (this session has {})", self.inputs.len()),
        })?;
        let package = recipe.encode(values).map_err(|e| RtdeError::Codec(e, self.address.clone()))?;
        self.write(&package, "input data").await
    }

    async fn write(&mut self, package: &Package, what: &str) -> Result<(), RtdeError> {
        let bytes = encode(package).map_err(|e| RtdeError::Codec(e, self.address.clone()))?;
        let address = self.address.clone();
        tokio::time::timeout(self.timeout, self.write.write_all(&bytes))
            .await
            .map_err(|_| RtdeError::Timeout {
                address: address.clone(),
                what: what.into(),
                seconds: self.timeout.as_secs_f64(),
            })?
            .map_err(|source| RtdeError::transport(address, what, source))
    }
}
