//! The dashboard client over TCP.

use crate::protocol::{Command, DashboardError, ProgramState, Reply, GREETING};
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use ur_rtde::modes::{RobotMode, SafetyMode};

/// The dashboard server's port.
pub const DEFAULT_PORT: u16 = 29999;
/// How long any one wait (connect, greeting, reply) may take. `load` blocks until
/// the program is loaded, which takes a few seconds on a real controller.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(10);

/// A connected dashboard client; one command at a time.
pub struct DashboardClient {
    address: String,
    /// `None` after a command went unanswered: the connection is out of step.
    reader: Option<BufReader<TcpStream>>,
    timeout: Duration,
}

impl DashboardClient {
    /// Connects to `address` (host:port) and checks the greeting.
    pub async fn connect(address: &str, timeout: Duration) -> Result<Self, DashboardError> {
        let reader = open(address, timeout).await?;
        Ok(Self { address: address.to_string(), reader: Some(reader), timeout })
    }

    /// Sends `command` and parses its reply.
    pub async fn send(&mut self, command: &Command) -> Result<Reply, DashboardError> {
        let reader = match &mut self.reader {
            Some(reader) => reader,
            None => self.reader.insert(open(&self.address, self.timeout).await?),
        };
        let text = command.text();
        let line = format!("{text}\n");
        let io = |source| DashboardError::Io { address: self.address.clone(), source };
        let exchange = async {
            reader.get_mut().write_all(line.as_bytes()).await.map_err(io)?;
            read_line(reader).await.map_err(io)?.ok_or_else(|| DashboardError::Closed { what: text.clone() })
        };
        match tokio::time::timeout(self.timeout, exchange).await {
            Ok(Ok(reply)) => command.parse_reply(&reply),
            Ok(Err(e)) => {
                self.reader = None;
                Err(e)
            }
            Err(_) => {
                self.reader = None;
                Err(DashboardError::NoReply { command: text, seconds: self.timeout.as_secs_f64() })
            }
        }
    }

    pub async fn power_on(&mut self) -> Result<(), DashboardError> {
        self.send(&Command::PowerOn).await.map(drop)
    }

    pub async fn brake_release(&mut self) -> Result<(), DashboardError> {
        self.send(&Command::BrakeRelease).await.map(drop)
    }

    pub async fn load(&mut self, program: &str) -> Result<(), DashboardError> {
        self.send(&Command::Load(program.into())).await.map(drop)
    }

    pub async fn play(&mut self) -> Result<(), DashboardError> {
        self.send(&Command::Play).await.map(drop)
    }

    pub async fn stop(&mut self) -> Result<(), DashboardError> {
        self.send(&Command::Stop).await.map(drop)
    }

    pub async fn pause(&mut self) -> Result<(), DashboardError> {
        self.send(&Command::Pause).await.map(drop)
    }

    pub async fn unlock_protective_stop(&mut self) -> Result<(), DashboardError> {
        self.send(&Command::UnlockProtectiveStop).await.map(drop)
    }

    pub async fn close_safety_popup(&mut self) -> Result<(), DashboardError> {
        self.send(&Command::CloseSafetyPopup).await.map(drop)
    }

    pub async fn robot_mode(&mut self) -> Result<RobotMode, DashboardError> {
        self.query(Command::RobotMode, |r| if let Reply::RobotMode(m) = r { Some(m) } else { None }).await
    }

    pub async fn safety_status(&mut self) -> Result<SafetyMode, DashboardError> {
        self.query(Command::SafetyStatus, |r| if let Reply::SafetyStatus(s) = r { Some(s) } else { None }).await
    }

    pub async fn program_state(&mut self) -> Result<ProgramState, DashboardError> {
        self.query(Command::ProgramState, |r| if let Reply::ProgramState(p) = r { Some(p) } else { None }).await
    }

    pub async fn is_in_remote_control(&mut self) -> Result<bool, DashboardError> {
        self.query(Command::IsInRemoteControl, |r| if let Reply::RemoteControl(b) = r { Some(b) } else { None }).await
    }

    /// Sends a query and takes its one kind of reply (`Command::parse_reply` only
    /// returns that kind for it).
    async fn query<T>(&mut self, command: Command, pick: fn(Reply) -> Option<T>) -> Result<T, DashboardError> {
        let reply = self.send(&command).await?;
        Ok(pick(reply).unwrap_or_else(|| unreachable!("{} parses to its own reply kind", command.text())))
    }
}

/// Connects and checks the greeting.
async fn open(address: &str, timeout: Duration) -> Result<BufReader<TcpStream>, DashboardError> {
    let io = |source| DashboardError::Io { address: address.to_string(), source };
    let stream = within(timeout, "connect", TcpStream::connect(address)).await?.map_err(io)?;
    stream.set_nodelay(true).map_err(io)?;
    let mut reader = BufReader::new(stream);
    let greeting = within(timeout, "the greeting", read_line(&mut reader))
        .await?
        .map_err(io)?
        .ok_or_else(|| DashboardError::Closed { what: "the greeting".into() })?;
    if !greeting.starts_with(GREETING) {
        return Err(DashboardError::Unexpected { command: "(connect)".into(), reply: greeting });
    }
    Ok(reader)
}

/// One reply line without its line end; `None` when the server closed the connection.
async fn read_line(reader: &mut BufReader<TcpStream>) -> std::io::Result<Option<String>> {
    let mut line = String::new();
    if reader.read_line(&mut line).await? == 0 {
        return Ok(None);
    }
    Ok(Some(line.trim_end_matches(['\r', '\n']).to_string()))
}

async fn within<T>(
    timeout: Duration,
    what: &str,
    f: impl std::future::Future<Output = T>,
) -> Result<T, DashboardError> {
    tokio::time::timeout(timeout, f)
        .await
        .map_err(|_| DashboardError::Timeout { what: what.to_string(), seconds: timeout.as_secs_f64() })
}
