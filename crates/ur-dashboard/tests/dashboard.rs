//! Dashboard replies as the reference documents them, and the client against a
//! scripted server on loopback: greeting, replies, refusals, silence, hang-up.

use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpListener;
use ur_dashboard::{Command, DashboardClient, DashboardError, ProgramState, Reply};
use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};

#[test]
fn documented_replies_parse_into_types() {
    let ok = |c: Command, line: &str| c.parse_reply(line).unwrap();
    assert_eq!(ok(Command::PowerOn, "Powering on"), Reply::Done);
    assert_eq!(ok(Command::BrakeRelease, "Brake releasing\r\n"), Reply::Done);
    assert_eq!(ok(Command::Load("/programs/pr3.urp".into()), "Loading program: /programs/pr3.urp"), Reply::Done);
    assert_eq!(ok(Command::Play, "Starting program"), Reply::Done);
    assert_eq!(ok(Command::UnlockProtectiveStop, "Protective stop releasing"), Reply::Done);
    assert_eq!(ok(Command::CloseSafetyPopup, "closing safety popup"), Reply::Done);
    assert_eq!(ok(Command::RobotMode, "Robotmode: RUNNING"), Reply::RobotMode(RobotMode::Running));
    assert_eq!(
        ok(Command::SafetyStatus, "Safetystatus: PROTECTIVE_STOP"),
        Reply::SafetyStatus(SafetyMode::ProtectiveStop)
    );
    assert_eq!(
        ok(Command::ProgramState, "PLAYING pr3_control.urp"),
        Reply::ProgramState(ProgramState { state: RuntimeState::Playing, program: "pr3_control.urp".into() })
    );
    assert_eq!(ok(Command::Running, "Program running: false"), Reply::Running(false));
    assert_eq!(ok(Command::IsInRemoteControl, "true"), Reply::RemoteControl(true));
}

#[test]
fn refusals_and_surprises_quote_the_controller() {
    let err = Command::Load("x.urp".into()).parse_reply("File not found: x.urp").unwrap_err();
    assert!(matches!(err, DashboardError::Refused { .. }));
    assert!(err.to_string().contains("`load x.urp` failed: \"File not found: x.urp\""), "{err}");
    let unlock = "Cannot unlock protective stop until 5s after occurrence. Always inspect cause of protective stop before unlocking";
    let err = Command::UnlockProtectiveStop.parse_reply(unlock).unwrap_err().to_string();
    assert!(err.contains("Cannot unlock protective stop until 5s"), "{err}");
    let err = Command::RobotMode.parse_reply("Robotmode: DANCING").unwrap_err().to_string();
    assert!(err.contains("unexpected reply \"Robotmode: DANCING\""), "{err}");
    let err = Command::ProgramState.parse_reply("STOPPING x").unwrap_err().to_string();
    assert!(err.contains("unexpected"), "{err}");
}

/// A server that greets, then answers each line from `replies` in turn (a `None`
/// entry: stay silent; the end of the list: hang up).
async fn scripted(replies: Vec<Option<&'static str>>) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let address = listener.local_addr().unwrap().to_string();
    tokio::spawn(async move {
        let (stream, _) = listener.accept().await.unwrap();
        let (read, mut write) = stream.into_split();
        write.write_all(b"Connected: Universal Robots Dashboard Server\n").await.unwrap();
        let mut lines = BufReader::new(read).lines();
        for reply in replies {
            let Ok(Some(_command)) = lines.next_line().await else { return };
            match reply {
                Some(text) => write.write_all(format!("{text}\n").as_bytes()).await.unwrap(),
                None => tokio::time::sleep(Duration::from_secs(30)).await,
            }
        }
    });
    address
}

#[tokio::test]
async fn client_round_trip_with_a_scripted_server() {
    let address =
        scripted(vec![Some("Robotmode: IDLE"), Some("Brake releasing"), Some("Failed to execute: play")]).await;
    let mut client = DashboardClient::connect(&address, Duration::from_secs(2)).await.unwrap();
    assert_eq!(client.robot_mode().await.unwrap(), RobotMode::Idle);
    client.brake_release().await.unwrap();
    let err = client.play().await.unwrap_err().to_string();
    assert!(err.contains("Failed to execute: play"), "{err}");
    // The server hangs up after its script.
    let err = client.stop().await.unwrap_err();
    assert!(matches!(err, DashboardError::Closed { .. }), "{err}");
}

#[tokio::test]
async fn a_silent_controller_times_out_within_the_bound() {
    let address = scripted(vec![None]).await;
    let mut client = DashboardClient::connect(&address, Duration::from_millis(300)).await.unwrap();
    let started = Instant::now();
    let err = client.safety_status().await.unwrap_err();
    assert!(matches!(err, DashboardError::NoReply { ref command, .. } if command == "safetystatus"), "{err}");
    assert!(started.elapsed() < Duration::from_secs(2), "took {:?}", started.elapsed());
}

#[tokio::test]
async fn nothing_listening_is_a_clear_error() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let address = listener.local_addr().unwrap().to_string();
    drop(listener);
    let err = DashboardClient::connect(&address, Duration::from_secs(2)).await.err().unwrap().to_string();
    assert!(err.contains(&address), "{err}");
}
