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
    reader: BufReader<TcpStream>,
    timeout: Duration,
}

impl DashboardClient {
    /// Connects to `address` (host:port) and checks the greeting.
    pub async fn connect(address: &str, timeout: Duration) -> Result<Self, DashboardError> {
        let io = |source| DashboardError::Io { address: address.to_string(), source };
        let stream = within(timeout, "connect", TcpStream::connect(address)).await?.map_err(io)?;
        stream.set_nodelay(true).map_err(io)?;
        let mut client = Self { address: address.to_string(), reader: BufReader::new(stream), timeout };
        let greeting = client.read_line("the greeting").await?;
        if !greeting.starts_with(GREETING) {
            return Err(DashboardError::Unexpected { command: "(connect)".into(), reply: greeting });
        }
        Ok(client)
    }

    /// Sends `command` and parses its reply.
    pub async fn send(&mut self, command: &Command) -> Result<Reply, DashboardError> {
        let text = command.text();
        let line = format!("{text}\n");
        let address = self.address.clone();
        within(self.timeout, &text, self.reader.get_mut().write_all(line.as_bytes()))
            .await?
            .map_err(|source| DashboardError::Io { address, source })?;
        let reply = self.read_line(&text).await?;
        command.parse_reply(&reply)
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

    async fn read_line(&mut self, what: &str) -> Result<String, DashboardError> {
        let mut line = String::new();
        let address = self.address.clone();
        let n = within(self.timeout, what, self.reader.read_line(&mut line))
            .await?
            .map_err(|source| DashboardError::Io { address, source })?;
        if n == 0 {
            return Err(DashboardError::Closed { what: what.to_string() });
        }
        Ok(line.trim_end_matches(['\r', '\n']).to_string())
    }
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
