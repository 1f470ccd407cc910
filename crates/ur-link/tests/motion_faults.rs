//! The motion-safety review's defects (`../shared/reference/motion-path-review.md`
//! §2), each reproduced against the simulator: after any fault the arm moves only on
//! a new, explicitly commanded move, and no failed move is reported done.

mod common;

use common::*;
use std::time::Duration;
use ur_kinematics::TcpPose;
use ur_link::{MotionClient, MotionError, Tolerance};
use ur_rtde::control_program as reg;
use ur_rtde::modes::{RuntimeState, SafetyMode};
use ur_rtde::Value;
use ur_sim::motion::Space;

fn tol() -> Tolerance {
    Tolerance::default()
}

/// A move to `target` that a protective stop hits 2 cm along; its error.
async fn protective_stop_mid_move(sim: &ur_sim::Simulator, client: &mut MotionClient, target: TcpPose) -> MotionError {
    let stopper = during_move(sim, 0.02, |s| s.protective_stop());
    let err = client.move_l(target, 0.1, 1.2, tol(), T).await.unwrap_err();
    stopper.await.unwrap();
    err
}

/// Defect 1: a protective stop pauses the program with the move's thread inside
/// movel; unlock and play must not let that move run on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_a_protective_stop_unlock_and_play_do_not_finish_the_abandoned_move() {
    let (sim, mut client) = ready().await;
    let target = offset(client.tcp_pose(), 0.0, 0.0, -0.15);
    let err = protective_stop_mid_move(&sim, &mut client, target).await;
    assert!(matches!(err, MotionError::ProtectiveStop { .. }), "{err}");
    assert_eq!(sim.state.lock().unwrap().runtime_state, RuntimeState::Paused, "a controller pauses the program");
    // The servos settle onto where the planner stopped, then nothing may move.
    tokio::time::sleep(Duration::from_millis(50)).await;
    let held = arm(&sim);
    unlock_and_play(&mut sim.state.lock().unwrap());
    // Half a second after play: the paused movel was ended the first cycle the
    // program ran, the arm did not head on for the old target.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let s = sim.state.lock().unwrap();
    assert!(s.motion.is_none(), "the abandoned move runs on");
    assert!(
        TcpPose(s.actual_tcp_pose).error_to(&held).0 < 1e-6,
        "the arm moved {} m after play",
        TcpPose(s.actual_tcp_pose).error_to(&held).0
    );
    assert_eq!(s.runtime_state, RuntimeState::Playing);
    assert_eq!(s.outputs.get(reg::OUT_STATE), Some(&Value::Int32(reg::STATE_ABORTED)));
}

/// Defect 1, second half: a new move sent at once after play runs alone.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_move_right_after_play_runs_alone() {
    let (sim, mut client) = ready().await;
    let start = client.tcp_pose();
    protective_stop_mid_move(&sim, &mut client, offset(start, 0.0, 0.0, -0.15)).await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    let held = arm(&sim);
    unlock_and_play(&mut sim.state.lock().unwrap());
    // Sideways, not down: any trace of the old move would show in z.
    let sideways = offset(held, 0.05, 0.0, 0.0);
    let watcher = {
        let state = std::sync::Arc::clone(&sim.state);
        tokio::spawn(async move {
            let mut lowest = f64::INFINITY;
            for _ in 0..400 {
                lowest = lowest.min(state.lock().unwrap().actual_tcp_pose[2]);
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
            lowest
        })
    };
    client.move_l(sideways, 0.25, 1.2, tol(), T).await.unwrap();
    let lowest = watcher.await.unwrap();
    assert!(held.0[2] - lowest < 1e-6, "the old move pulled the arm {:.4} m down", held.0[2] - lowest);
    assert!(arm(&sim).error_to(&sideways).0 < 1e-4);
}

/// Defect 1, third half: `stop` during the pause means it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_while_paused_is_latched_until_the_program_runs() {
    let (sim, mut client) = ready().await;
    let target = offset(client.tcp_pose(), 0.0, 0.0, -0.15);
    protective_stop_mid_move(&sim, &mut client, target).await;
    client.stop(2.0).await.unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    let held = arm(&sim);
    unlock_and_play(&mut sim.state.lock().unwrap());
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(arm(&sim).error_to(&held).0 < 1e-6);
    assert!(sim.state.lock().unwrap().motion.is_none());
}

/// A stale stream: the error of the client's own freshness check or of the
/// session's (the receive task ends on a stale stream; the client must reconnect).
fn stale(err: &MotionError) -> bool {
    matches!(err, MotionError::StaleState { .. } | MotionError::Rtde(ur_link::RtdeError::Stale { .. }))
}

/// Defect 2: a command never goes out on stale state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_stream_refuses_a_move_and_withdraws_a_running_one() {
    let (sim, mut client) = ready().await;
    let start = client.tcp_pose();
    sim.state.lock().unwrap().stall_stream = true;
    let err = client.move_l(offset(start, 0.05, 0.0, 0.0), 0.1, 1.2, tol(), T).await.unwrap_err();
    assert!(stale(&err), "{err}");
    assert!(sim.state.lock().unwrap().motion.is_none(), "nothing was commanded");
    assert_ne!(sim.state.lock().unwrap().inputs.get(reg::IN_COMMAND), Some(&Value::Int32(reg::CMD_MOVEL)));
    // The session is over; the next command opens a new one and runs alone.
    sim.state.lock().unwrap().stall_stream = false;
    client.move_l(offset(start, 0.05, 0.0, 0.0), 0.1, 1.2, tol(), T).await.unwrap();
    assert_eq!(client.reconnects(), 1);
    // Mid-move the stream stalls: the client is blind, so the move is withdrawn and
    // the program brakes the arm (before its watchdog would).
    let target = offset(start, 0.15, 0.0, 0.0);
    let staller = during_move(&sim, 0.01, |s| s.stall_stream = true);
    let err = client.move_l(target, 0.1, 1.2, tol(), T).await.unwrap_err();
    staller.await.unwrap();
    assert!(stale(&err), "{err}");
    wait_for(&sim, "the program stopped the arm, the move withdrawn (not its watchdog)", |s| {
        s.motion.is_none() && s.outputs.get(reg::OUT_STATE) == Some(&Value::Int32(reg::STATE_ABORTED))
    })
    .await;
    assert!(arm(&sim).error_to(&target).0 > 0.05);
}

/// Defect 3: every safety stop ends a move with its own error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn safeguard_stop_violation_and_fault_end_the_move() {
    let (sim, mut client) = ready().await;
    let start = client.tcp_pose();
    let stopper = during_move(&sim, 0.01, |s| s.safeguard_stop());
    let err = client.move_l(offset(start, 0.1, 0.0, 0.0), 0.1, 1.2, tol(), T).await.unwrap_err();
    stopper.await.unwrap();
    assert!(matches!(err, MotionError::SafeguardStop { .. }), "{err}");
    {
        let mut s = sim.state.lock().unwrap();
        assert_eq!(s.runtime_state, RuntimeState::Paused);
        s.clear_faults();
        s.resume().unwrap();
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(sim.state.lock().unwrap().motion.is_none(), "the abandoned move runs on after the reset");
    for (mode, expect) in [(SafetyMode::Violation, "violation"), (SafetyMode::Fault, "fault")] {
        let here = client.tcp_pose();
        let stopper = during_move(&sim, 0.005, move |s| s.safety_mode = mode);
        let err = client.move_l(offset(here, 0.0, 0.05, 0.0), 0.1, 1.2, tol(), T).await.unwrap_err();
        stopper.await.unwrap();
        assert!(err.to_string().contains(expect), "{mode:?}: {err}");
        // The withdrawn move is ended by the program once the arm may move again.
        sim.state.lock().unwrap().safety_mode = SafetyMode::Normal;
        wait_for(&sim, "the withdrawn move ended", |s| s.motion.is_none()).await;
    }
}

/// Defect 4: speeds and accelerations in the controller's ranges, reachable targets.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn out_of_range_arguments_and_unreachable_targets_are_refused_before_sending() {
    let (sim, mut client) = ready().await;
    let here = client.tcp_pose();
    let near = offset(here, 0.01, 0.0, 0.0);
    for (v, a) in [(3.5, 1.0), (0.0, 1.0), (0.1, 151.0), (0.1, -1.0)] {
        let err = client.move_l(near, v, a, tol(), T).await.unwrap_err();
        assert!(matches!(err, MotionError::OutOfRange { .. }), "v {v}, a {a}: {err}");
    }
    let q = client.joints();
    let err = client.move_j(q, 3.2, 1.0, tol(), T).await.unwrap_err();
    assert!(matches!(err, MotionError::OutOfRange { what: "joint speed", .. }), "{err}");
    let err = client.move_j(q, 1.0, 41.0, tol(), T).await.unwrap_err();
    assert!(matches!(err, MotionError::OutOfRange { what: "joint acceleration", .. }), "{err}");
    let mut far = q;
    far[1] = 7.0;
    assert!(matches!(client.move_j(far, 1.0, 1.0, tol(), T).await, Err(MotionError::Unreachable(_))));
    let err = client.move_l(offset(here, 2.0, 0.0, 0.0), 0.1, 1.0, tol(), T).await.unwrap_err();
    assert!(matches!(err, MotionError::Unreachable(_)), "{err}");
    assert!(sim.state.lock().unwrap().motion.is_none(), "nothing was sent");
    // The controller's own check: the same answers, from the program.
    let ok = client.check_pose(near).await.unwrap();
    assert!(ok.within_safety_limits);
    let joints = ok.joints.expect("a solution");
    let reached = TcpPose::from_isometry(&ur_kinematics::UR5E.forward(&joints));
    assert!(reached.error_to(&near).0 < 1e-9);
    let out = client.check_pose(offset(here, 2.0, 0.0, 0.0)).await.unwrap();
    assert_eq!((out.joints, out.within_safety_limits), (None, false));
}

/// Defect 5: a stop after a joint move is stopj, at rad/s².
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_after_a_joint_move_is_stopj() {
    let (sim, mut client) = ready().await;
    let mut q = client.joints();
    q[0] += 0.8;
    let handle = client.stop_handle();
    let stopper = {
        let state = std::sync::Arc::clone(&sim.state);
        let start = q[0] - 0.8;
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_millis(2)).await;
                if (state.lock().unwrap().actual_q[0] - start).abs() > 0.1 {
                    return handle.stop(3.0);
                }
            }
        })
    };
    let err = client.move_j(q, 1.0, 2.0, tol(), T).await.unwrap_err();
    stopper.await.unwrap();
    assert!(matches!(err, MotionError::Stopped), "{err}");
    let s = sim.state.lock().unwrap();
    assert_eq!(s.last_stop, Some((Space::Joint, 3.0)));
    assert!(s.motion.is_none() && (s.actual_q[0] - q[0]).abs() > 0.1);
}

/// Defect 6: a timeout stops the arm (and the program keeps running).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_timeout_stops_the_arm() {
    let (sim, mut client) = ready().await;
    let target = offset(client.tcp_pose(), 0.0, 0.2, 0.0);
    let err = client.move_l(target, 0.1, 1.2, tol(), Duration::from_millis(400)).await.unwrap_err();
    assert!(matches!(err, MotionError::Timeout { .. }), "{err}");
    let s = sim.state.lock().unwrap();
    assert!(s.motion.is_none(), "the arm still moves after the timeout");
    assert_eq!(s.runtime_state, RuntimeState::Playing);
    assert!(TcpPose(s.actual_tcp_pose).error_to(&target).0 > 0.1);
}

/// Defect 9: with a camera TCP set, a joint move that reaches its joints is done.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_joint_move_with_a_tcp_set_compares_joints() {
    let (sim, mut client) = ready().await;
    {
        let mut s = sim.state.lock().unwrap();
        s.set_tcp_offset([0.0, 0.05, 0.12, 0.0, 0.0, 0.3]);
    }
    tokio::time::sleep(Duration::from_millis(20)).await;
    let mut q = client.joints();
    q[5] += 0.3;
    client.move_j(q, 1.0, 2.0, tol(), T).await.unwrap();
    // And a straight move of the TCP (not the flange) with it.
    let target = offset(client.tcp_pose(), 0.03, 0.0, 0.0);
    client.move_l(target, 0.2, 1.2, tol(), T).await.unwrap();
    assert_eq!(client.tcp_offset().0, [0.0, 0.05, 0.12, 0.0, 0.0, 0.3]);
}

/// Defect 11: only our program is commanded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foreign_program_is_not_commanded() {
    let (sim, mut client) = ready().await;
    let other = "def other():\n  while True:\n    sync()\n  end\nend\n";
    ur_link::script::send_program(&sim.script_addr().to_string(), other, T).await.unwrap();
    wait_for(&sim, "the other program plays", |s| s.program.as_ref().is_some_and(|p| p.name() == "other")).await;
    // The identity register still shows what our program wrote; its heartbeat
    // stands still.
    tokio::time::sleep(Duration::from_millis(20)).await;
    let err = client.move_l(offset(client.tcp_pose(), 0.01, 0.0, 0.0), 0.1, 1.2, tol(), T).await.unwrap_err();
    assert!(matches!(&err, MotionError::NotOurProgram(why) if why.contains("heartbeat")), "{err}");
    sim.state.lock().unwrap().outputs.insert(reg::OUT_PROGRAM.into(), Value::Int32(7));
    tokio::time::sleep(Duration::from_millis(20)).await;
    let err = client.move_l(offset(client.tcp_pose(), 0.01, 0.0, 0.0), 0.1, 1.2, tol(), T).await.unwrap_err();
    assert!(matches!(&err, MotionError::NotOurProgram(why) if why.contains("identity register 7")), "{err}");
    upload(&sim).await;
    client.move_l(offset(client.tcp_pose(), 0.01, 0.0, 0.0), 0.1, 1.2, tol(), T).await.unwrap();
}

/// A script the controller cannot compile is refused with its line in the log, and
/// a robot in local control drops scripts: the upload says so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_broken_script_and_local_control_are_reported() {
    let sim = sim_with_program().await;
    let broken = "def broken():\n  x = (1 + \nend\n";
    ur_link::script::send_program(&sim.script_addr().to_string(), broken, T).await.unwrap();
    wait_for(&sim, "the script was rejected", |s| s.log.iter().any(|l| l.contains("rejected: line 2"))).await;
    assert_eq!(sim.state.lock().unwrap().runtime_state, RuntimeState::Stopped);
    sim.state.lock().unwrap().remote_control = false;
    let (script, rtde) = (sim.script_addr().to_string(), sim.rtde_addr().to_string());
    let err = ur_link::upload_control_program(&script, &rtde, 0.2, Duration::from_millis(500)).await.unwrap_err();
    assert!(err.to_string().contains("local control"), "{err}");
    assert!(sim.state.lock().unwrap().log.iter().any(|l| l.contains("dropped")));
}

/// Defect 10: the watchdog time is a setting the program reports.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_watchdog_time_is_the_programs_setting() {
    let sim = sim_with_program().await;
    let (script, rtde) = (sim.script_addr().to_string(), sim.rtde_addr().to_string());
    ur_link::upload_control_program(&script, &rtde, 0.5, T).await.unwrap();
    let client = MotionClient::connect(&rtde, T).await.unwrap();
    tokio::time::sleep(Duration::from_millis(20)).await;
    assert_eq!(client.program_watchdog_s(), 0.5);
}

/// A dropped connection: the move fails, the next command reconnects, and nothing
/// of the old move runs again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_a_dropped_connection_the_client_reconnects_without_resuming_the_move() {
    let (sim, mut client) = ready().await;
    let start = client.tcp_pose();
    let old_target = offset(start, 0.0, 0.0, -0.15);
    let cutter = during_move(&sim, 0.01, |s| s.drop_connections());
    let err = client.move_l(old_target, 0.1, 1.2, tol(), T).await.unwrap_err();
    cutter.await.unwrap();
    assert!(matches!(err, MotionError::Rtde(_)), "{err}");
    wait_for(&sim, "the program stopped the abandoned move", |s| s.motion.is_none()).await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    let held = arm(&sim);
    let sideways = offset(held, 0.03, 0.0, 0.0);
    client.move_l(sideways, 0.2, 1.2, tol(), T).await.unwrap();
    assert_eq!(client.reconnects(), 1);
    assert!((arm(&sim).0[2] - held.0[2]).abs() < 1e-6, "the old move's z came back");
}

/// What the orchestrator needs besides moves: freedrive, TCP, payload.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn freedrive_tcp_and_payload_through_the_program() {
    let (sim, mut client) = ready().await;
    client.set_freedrive(true).await.unwrap();
    tokio::time::sleep(Duration::from_millis(20)).await;
    assert!(client.freedrive() && sim.state.lock().unwrap().freedrive);
    let err = client.move_l(offset(client.tcp_pose(), 0.01, 0.0, 0.0), 0.1, 1.2, tol(), T).await.unwrap_err();
    assert!(matches!(err, MotionError::Freedrive), "{err}");
    client.set_freedrive(false).await.unwrap();
    client.set_tcp(TcpPose([0.0, -0.06, 0.05, 0.0, 0.0, 0.0])).await.unwrap();
    client.set_payload(0.8, [0.0, -0.03, 0.04]).await.unwrap();
    tokio::time::sleep(Duration::from_millis(20)).await;
    {
        let s = sim.state.lock().unwrap();
        assert_eq!(s.tcp_offset, [0.0, -0.06, 0.05, 0.0, 0.0, 0.0]);
        assert_eq!(s.payload, (0.8, [0.0, -0.03, 0.04]));
    }
    assert_eq!(client.tcp_offset().0, [0.0, -0.06, 0.05, 0.0, 0.0, 0.0]);
    let err = client.set_payload(7.0, [0.0; 3]).await.unwrap_err();
    assert!(matches!(err, MotionError::BadArgument { what: "payload", .. }), "{err}");
    client.move_l(offset(client.tcp_pose(), 0.02, 0.0, 0.0), 0.1, 1.2, tol(), T).await.unwrap();
}
