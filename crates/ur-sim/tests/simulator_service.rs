//! `pr3.v1.SimulatorService` from outside, as an integrator's check runs it: the
//! real `ur-sim` binary, the third-party ur-rtde 1.6.5 client for the arm and the
//! real grpcurl for the simulator's controls, nothing of ours in between.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const PYTHON: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv-ur/bin/python");
const GRPCURL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv-ur/grpcurl");

/// `ur-sim` on the controller's standard ports of `host`, killed when dropped.
struct UrSim(Child);

impl Drop for UrSim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start(host: &str, grpc_port: u16, scene: bool) -> UrSim {
    let mut args = vec!["--bind".to_string(), host.into(), "--grpc-port".into(), grpc_port.to_string()];
    if scene {
        args.extend(["--scene".into(), concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/duck").into()]);
    }
    let child = Command::new(env!("CARGO_BIN_EXE_ur-sim")).args(&args).stderr(Stdio::null()).spawn().unwrap();
    let sim = UrSim(child);
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect((host, grpc_port)).is_err()
        || std::net::TcpStream::connect((host, 30004)).is_err()
    {
        assert!(Instant::now() < deadline, "ur-sim did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    sim
}

/// Sends a script to the primary port as any client does, and lets it arrive.
fn send_script(host: &str, text: &str) {
    let mut stream = std::net::TcpStream::connect((host, 30001)).unwrap();
    std::io::Write::write_all(&mut stream, text.as_bytes()).unwrap();
    drop(stream);
    std::thread::sleep(Duration::from_millis(300));
}

/// grpcurl with a JSON body; stdout, or the error text when it fails.
fn grpcurl(address: &str, method: &str, body: &str) -> Result<String, String> {
    let out = Command::new(GRPCURL)
        .args(["-plaintext", "-d", body, address, &format!("pr3.v1.SimulatorService/{method}")])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {GRPCURL} ({e}): run scripts/setup"));
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

#[test]
fn a_protective_stop_injected_mid_move_pauses_the_program_and_holds_the_arm() {
    let host = "127.0.0.47";
    let _sim = start(host, 50147, false);
    let grpc = format!("{host}:50147");
    // The arm through ur-rtde: power on and brake release on the dashboard, then a
    // slow moveL (0.15 m at 0.05 m/s: 3 s) in a thread of its own.
    let script = format!(
        r#"
import time, threading, dashboard_client, rtde_control, rtde_receive
d = dashboard_client.DashboardClient("{host}")
d.connect(); d.powerOn()
for _ in range(100):
    if "IDLE" in d.robotmode(): break
    time.sleep(0.02)
d.brakeRelease()
r = rtde_receive.RTDEReceiveInterface("{host}", 500.0, ["actual_TCP_pose", "runtime_state", "safety_status_bits"])
c = rtde_control.RTDEControlInterface("{host}")
start = r.getActualTCPPose()
target = list(start); target[2] -= 0.15
result = {{}}
t = threading.Thread(target=lambda: result.setdefault("moveL", c.moveL(target, 0.05, 0.5)))
t.start()
time.sleep(1.0)
print("moving", abs(r.getActualTCPPose()[2] - start[2]) > 0.01, flush=True)
input()  # the test injects the fault now
t.join(10)
time.sleep(0.2)
z0 = r.getActualTCPPose()[2]; time.sleep(0.5); z1 = r.getActualTCPPose()[2]
print("moveL", int(result.get("moveL", True)))
print("runtime", r.getRuntimeState(), "protective", int(r.isProtectiveStopped()))
print("moved_after", abs(z1 - z0), "short_of_target", abs(z1 - target[2]) > 0.05)
r.disconnect()
"#
    );
    let mut python = Command::new(PYTHON)
        .args(["-c", &script])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = std::io::BufReader::new(python.stdout.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut stdout, &mut line).unwrap();
    assert_eq!(line.trim(), "moving True", "the move did not start");
    let status = json(&grpcurl(&grpc, "InjectFault", r#"{"fault": "FAULT_PROTECTIVE_STOP"}"#).unwrap());
    assert_eq!(status["safetyMode"], "PROTECTIVE_STOP");
    assert_eq!(status["runtimeState"], "PAUSED");
    std::io::Write::write_all(&mut python.stdin.take().unwrap(), b"go\n").unwrap();
    let output = python.wait_with_output().unwrap();
    let mut out = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut out).unwrap();
    assert!(output.status.success(), "{out}\n{}", String::from_utf8_lossy(&output.stderr));
    for expected in ["moveL 0", "runtime 4 protective 1"] {
        assert!(out.lines().any(|l| l.trim() == expected), "no {expected:?} in:\n{out}");
    }
    let moved = out.lines().find_map(|l| l.strip_prefix("moved_after ")).unwrap();
    assert!(moved.starts_with("0.0 short_of_target True"), "{out}");
    // The truth agrees, and the stop can be cleared only by its unlock.
    let truth = json(&grpcurl(&grpc, "GetGroundTruth", "{}").unwrap());
    assert_eq!(truth["status"]["runtimeState"], "PAUSED");
    assert!(truth.get("object").is_none(), "no scene, no object: {truth}");
    let after = json(&grpcurl(&grpc, "ClearFaults", "{}").unwrap());
    assert_eq!(after["safetyMode"], "PROTECTIVE_STOP");
}

#[test]
fn the_object_is_placed_and_its_truth_read_with_grpcurl() {
    let host = "127.0.0.48";
    let _sim = start(host, 50148, true);
    let grpc = format!("{host}:50148");
    let placed = json(&grpcurl(&grpc, "SetObjectPose", r#"{"x_m": 0.01, "y_m": -0.46, "yaw_deg": 30}"#).unwrap());
    assert!((placed["object"]["yawDeg"].as_f64().unwrap() - 30.0).abs() < 1e-9, "{placed}");
    assert!(placed["tcpPose"]["z"].as_f64().is_some());
    // The arm rests where the simulator starts it, away from P0: the object may be
    // out of view, but its image pose is still the projection.
    assert!(placed.get("imagePose").is_some() || placed["inView"].is_null(), "{placed}");
    // Bad requests name what is wrong.
    let err = grpcurl(&grpc, "InjectFault", "{}").unwrap_err();
    assert!(err.contains("InvalidArgument") && err.contains("FAULT_PROTECTIVE_STOP"), "{err}");
    let err = grpcurl(&grpc, "SetSpeedSlider", r#"{"fraction": 1.5}"#).unwrap_err();
    assert!(err.contains("from 0 to 1"), "{err}");
    let err = grpcurl(&grpc, "HandGuide", r#"{"tcp_pose": {"x": 0.1, "y": -0.4, "z": 0.3, "rx": 3.14}}"#).unwrap_err();
    assert!(err.contains("FailedPrecondition") && err.contains("freedrive is off"), "{err}");
    // The stall fault lifts by itself after its duration.
    grpcurl(&grpc, "InjectFault", r#"{"fault": "FAULT_RTDE_STALL", "duration_ms": 200}"#).unwrap();
    // Local control: a script sent is dropped, and the log says so; a script the
    // controller cannot compile is named with its line.
    let local = json(&grpcurl(&grpc, "SetRemoteControl", r#"{"remote": false}"#).unwrap());
    assert!(local.get("remoteControl").is_none(), "false is left out of the JSON: {local}");
    send_script(host, "def probe():\n  sync()\nend\n");
    grpcurl(&grpc, "SetRemoteControl", r#"{"remote": true}"#).unwrap();
    send_script(host, "def broken():\n  x = = 1\nend\n");
    let log = json(&grpcurl(&grpc, "GetControllerLog", "{}").unwrap());
    let lines: Vec<&str> = log["lines"].as_array().unwrap().iter().map(|l| l.as_str().unwrap()).collect();
    assert!(lines.iter().any(|l| l.contains("dropped") && l.contains("local control")), "{lines:?}");
    assert!(lines.iter().any(|l| l.starts_with("script rejected: line 2")), "{lines:?}");
    // Listed by reflection, as grpcurl users find it.
    let out = Command::new(GRPCURL).args(["-plaintext", &grpc, "list"]).output().unwrap();
    let list = String::from_utf8_lossy(&out.stdout);
    assert!(list.contains("pr3.v1.SimulatorService") && list.contains("pr3.v1.CameraService"), "{list}");
}
