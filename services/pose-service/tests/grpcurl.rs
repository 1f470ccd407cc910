//! The integrator's path: the real `pose-service` binary driven by the real grpcurl
//! 1.8.6 (scripts/setup links it as .venv-ur/grpcurl), with no .proto files:
//! everything is found by server reflection. Its poses equal what the real `pr3
//! predict` prints for the same model and image; SIGTERM drains and exits 0.

mod common;

use base64::Engine;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

const GRPCURL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv-ur/grpcurl");

struct Service {
    child: Child,
    addr: String,
}

impl Service {
    fn start(model: &Path) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pose-service"))
            .args(["--listen", "127.0.0.1:0", "--model", &format!("toy={}", model.display())])
            .env("PR3_LOG", "warn")
            .env("PR3_STATE_DIR", model.with_file_name("state"))
            .stdout(Stdio::piped())
            .spawn()
            .expect("pose-service starts");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let addr =
            line.trim().strip_prefix("pose-service listening on ").unwrap_or_else(|| panic!("{line:?}")).to_owned();
        Self { child, addr }
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        let _ = self.child.kill();
    }
}

/// Runs grpcurl with `args` (and `stdin`), returning (success, stdout, stderr).
fn grpcurl(args: &[&str], stdin: Option<&str>) -> (bool, String, String) {
    let mut child = Command::new(GRPCURL)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {GRPCURL} ({e}): run scripts/setup, which installs grpcurl"));
    if let Some(text) = stdin {
        child.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
    }
    drop(child.stdin.take());
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn pr3_binary() -> PathBuf {
    let pr3 = Path::new(env!("CARGO_BIN_EXE_pose-service")).with_file_name("pr3");
    assert!(
        pr3.is_file(),
        "{} is missing: `cargo test --workspace` builds it (or `cargo build -p pr3-cli`)",
        pr3.display()
    );
    pr3
}

#[test]
fn grpcurl_lists_describes_checks_health_and_estimates_as_pr3_predict_does() {
    let toy = common::toy(2);
    let mut service = Service::start(&toy.model);
    let addr = service.addr.clone();

    // Health: NOT_SERVING while the model loads, then SERVING (bounded wait).
    let mut serving = false;
    for _ in 0..300 {
        let (ok, out, err) = grpcurl(&["-plaintext", &addr, "grpc.health.v1.Health/Check"], None);
        assert!(ok, "{err}");
        if out.contains("\"SERVING\"") {
            serving = true;
            break;
        }
        assert!(out.contains("NOT_SERVING"), "{out}");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert!(serving, "SERVING within 30 s");

    let (ok, out, err) = grpcurl(&["-plaintext", &addr, "list"], None);
    assert!(ok, "{err}");
    for service in [
        "pr3.v1.PoseService",
        "pr3.v1.ModelRegistry",
        "grpc.health.v1.Health",
        "grpc.reflection.v1alpha.ServerReflection",
    ] {
        assert!(out.lines().any(|l| l == service), "{service} in {out}");
    }
    assert!(!out.contains("CameraService"), "only the services it serves are listed: {out}");
    let (ok, out, err) = grpcurl(&["-plaintext", &addr, "describe", "pr3.v1.PoseService"], None);
    assert!(ok, "{err}");
    assert!(
        out.contains("rpc EstimatePose ( .pr3.v1.EstimatePoseRequest ) returns ( .pr3.v1.EstimatePoseResponse )"),
        "{out}"
    );
    let (ok, out, _) = grpcurl(&["-plaintext", &addr, "describe", "pr3.v1.EstimatePoseResponse"], None);
    assert!(ok && out.contains(".pr3.v1.ImagePose pose = 1;"), "{out}");

    let images = toy.test_images();
    let predicted = Command::new(pr3_binary())
        .args(["predict", "--model", toy.model.to_str().unwrap(), "--images"])
        .args(&images)
        .output()
        .unwrap();
    assert!(predicted.status.success(), "{}", String::from_utf8_lossy(&predicted.stderr));
    let csv = String::from_utf8(predicted.stdout).unwrap();
    let predict_stderr = String::from_utf8_lossy(&predicted.stderr).into_owned();
    for (path, row) in images.iter().zip(csv.lines().skip(1)) {
        let data = base64::engine::general_purpose::STANDARD.encode(std::fs::read(path).unwrap());
        let body = serde_json::json!({ "model": "toy", "image": { "data": data } }).to_string();
        let (ok, out, err) = grpcurl(&["-plaintext", "-d", "@", &addr, "pr3.v1.PoseService/EstimatePose"], Some(&body));
        assert!(ok, "{err}");
        let answer: serde_json::Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"));
        let number = |key: &str| answer["pose"][key].as_f64().unwrap_or(0.0); // proto3 JSON omits zeros
        let ours = format!(
            "{},{:.4},{:.4},{:.4}",
            path.file_name().unwrap().to_str().unwrap(),
            number("u"),
            number("v"),
            number("thetaDeg")
        );
        assert_eq!(ours, row, "the service and `pr3 predict` on {}", path.display());
        // The outcome agrees with predict's doubt: it names a doubtful image on stderr.
        let doubtful = predict_stderr.lines().any(|l| l.starts_with(path.to_str().unwrap()));
        let outcome = answer["outcome"].as_str().unwrap();
        assert_eq!(outcome == "OUTCOME_FOUND", !doubtful, "{outcome} vs predict's stderr {predict_stderr}");
        assert_eq!(answer["model"]["name"], "toy");
    }

    // A bad request: grpcurl exits non-zero and shows the code and the field.
    let body = serde_json::json!({ "model": "nope", "image": { "data": "aGVsbG8=" } }).to_string();
    let (ok, _, err) = grpcurl(&["-plaintext", "-d", "@", &addr, "pr3.v1.PoseService/EstimatePose"], Some(&body));
    assert!(!ok && err.contains("Code: NotFound") && err.contains("\"nope\""), "{err}");

    // SIGTERM: health goes NOT_SERVING, calls drain, the process exits 0.
    let pid = service.child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let status = service.child.wait().unwrap();
    assert!(status.success(), "exit after SIGTERM: {status}");
}
