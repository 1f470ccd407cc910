//! An inspection-style motion sequence on the simulator: ten viewpoints around a
//! start pose, each reached by move_l through the project's control program; prints
//! each move's residual error and time; then the CPU the simulator (interpreting the
//! control program at 500 Hz) and the idle client take together over 10 s.
//!
//!   cargo run -p ur-link --example motion_sequence

use std::time::{Duration, Instant};
use ur_kinematics::TcpPose;
use ur_link::{upload_control_program, MotionClient, Tolerance};
use ur_rtde::control_program::DEFAULT_WATCHDOG_S;
use ur_rtde::modes::RobotMode;
use ur_sim::{Ports, Simulator};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let timeout = Duration::from_secs(10);
    let sim = Simulator::start(&Ports::ephemeral()).await.unwrap();
    sim.state.lock().unwrap().robot_mode = RobotMode::Running;
    let (script, rtde) = (sim.script_addr().to_string(), sim.rtde_addr().to_string());
    upload_control_program(&script, &rtde, DEFAULT_WATCHDOG_S, timeout).await.unwrap();
    let mut client = MotionClient::connect(&sim.rtde_addr().to_string(), timeout).await.unwrap();
    let home = client.tcp_pose().0;
    let tol = Tolerance::default();
    let (mut worst_m, mut worst_rad) = (0.0f64, 0.0f64);
    let started = Instant::now();
    for i in 0..10 {
        let a = i as f64 * std::f64::consts::TAU / 10.0;
        // 0.1 m around the start, up and down by up to 4 cm, tilted by up to 10°.
        let target = TcpPose([
            home[0] + 0.1 * a.cos(),
            home[1] + 0.1 * a.sin(),
            home[2] - 0.02 * (i % 3) as f64,
            home[3] + 0.17 * a.sin(),
            home[4],
            home[5],
        ]);
        let t0 = Instant::now();
        client.move_l(target, 0.5, 2.0, tol, timeout).await.unwrap();
        let (dp, da) = TcpPose(sim.state.lock().unwrap().actual_tcp_pose).error_to(&target);
        worst_m = worst_m.max(dp);
        worst_rad = worst_rad.max(da);
        println!(
            "pose {i}: reached in {:.3} s, residual {:.2e} m, {:.2e}°",
            t0.elapsed().as_secs_f64(),
            dp,
            da.to_degrees()
        );
    }
    println!(
        "10 poses in {:.2} s; worst residual {:.2e} m, {:.2e}° (tolerance {} m, {}°)",
        started.elapsed().as_secs_f64(),
        worst_m,
        worst_rad.to_degrees(),
        tol.position_m,
        tol.angle_rad.to_degrees()
    );
    let (cpu0, t0) = (cpu_seconds(), Instant::now());
    tokio::time::sleep(Duration::from_secs(10)).await;
    println!(
        "idle with the program playing and the client kicking its watchdog: {:.1} % of one core over {:.1} s",
        100.0 * (cpu_seconds() - cpu0) / t0.elapsed().as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );
    drop(client);
}

/// utime + stime of this process (clock ticks of 1/100 s on Linux).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}
