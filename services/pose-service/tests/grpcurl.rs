//! The integrator's path: the real `pose-service` binary driven by the real grpcurl
//! 1.8.6 (scripts/setup links it as .venv-ur/grpcurl), with no .proto files:
//! everything is found by server reflection. Its poses equal what the real `pr3
//! predict` prints for the same model and image; SIGTERM drains and exits 0.

mod common;

use base64::Engine;
use pr3_testkit::process::{grpcurl, ServiceProcess};
use std::path::{Path, PathBuf};
use std::process::Command;

fn start(model: &Path) -> ServiceProcess {
    let binary = Path::new(env!("CARGO_BIN_EXE_pose-service"));
    ServiceProcess::start(
        binary,
        "pose-service",
        &["--model", &format!("toy={}", model.display())],
        &model.with_file_name("state"),
    )
}

fn pr3_binary() -> PathBuf {
    pr3_testkit::process::pr3_binary(Path::new(env!("CARGO_BIN_EXE_pose-service")))
}

#[test]
fn grpcurl_lists_describes_checks_health_and_estimates_as_pr3_predict_does() {
    let toy = common::toy(2);
    let mut service = start(&toy.model);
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
