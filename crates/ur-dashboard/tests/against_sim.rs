//! The dashboard client against the simulator's dashboard server.

use std::time::{Duration, Instant};
use ur_dashboard::{DashboardClient, DashboardError};
use ur_rtde::modes::{RobotMode, RuntimeState, SafetyMode};
use ur_sim::{Ports, Simulator};

#[tokio::test]
async fn power_brakes_program_and_protective_stop() {
    let sim = Simulator::start(&Ports::ephemeral()).await.unwrap();
    let mut dash = DashboardClient::connect(&sim.dashboard_addr().to_string(), Duration::from_secs(2)).await.unwrap();
    assert_eq!(dash.robot_mode().await.unwrap(), RobotMode::PowerOff);
    dash.power_on().await.unwrap();
    // Power-on returns at once; the arm reaches IDLE a little later.
    let deadline = Instant::now() + Duration::from_secs(2);
    while dash.robot_mode().await.unwrap() != RobotMode::Idle {
        assert!(Instant::now() < deadline, "never reached IDLE");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    dash.brake_release().await.unwrap();
    assert_eq!(dash.robot_mode().await.unwrap(), RobotMode::Running);

    // No program loaded: play fails, with the controller's words.
    let err = dash.play().await.unwrap_err();
    assert!(
        matches!(err, DashboardError::Refused { .. }) && err.to_string().contains("Failed to execute: play"),
        "{err}"
    );
    let err = dash.load("notes.txt").await.unwrap_err().to_string();
    assert!(err.contains("File not found: notes.txt"), "{err}");
    dash.load("pr3_control.urp").await.unwrap();
    dash.play().await.unwrap();
    let program = dash.program_state().await.unwrap();
    assert_eq!((program.state, program.program.as_str()), (RuntimeState::Playing, "pr3_control.urp"));
    assert!(dash.is_in_remote_control().await.unwrap());

    // A protective stop: unlocking is refused for 5 s, then accepted.
    sim.state.lock().unwrap().protective_stop();
    assert_eq!(dash.safety_status().await.unwrap(), SafetyMode::ProtectiveStop);
    let err = dash.unlock_protective_stop().await.unwrap_err().to_string();
    assert!(err.contains("Cannot unlock protective stop until 5s"), "{err}");
    {
        let mut s = sim.state.lock().unwrap();
        s.protective_stop_at = Some(s.timestamp - 5.5);
    }
    dash.unlock_protective_stop().await.unwrap();
    assert_eq!(dash.safety_status().await.unwrap(), SafetyMode::Normal);
    dash.stop().await.unwrap();
    assert_eq!(dash.program_state().await.unwrap().state, RuntimeState::Stopped);
}

#[tokio::test]
async fn a_slow_controller_is_no_reply_and_the_next_command_reconnects() {
    let sim = Simulator::start(&Ports::ephemeral()).await.unwrap();
    let mut dash =
        DashboardClient::connect(&sim.dashboard_addr().to_string(), Duration::from_millis(300)).await.unwrap();
    sim.state.lock().unwrap().reply_delay = Duration::from_millis(1000);
    let started = Instant::now();
    let err = dash.power_on().await.unwrap_err();
    assert!(started.elapsed() < Duration::from_millis(600), "gave up after {:?}", started.elapsed());
    assert!(matches!(err, DashboardError::NoReply { ref command, .. } if command == "power on"), "{err}");
    assert!(err.to_string().contains("may still take effect"), "{err}");
    // The late reply to `power on` must not be taken for the next command's: the
    // client reconnected, so `robotmode` gets its own answer.
    sim.state.lock().unwrap().reply_delay = Duration::ZERO;
    tokio::time::sleep(Duration::from_millis(1100)).await;
    let mode = dash.robot_mode().await.unwrap();
    assert!(
        matches!(mode, RobotMode::PowerOn | RobotMode::Idle | RobotMode::Booting | RobotMode::PowerOff),
        "{mode:?}"
    );
}
