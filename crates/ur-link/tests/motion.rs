//! The motion API through the project's control program, on the simulator (which
//! interprets the program's own text).

mod common;

use common::*;
use std::time::{Duration, Instant};
use ur_kinematics::TcpPose;
use ur_link::{MotionClient, MotionConfig, MotionError, RtdeConfig, RtdeError, RtdeSession, Tolerance};
use ur_rtde::control_program as reg;
use ur_rtde::modes::{RobotMode, RuntimeState};
use ur_rtde::Value;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_inspection_sequence_reaches_every_pose() {
    let (sim, mut client) = ready().await;
    let home = client.tcp_pose();
    let tol = Tolerance::default();
    // Ten viewpoints around the start, as an inspection would visit them.
    for i in 0..10 {
        let a = i as f64 * std::f64::consts::TAU / 10.0;
        let target = offset(home, 0.05 * a.cos(), 0.05 * a.sin(), -0.02 * (i % 3) as f64);
        client.move_l(target, 1.0, 4.0, tol, T).await.unwrap();
        let (dp, da) = arm(&sim).error_to(&target);
        assert!(dp < tol.position_m && da < tol.angle_rad, "pose {i}: {dp} m, {da} rad");
    }
    // And a joint move.
    let mut q = client.joints();
    q[0] += 0.1;
    client.move_j(q, 1.0, 4.0, tol, T).await.unwrap();
    assert!((sim.state.lock().unwrap().actual_q[0] - q[0]).abs() < tol.joint_rad);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_program_and_an_unpowered_arm_are_errors() {
    let (sim, mut client) = ready().await;
    let target = offset(client.tcp_pose(), 0.0, 0.05, 0.0);
    let stopper = during_move(&sim, 0.005, |s| s.stop_program("dashboard stop"));
    let err = client.move_l(target, 0.1, 1.0, Tolerance::default(), T).await.unwrap_err();
    stopper.await.unwrap();
    assert!(matches!(err, MotionError::ProgramStopped(RuntimeState::Stopped)), "{err}");
    // Now the program is not running at all: refused before anything is sent.
    let err = client.move_l(target, 0.1, 1.0, Tolerance::default(), T).await.unwrap_err();
    assert!(matches!(err, MotionError::ProgramNotRunning(_)), "{err}");

    sim.state.lock().unwrap().robot_mode = RobotMode::PowerOff;
    // The first client still owns the inputs: a second one is told so (after its
    // retry time).
    let config =
        MotionConfig { in_use_retry: Duration::from_millis(100), ..MotionConfig::new(&sim.rtde_addr().to_string()) };
    let refused = MotionClient::connect_with(config.clone()).await.err().unwrap();
    assert!(matches!(&refused, MotionError::Rtde(RtdeError::InUse { fields, .. }) if fields.len() == 11), "{refused}");
    // A controller holds a closed connection's inputs a moment: connect retries.
    drop(client);
    let mut other = MotionClient::connect(&sim.rtde_addr().to_string(), T).await.unwrap();
    let err = other.move_l(target, 0.1, 1.0, Tolerance::default(), T).await.unwrap_err();
    assert!(matches!(err, MotionError::NotReady(RobotMode::PowerOff)), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_client_trips_the_watchdog_and_the_program_stops_the_arm() {
    let sim = sim_with_program().await;
    // A raw session that sends one move command, then nothing.
    let mut cfg = RtdeConfig::orchestrator(&sim.rtde_addr().to_string(), 125.0);
    let mut names = vec![reg::IN_COMMAND.to_string(), reg::IN_SEQUENCE.to_string(), reg::IN_WATCHDOG.to_string()];
    names.extend(reg::target_registers());
    cfg.inputs = vec![names];
    let mut session = RtdeSession::connect(&cfg).await.unwrap();
    let mut target = sim.state.lock().unwrap().actual_tcp_pose;
    target[2] -= 0.2;
    let mut values = vec![Value::Int32(reg::CMD_MOVEL), Value::Int32(1), Value::Int32(1)];
    values.extend(target.iter().chain(&[0.05, 1.0]).map(|x| Value::Double(*x)));
    session.send_inputs(0, &values).await.unwrap();
    wait_for(&sim, "the watchdog stopped the move", |s| {
        s.outputs.get(reg::OUT_STATE) == Some(&Value::Int32(reg::STATE_WATCHDOG)) && s.motion.is_none()
    })
    .await;
    let s = sim.state.lock().unwrap();
    assert!((s.actual_tcp_pose[2] - target[2]).abs() > 0.15, "it did not go on to the target");
    // The program stopped the arm and goes on running: no re-upload is needed.
    assert_eq!(s.runtime_state, RuntimeState::Playing);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cut_connection_ends_the_move_with_an_error() {
    let (sim, mut client) = ready().await;
    let target = offset(client.tcp_pose(), 0.0, 0.0, -0.1);
    let cutter = during_move(&sim, 0.005, |s| s.drop_connections());
    let err = client.move_l(target, 0.1, 1.0, Tolerance::default(), T).await.unwrap_err();
    cutter.await.unwrap();
    assert!(matches!(err, MotionError::Rtde(_)), "{err}");
    assert!(err.to_string().contains("closed"), "{err}");
    // The program stops the arm on its own (the watchdog register stands still).
    wait_for(&sim, "the arm stopped", |s| s.motion.is_none()).await;
    assert!(arm(&sim).error_to(&target).0 > 0.05);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_emergency_stop_ends_the_move_with_its_error() {
    let (sim, mut client) = ready().await;
    let target = offset(client.tcp_pose(), 0.05, 0.0, 0.0);
    let stopper = during_move(&sim, 0.005, |s| s.emergency_stop());
    let err = client.move_l(target, 0.1, 1.0, Tolerance::default(), T).await.unwrap_err();
    stopper.await.unwrap();
    // The emergency stop bit wins over the stopped program it causes.
    assert!(matches!(err, MotionError::EmergencyStop { .. }), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_move_stops_the_arm_on_its_path_and_the_link_stays_usable() {
    let (sim, mut client) = ready().await;
    let start = client.tcp_pose();
    let target = offset(start, 0.2, 0.0, 0.0);
    // 0.2 m at 0.25 m/s takes about 1 s; drop it after 0.4 s, at full speed.
    tokio::select! {
        result = client.move_l(target, 0.25, 1.2, Tolerance::default(), T) => panic!("the move ended first: {result:?}"),
        _ = tokio::time::sleep(Duration::from_millis(400)) => {}
    }
    let dropped_at = arm(&sim);
    // Dropping the move withdrew it: the program brakes at the move's own 1.2 m/s²
    // (0.25² / (2·1.2) = 26 mm), and `stop` returns once the arm stands.
    let stopped = client.stop(2.0).await.unwrap();
    {
        let s = sim.state.lock().unwrap();
        assert!(s.motion.is_none(), "the arm still moves");
        assert_eq!(s.actual_tcp_speed, [0.0; 6]);
        assert_eq!(s.runtime_state, RuntimeState::Playing, "a stop keeps the program running");
        // The servos trail the planner by micrometres as it comes to rest.
        assert!(TcpPose(s.actual_tcp_pose).error_to(&stopped).0 < 1e-5);
    }
    let along = stopped.0[0] - start.0[0];
    let braking = stopped.0[0] - dropped_at.0[0];
    assert!((stopped.0[1] - start.0[1]).abs() < 1e-9 && (stopped.0[2] - start.0[2]).abs() < 1e-9);
    assert!(along > 0.05 && along < 0.19, "stopped {along:.4} m along the 0.2 m move");
    assert!(braking > 0.0 && braking < 0.026 + 0.25 * 0.03, "braked over {braking:.4} m");
    // The socket's framing is intact: the next move goes out and finishes.
    client.move_l(start, 0.5, 2.0, Tolerance::default(), T).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_when_nothing_moves_returns_the_pose() {
    let (sim, mut client) = ready().await;
    let here = client.tcp_pose();
    assert_eq!(client.stop(2.0).await.unwrap(), here);
    assert!(matches!(client.stop(0.0).await, Err(MotionError::OutOfRange { value, .. }) if value == 0.0));
    // The program still takes moves afterwards.
    client.move_l(offset(here, 0.0, 0.0, 0.01), 0.1, 1.0, Tolerance::default(), T).await.unwrap();
    // A protective stop already holds the arm: stopping it is no error.
    sim.state.lock().unwrap().protective_stop();
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(client.stop(2.0).await.unwrap(), client.tcp_pose());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_idle_client_sees_the_newest_state_and_refuses_to_move_in_a_stop() {
    let (sim, mut client) = ready().await;
    // While the client is idle the controller's state changes: an arm moved by
    // hand, then a protective stop. 500 ms is 250 packages.
    let moved = offset(client.tcp_pose(), 0.03, 0.0, 0.0);
    sim.state.lock().unwrap().actual_tcp_pose = moved.0;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(client.tcp_pose(), moved, "the newest package, not the one after the last move");
    sim.state.lock().unwrap().protective_stop();
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(client.safety_mode(), ur_rtde::modes::SafetyMode::ProtectiveStop);
    let err = client.move_l(offset(moved, 0.0, 0.0, 0.01), 0.1, 1.0, Tolerance::default(), T).await.unwrap_err();
    assert!(matches!(err, MotionError::Unsafe(ur_rtde::modes::SafetyMode::ProtectiveStop)), "{err}");
    // Refused before anything was commanded.
    let s = sim.state.lock().unwrap();
    assert!(s.motion.is_none());
    assert_ne!(s.inputs.get(reg::IN_COMMAND), Some(&Value::Int32(reg::CMD_MOVEL)));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_speed_slider_stretches_the_timeout_instead_of_failing_the_move() {
    let (sim, mut client) = ready().await;
    let start = client.tcp_pose();
    // 0.1 m at 0.25 m/s, 1.2 m/s²: 0.61 s at full speed, 1.2 s at half.
    ur_link::set_speed_slider(&sim.rtde_addr().to_string(), 0.5, T).await.unwrap();
    assert_eq!(sim.state.lock().unwrap().speed_slider, 0.5);
    assert!(matches!(ur_link::set_speed_slider("127.0.0.1:1", 1.5, T).await, Err(ur_link::SliderError::OutOfRange(_))));
    let t0 = Instant::now();
    client.move_l(offset(start, 0.0, 0.1, 0.0), 0.25, 1.2, Tolerance::default(), Duration::from_secs(1)).await.unwrap();
    assert!(t0.elapsed() > Duration::from_secs(1), "the slider slowed it: {:?}", t0.elapsed());
    assert!((client.speed_scaling() - 0.5).abs() < 1e-12);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_arm_trails_its_target_in_motion_and_settles_on_it() {
    let (sim, mut client) = ready().await;
    let target = offset(client.tcp_pose(), 0.15, 0.0, 0.0);
    // At the 0.25 m/s cruise the servos' 2 ms lag builds to 0.5 mm (0.3 mm as the
    // cruise begins).
    let lag = {
        let state = std::sync::Arc::clone(&sim.state);
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_millis(2)).await;
                let s = state.lock().unwrap();
                if s.actual_tcp_speed[0] > 0.249 {
                    return TcpPose(s.actual_tcp_pose).error_to(&TcpPose(s.target_tcp_pose)).0;
                }
            }
        })
    };
    client.move_l(target, 0.25, 1.2, Tolerance::default(), T).await.unwrap();
    let lag = lag.await.unwrap();
    assert!(lag > 0.2e-3 && lag < 0.7e-3, "lag {lag} m");
    assert!(arm(&sim).error_to(&target).0 < Tolerance::default().position_m);
}
