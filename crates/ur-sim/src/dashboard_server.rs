//! The dashboard server (TCP 29999, `ur-interfaces.md` §4): the greeting, then one
//! reply line per command line, changing the simulated controller's modes.

use crate::server::TcpServer;
use crate::state::SharedState;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};

/// What the simulator reports as its software version (matches the RTDE `v` reply).
pub const POLYSCOPE_VERSION: &str = "5.15.0.12345";
/// A protective stop cannot be unlocked earlier than this after it occurred.
pub const UNLOCK_DELAY_S: f64 = 5.0;
/// Powering on takes the arm through POWER_ON to IDLE after this long.
const POWER_ON_TIME: Duration = Duration::from_millis(200);

/// Starts the dashboard server on `bind`.
pub async fn start(bind: &str, state: SharedState) -> std::io::Result<TcpServer> {
    TcpServer::start(bind, move |stream, _| serve(stream, Arc::clone(&state))).await
}

async fn serve(stream: TcpStream, state: SharedState) {
    let (read, mut write) = stream.into_split();
    if write.write_all(b"Connected: Universal Robots Dashboard Server\n").await.is_err() {
        return;
    }
    let mut lines = BufReader::new(read).lines();
    while let Ok(Some(line)) = lines.next_line().await {
        let command = line.trim().to_string();
        let delay = state.lock().expect("state lock").reply_delay;
        if !delay.is_zero() {
            tokio::time::sleep(delay).await;
        }
        let reply = answer(&command, &state);
        if write.write_all(format!("{reply}\n").as_bytes()).await.is_err() {
            return;
        }
        if command.eq_ignore_ascii_case("quit") {
            return;
        }
    }
}

/// The reply to one command line (commands are case-insensitive).
fn answer(command: &str, state: &SharedState) -> String {
    let lower = command.to_ascii_lowercase();
    let mut s = state.lock().expect("state lock");
    match lower.as_str() {
        "power on" => {
            s.robot_mode = RobotMode::PowerOn;
            let state = Arc::clone(state);
            tokio::spawn(async move {
                tokio::time::sleep(POWER_ON_TIME).await;
                let mut s = state.lock().expect("state lock");
                if s.robot_mode == RobotMode::PowerOn {
                    s.robot_mode = RobotMode::Idle;
                }
            });
            "Powering on".into()
        }
        "power off" => {
            s.robot_mode = RobotMode::PowerOff;
            s.stop_program("power off");
            "Powering off".into()
        }
        "brake release" => {
            if s.robot_mode == RobotMode::Idle {
                s.robot_mode = RobotMode::Running;
            }
            "Brake releasing".into()
        }
        // A paused program continues where it was, the motion it was doing included.
        "play" if s.runtime_state == RuntimeState::Paused => match s.resume() {
            Ok(()) => "Starting program".into(),
            Err(_) => "Failed to execute: play".into(),
        },
        "play" if s.loaded_program.is_some() && s.safety_mode.allows_motion() && s.robot_mode == RobotMode::Running => {
            s.runtime_state = RuntimeState::Playing;
            "Starting program".into()
        }
        "play" => "Failed to execute: play".into(),
        "stop" => {
            s.stop_program("dashboard stop");
            "Stopped".into()
        }
        "pause" if s.runtime_state == RuntimeState::Playing => {
            s.pause();
            "Pausing program".into()
        }
        "pause" => "Failed to execute: pause".into(),
        "robotmode" => format!("Robotmode: {}", s.robot_mode.name()),
        "safetymode" => format!("Safetymode: {}", s.safety_mode.name()),
        "safetystatus" => format!("Safetystatus: {}", s.safety_mode.name()),
        "programstate" => {
            let state = match s.runtime_state {
                RuntimeState::Playing => "PLAYING",
                RuntimeState::Paused => "PAUSED",
                _ => "STOPPED",
            };
            format!("{state} {}", s.loaded_program.clone().unwrap_or_else(|| "<unnamed>".into()))
        }
        "running" => format!("Program running: {}", s.runtime_state == RuntimeState::Playing),
        "unlock protective stop" => {
            let since = s.timestamp - s.protective_stop_at.unwrap_or(f64::NEG_INFINITY);
            if s.safety_mode != SafetyMode::ProtectiveStop {
                "Protective stop releasing".into()
            } else if since < UNLOCK_DELAY_S {
                "Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective stop before unlocking".into()
            } else {
                s.safety_mode = SafetyMode::Normal;
                s.protective_stop_at = None;
                "Protective stop releasing".into()
            }
        }
        "close safety popup" => "closing safety popup".into(),
        "close popup" => "closing popup".into(),
        "is in remote control" => s.remote_control.to_string(),
        "get serial number" => "20235500001".into(),
        "get robot model" => "UR5".into(),
        "polyscopeversion" => format!("URSoftware {POLYSCOPE_VERSION} (Dec 13 2026)"),
        "version" => POLYSCOPE_VERSION.into(),
        "get loaded program" => match &s.loaded_program {
            Some(p) => format!("Loaded program: {p}"),
            None => "No program loaded".into(),
        },
        "quit" => "Disconnected".into(),
        _ => match lower.strip_prefix("load ") {
            Some(_) => {
                let file = command[5..].trim().to_string();
                if file.ends_with(".urp") {
                    s.loaded_program = Some(file.clone());
                    s.runtime_state = RuntimeState::Stopped;
                    format!("Loading program: {file}")
                } else {
                    format!("File not found: {file}")
                }
            }
            None => format!("could not understand: '{command}'"),
        },
    }
}
