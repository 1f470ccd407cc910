//! A simulator running the control program, and a motion client on it.

#![allow(dead_code)]

use std::time::{Duration, Instant};
use ur_kinematics::TcpPose;
use ur_link::{upload_control_program, MotionClient};
use ur_rtde::control_program::DEFAULT_WATCHDOG_S;
use ur_rtde::modes::RobotMode;
use ur_sim::{ControllerState, Ports, Simulator};

pub const T: Duration = Duration::from_secs(10);

/// A powered simulator running the control program (its real text, interpreted).
pub async fn sim_with_program() -> Simulator {
    let sim = Simulator::start(&Ports::ephemeral()).await.unwrap();
    sim.state.lock().unwrap().robot_mode = RobotMode::Running;
    upload(&sim).await;
    sim
}

/// (Re-)uploads the control program and waits until it plays.
pub async fn upload(sim: &Simulator) {
    let (script, rtde) = (sim.script_addr().to_string(), sim.rtde_addr().to_string());
    upload_control_program(&script, &rtde, DEFAULT_WATCHDOG_S, T).await.unwrap();
}

pub async fn ready() -> (Simulator, MotionClient) {
    let sim = sim_with_program().await;
    let client = MotionClient::connect(&sim.rtde_addr().to_string(), T).await.unwrap();
    (sim, client)
}

/// Runs `fault` on the simulator state once the arm has moved `after_m` from where
/// it was when this was called.
pub fn during_move(
    sim: &Simulator,
    after_m: f64,
    fault: impl FnOnce(&mut ControllerState) + Send + 'static,
) -> tokio::task::JoinHandle<()> {
    let state = std::sync::Arc::clone(&sim.state);
    let start = TcpPose(state.lock().unwrap().actual_tcp_pose);
    let deadline = Instant::now() + T;
    tokio::spawn(async move {
        loop {
            assert!(Instant::now() < deadline, "the arm never moved {after_m} m");
            tokio::time::sleep(Duration::from_millis(2)).await;
            let mut s = state.lock().unwrap();
            if s.motion.is_some() && TcpPose(s.actual_tcp_pose).error_to(&start).0 >= after_m {
                return fault(&mut s);
            }
        }
    })
}

pub fn offset(p: TcpPose, dx: f64, dy: f64, dz: f64) -> TcpPose {
    let [x, y, z, rx, ry, rz] = p.0;
    TcpPose([x + dx, y + dy, z + dz, rx, ry, rz])
}

/// Waits until `check` holds on the simulator state.
pub async fn wait_for(sim: &Simulator, what: &str, check: impl Fn(&ControllerState) -> bool) {
    let deadline = Instant::now() + T;
    while !check(&sim.state.lock().unwrap()) {
        assert!(Instant::now() < deadline, "never: {what}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// The arm's TCP pose in the simulator.
pub fn arm(sim: &Simulator) -> TcpPose {
    TcpPose(sim.state.lock().unwrap().actual_tcp_pose)
}

/// Unlocks a protective stop as the dashboard does after its 5 s (the test moves
/// the controller clock's record instead of waiting) and presses play.
pub fn unlock_and_play(s: &mut ControllerState) {
    s.protective_stop_at = Some(s.timestamp - 10.0);
    s.safety_mode = ur_rtde::modes::SafetyMode::Normal;
    s.resume().unwrap();
}
