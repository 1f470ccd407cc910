//! Dashboard commands and replies.

use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};

/// The greeting the server sends on connect.
pub const GREETING: &str = "Connected: Universal Robots Dashboard Server";

/// A dashboard command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    PowerOn,
    PowerOff,
    BrakeRelease,
    Load(String),
    Play,
    Stop,
    Pause,
    RobotMode,
    SafetyStatus,
    ProgramState,
    Running,
    UnlockProtectiveStop,
    CloseSafetyPopup,
    IsInRemoteControl,
}

/// The program state of `programState`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProgramState {
    pub state: RuntimeState,
    /// The loaded program's name (empty when none).
    pub program: String,
}

/// A reply, typed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// The command was accepted (power, brakes, load, play, stop, pause, unlock, popup).
    Done,
    RobotMode(RobotMode),
    SafetyStatus(SafetyMode),
    ProgramState(ProgramState),
    Running(bool),
    RemoteControl(bool),
}

/// A reply the command does not allow, quoted, or a transport problem.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// The controller refused or failed the command; its words.
    #[error("dashboard `{command}` failed: {reply:?}")]
    Refused { command: String, reply: String },
    /// A reply that is not one of the command's documented answers.
    #[error("dashboard `{command}`: unexpected reply {reply:?}")]
    Unexpected { command: String, reply: String },
    #[error("dashboard {what} timed out after {seconds:.1} s")]
    Timeout { what: String, seconds: f64 },
    /// A command sent whose reply did not come in time: whether it took effect is
    /// unknown. The client closes the connection (a late reply would otherwise be
    /// read as the next command's) and the next command opens a new one.
    #[error(
        "dashboard `{command}`: no reply within {seconds:.1} s; it may still take effect (the next command reconnects)"
    )]
    NoReply { command: String, seconds: f64 },
    #[error("dashboard connection closed by the controller during {what}")]
    Closed { what: String },
    #[error("dashboard at {address}: {source}")]
    Io { address: String, source: std::io::Error },
}

impl Command {
    /// The command line, without its newline.
    pub fn text(&self) -> String {
        match self {
            Self::PowerOn => "power on".into(),
            Self::PowerOff => "power off".into(),
            Self::BrakeRelease => "brake release".into(),
            Self::Load(file) => format!("load {file}"),
            Self::Play => "play".into(),
            Self::Stop => "stop".into(),
            Self::Pause => "pause".into(),
            Self::RobotMode => "robotmode".into(),
            Self::SafetyStatus => "safetystatus".into(),
            Self::ProgramState => "programState".into(),
            Self::Running => "running".into(),
            Self::UnlockProtectiveStop => "unlock protective stop".into(),
            Self::CloseSafetyPopup => "close safety popup".into(),
            Self::IsInRemoteControl => "is in remote control".into(),
        }
    }

    /// The typed reply to this command, or an error quoting the line.
    pub fn parse_reply(&self, line: &str) -> Result<Reply, DashboardError> {
        let line = line.trim_end_matches(['\r', '\n']);
        let refused = || DashboardError::Refused { command: self.text(), reply: line.to_string() };
        let unexpected = || DashboardError::Unexpected { command: self.text(), reply: line.to_string() };
        let done_if = |ok: bool| if ok { Ok(Reply::Done) } else { Err(refused()) };
        match self {
            Self::PowerOn => done_if(line == "Powering on"),
            Self::PowerOff => done_if(line == "Powering off"),
            Self::BrakeRelease => done_if(line == "Brake releasing"),
            Self::Load(file) => done_if(line == format!("Loading program: {file}")),
            Self::Play => done_if(line == "Starting program"),
            Self::Stop => done_if(line == "Stopped"),
            Self::Pause => done_if(line == "Pausing program"),
            Self::UnlockProtectiveStop => done_if(line == "Protective stop releasing"),
            Self::CloseSafetyPopup => done_if(line.eq_ignore_ascii_case("closing safety popup")),
            Self::RobotMode => line
                .strip_prefix("Robotmode: ")
                .and_then(RobotMode::from_name)
                .map(Reply::RobotMode)
                .ok_or_else(unexpected),
            Self::SafetyStatus => line
                .strip_prefix("Safetystatus: ")
                .and_then(SafetyMode::from_name)
                .map(Reply::SafetyStatus)
                .ok_or_else(unexpected),
            Self::ProgramState => {
                let (state, program) = line.split_once(' ').unwrap_or((line, ""));
                RuntimeState::from_name(state)
                    .filter(|s| matches!(s, RuntimeState::Stopped | RuntimeState::Playing | RuntimeState::Paused))
                    .map(|state| Reply::ProgramState(ProgramState { state, program: program.trim().to_string() }))
                    .ok_or_else(unexpected)
            }
            Self::Running => match line {
                "Program running: true" => Ok(Reply::Running(true)),
                "Program running: false" => Ok(Reply::Running(false)),
                _ => Err(unexpected()),
            },
            Self::IsInRemoteControl => match line {
                "true" => Ok(Reply::RemoteControl(true)),
                "false" => Ok(Reply::RemoteControl(false)),
                _ => Err(unexpected()),
            },
        }
    }
}
