//! The arbiter of protocol correctness: the third-party client `ur-rtde` 1.6.5 (PyPI,
//! installed by scripts/setup into `.venv-ur`) against our simulator. It connects to
//! the controller's fixed ports, so the simulator serves 30004/29999 on its own
//! loopback address.

use std::process::Command;
use ur_rtde::modes::{RobotMode, SafetyMode};
use ur_sim::{Ports, Simulator};

const PYTHON: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv-ur/bin/python");

fn run_python(script: &str) -> String {
    let out = Command::new(PYTHON)
        .args(["-c", script])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {PYTHON} ({e}): run scripts/setup, which installs ur-rtde"));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "ur-rtde failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    stdout
}

fn numbers(line: &str) -> Vec<f64> {
    line.split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e'))
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ur_rtde_receive_interface_reads_the_simulated_state() {
    let host = "127.0.0.41";
    let sim = Simulator::start(&Ports::standard(host)).await.expect("ports 30004/29999 free on 127.0.0.41");
    let pose = [0.41, -0.13, 0.27, 0.1, 3.0, -0.2];
    let q = [0.3, -1.2, 1.4, -1.8, -1.57, 0.5];
    {
        let mut s = sim.state.lock().unwrap();
        s.robot_mode = RobotMode::Running;
        s.safety_mode = SafetyMode::Reduced;
        s.actual_tcp_pose = pose;
        s.actual_q = q;
    }
    let script = format!(
        r#"
import time, rtde_receive
r = rtde_receive.RTDEReceiveInterface("{host}", 500.0,
    ["timestamp", "actual_TCP_pose", "actual_q", "robot_mode", "safety_mode", "runtime_state"])
t0 = r.getTimestamp(); time.sleep(0.2); t1 = r.getTimestamp()
print("pose", r.getActualTCPPose())
print("q", r.getActualQ())
print("modes", r.getRobotMode(), r.getSafetyMode())
print("time", t0, t1)
r.disconnect()
"#
    );
    let out = tokio::task::spawn_blocking(move || run_python(&script)).await.unwrap();
    // The values after each line's key word.
    let line = |key: &str| {
        let l = out.lines().find(|l| l.starts_with(key)).unwrap_or_else(|| panic!("no {key} in {out}"));
        l[key.len()..].to_string()
    };
    let got_pose = numbers(&line("pose"));
    let got_q = numbers(&line("q"));
    assert!(got_pose.iter().zip(pose).all(|(a, b)| (a - b).abs() < 1e-12), "{got_pose:?} vs {pose:?}");
    assert!(got_q.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-12), "{got_q:?} vs {q:?}");
    assert_eq!(numbers(&line("modes")), vec![7.0, 2.0], "RUNNING, REDUCED");
    let t = numbers(&line("time"));
    assert!(t[1] - t[0] > 0.1, "the controller clock runs as ur-rtde sees it: {t:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ur_rtde_dashboard_client_drives_the_simulated_controller() {
    let host = "127.0.0.42";
    let sim = Simulator::start(&Ports::standard(host)).await.expect("ports 30004/29999 free on 127.0.0.42");
    let script = format!(
        r#"
import time, dashboard_client
d = dashboard_client.DashboardClient("{host}")
d.connect()
print("connected", int(d.isConnected()))
print("mode0", d.robotmode())
d.powerOn()
for _ in range(100):
    if "IDLE" in d.robotmode(): break
    time.sleep(0.02)
d.brakeRelease()
print("mode1", d.robotmode())
d.loadURP("pr3_control.urp")
d.play()
print("running", int(d.running()))
print("version", d.polyscopeVersion())
d.disconnect()
"#
    );
    let out = tokio::task::spawn_blocking(move || run_python(&script)).await.unwrap();
    for expected in
        ["connected 1", "mode0 Robotmode: POWER_OFF", "mode1 Robotmode: RUNNING", "running 1", "version 5.15.0.12345"]
    {
        assert!(out.lines().any(|l| l.trim() == expected), "no {expected:?} in:\n{out}");
    }
    let s = sim.state.lock().unwrap();
    assert_eq!(s.robot_mode, RobotMode::Running);
    assert_eq!(s.loaded_program.as_deref(), Some("pr3_control.urp"));
    assert_eq!(s.runtime_state, ur_rtde::modes::RuntimeState::Playing);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ur_rtde_default_field_list_is_served_with_the_official_types() {
    // With no variable list ur_rtde asks for its whole default list (two `v`, one
    // `O` at 500 Hz) and decodes the packages with its own type table: one wrong
    // size in our table would shift every field after it.
    let host = "127.0.0.43";
    let sim = Simulator::start(&Ports::standard(host)).await.expect("ports 30004/29999 free on 127.0.0.43");
    let pose = [0.2, 0.3, 0.4, 0.0, 0.0, 1.0];
    {
        let mut s = sim.state.lock().unwrap();
        s.actual_tcp_pose = pose;
        s.robot_mode = RobotMode::Idle;
        s.safety_mode = SafetyMode::Normal;
    }
    let script = format!(
        r#"
import time, rtde_receive
r = rtde_receive.RTDEReceiveInterface("{host}")
time.sleep(0.1)
print("pose", r.getActualTCPPose())
print("modes", r.getRobotMode(), r.getSafetyMode(), r.getRuntimeState())
print("bits", r.getSafetyStatusBits())
r.disconnect()
"#
    );
    let out = tokio::task::spawn_blocking(move || run_python(&script)).await.unwrap();
    let line = |key: &str| {
        let l = out.lines().find(|l| l.starts_with(key)).unwrap_or_else(|| panic!("no {key} in {out}"));
        l[key.len()..].to_string()
    };
    let got = numbers(&line("pose"));
    assert!(got.iter().zip(pose).all(|(a, b)| (a - b).abs() < 1e-12), "{got:?}");
    // IDLE, NORMAL, STOPPED; safety bit 0 = normal mode.
    assert_eq!(numbers(&line("modes")), vec![5.0, 1.0, 1.0]);
    assert_eq!(numbers(&line("bits")), vec![1.0]);
}

/// A simulator on `host` with the arm powered and its brakes released.
async fn running_sim(host: &str) -> Simulator {
    let sim = Simulator::start(&Ports::standard(host)).await.unwrap_or_else(|e| panic!("ports on {host}: {e}"));
    sim.state.lock().unwrap().robot_mode = RobotMode::Running;
    sim
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ur_rtde_control_interface_moves_the_simulated_arm() {
    let host = "127.0.0.44";
    let sim = running_sim(host).await;
    let start = sim.state.lock().unwrap().actual_tcp_pose;
    let target = [start[0] + 0.03, start[1] - 0.02, start[2] - 0.05, start[3], start[4], start[5]];
    let script = format!(
        r#"
import time, rtde_control
c = rtde_control.RTDEControlInterface("{host}")
t0 = time.time()
print("moveL", int(c.moveL({target:?}, 0.25, 1.2)), time.time() - t0)
c.stopScript()
c.disconnect()
"#
    );
    let out = tokio::task::spawn_blocking(move || run_python(&script)).await.unwrap();
    let line = out.lines().find(|l| l.starts_with("moveL")).unwrap_or_else(|| panic!("{out}"));
    let fields = numbers(&line["moveL".len()..]);
    assert_eq!(fields[0], 1.0, "moveL returned false: {out}");
    // 0.0616 m at 0.25 m/s with 1.2 m/s² ramps: d/v + v/a = 0.455 s, not instantly.
    assert!(fields[1] > 0.44 && fields[1] < 2.0, "moveL took {} s", fields[1]);
    let s = sim.state.lock().unwrap();
    let (dp, da) = ur_kinematics::TcpPose(s.actual_tcp_pose).error_to(&ur_kinematics::TcpPose(target));
    assert!(dp < 1e-4 && da < 1e-3, "reached within {dp} m, {da} rad");
    assert_eq!(s.runtime_state, ur_rtde::modes::RuntimeState::Stopped, "stopScript ended the program");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_protective_stop_mid_move_makes_ur_rtde_move_l_return_false() {
    let host = "127.0.0.45";
    let sim = running_sim(host).await;
    let start = sim.state.lock().unwrap().actual_tcp_pose;
    let target = [start[0], start[1], start[2] - 0.1, start[3], start[4], start[5]];
    let script = format!(
        r#"
import time, rtde_control, rtde_receive
c = rtde_control.RTDEControlInterface("{host}")
print("moveL", int(c.moveL({target:?}, 0.1, 1.2)))
r = rtde_receive.RTDEReceiveInterface("{host}", 500.0, ["runtime_state", "safety_status_bits", "actual_TCP_pose"])
time.sleep(0.1)
print("runtime", r.getRuntimeState(), r.isProtectiveStopped())
z0 = r.getActualTCPPose()[2]; time.sleep(0.3); z1 = r.getActualTCPPose()[2]
print("still", abs(z1 - z0))
r.disconnect()
c.disconnect()
"#
    );
    let python = tokio::task::spawn_blocking(move || run_python(&script));
    // Stop the arm once it is on its way.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    loop {
        {
            let mut s = sim.state.lock().unwrap();
            if s.motion.is_some() && (s.actual_tcp_pose[2] - start[2]).abs() > 0.01 {
                s.protective_stop();
                break;
            }
        }
        assert!(std::time::Instant::now() < deadline, "the move never started");
        tokio::time::sleep(std::time::Duration::from_millis(2)).await;
    }
    let out = python.await.unwrap();
    assert!(out.lines().any(|l| l.trim() == "moveL 0"), "moveL did not return false:\n{out}");
    // A controller pauses the program on a protective stop (runtime state 4,
    // PAUSED), and the arm stands.
    assert!(
        out.lines().any(|l| l.trim() == "runtime 4 True"),
        "not PAUSED through ur-rtde's receive interface:\n{out}"
    );
    let still = out.lines().find_map(|l| l.strip_prefix("still ")).unwrap_or_else(|| panic!("{out}"));
    assert_eq!(still.trim().parse::<f64>().unwrap(), 0.0, "{out}");
    let z = sim.state.lock().unwrap().actual_tcp_pose[2];
    assert!((z - target[2]).abs() > 0.05, "the arm went on after the stop (z {z})");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_ur_rtde_control_client_is_refused() {
    let host = "127.0.0.46";
    let _sim = running_sim(host).await;
    let script = format!(
        r#"
import rtde_control
first = rtde_control.RTDEControlInterface("{host}")
try:
    second = rtde_control.RTDEControlInterface("{host}")
    print("second connected")
except RuntimeError as e:
    print("refused:", str(e).splitlines()[0])
first.disconnect()
"#
    );
    let out = tokio::task::spawn_blocking(move || run_python(&script)).await.unwrap();
    assert!(out.contains("refused:") && out.contains("already in use"), "{out}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_asynchronous_ur_rtde_move_l_runs_on_and_stops_on_stop_l() {
    let host = "127.0.0.49";
    let sim = running_sim(host).await;
    let start = sim.state.lock().unwrap().actual_tcp_pose;
    let target = [start[0], start[1], start[2] - 0.15, start[3], start[4], start[5]];
    let script = format!(
        r#"
import time, rtde_control, rtde_receive
c = rtde_control.RTDEControlInterface("{host}")
r = rtde_receive.RTDEReceiveInterface("{host}", 500.0, ["actual_TCP_pose"])
t0 = time.time()
print("moveL", int(c.moveL({target:?}, 0.05, 0.5, True)), time.time() - t0)
time.sleep(0.5)
print("running", c.getAsyncOperationProgress())
z0 = r.getActualTCPPose()[2]
c.stopL(2.0)
time.sleep(0.3)
print("stopped", c.getAsyncOperationProgress(), abs(r.getActualTCPPose()[2] - z0))
r.disconnect()
c.stopScript()
c.disconnect()
"#
    );
    let out = tokio::task::spawn_blocking(move || run_python(&script)).await.unwrap();
    let values = |key: &str| {
        let l = out.lines().find(|l| l.starts_with(key)).unwrap_or_else(|| panic!("no {key} in {out}"));
        numbers(&l[key.len()..])
    };
    let moved = values("moveL");
    assert_eq!(moved[0], 1.0, "{out}");
    assert!(moved[1] < 0.3, "an asynchronous moveL returns at once: {out}");
    assert!(values("running")[0] >= 0.0, "ur-rtde sees the move running: {out}");
    let stopped = values("stopped");
    assert!(stopped[0] < 0.0, "ur-rtde sees it over: {out}");
    // 0.05 m/s braked at 2 m/s²: under a millimetre after the stop.
    assert!(stopped[1] < 0.002, "{out}");
    let z = sim.state.lock().unwrap().actual_tcp_pose[2];
    assert!((z - target[2]).abs() > 0.1, "the arm went on to the target (z {z})");
}
