//! The real `motion-orchestrator` binary as an integrator meets it, with the real
//! grpcurl 1.8.6 and reflection only: a run its previous process left RUNNING is
//! INTERRUPTED at start (never resumed), the robot state says when there is no
//! controller, a missing teach store is UNAVAILABLE naming it, SIGTERM drains.

use pr3_store::{Database, NewRun, RunStore};
use pr3_testkit::process::{grpcurl, ServiceProcess};
use std::path::Path;
use std::process::Command;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_interrupts_the_run_it_left_and_grpcurl_sees_why() {
    let state = tempfile::tempdir().unwrap();
    let url = format!("sqlite:{}", state.path().join("registry.db").display());
    let db = Database::connect(&url).await.unwrap();
    let running = |cell: &str| NewRun {
        cell: cell.into(),
        recipe: "duck".into(),
        revision: 2,
        model_id: String::new(),
        record_json: "{}".into(),
    };
    let left = db.start_run(running("cell-7")).await.unwrap();
    let other_cell = db.start_run(running("cell-8")).await.unwrap();
    db.close().await;

    let binary = Path::new(env!("CARGO_BIN_EXE_motion-orchestrator"));
    // Nothing listens at the robot's or the teach store's address.
    let args =
        ["--cell", "cell-7", "--robot", "127.0.0.97", "--teach-store", "http://127.0.0.97:9", "--call-timeout", "2s"];
    let mut service = ServiceProcess::start(binary, "motion-orchestrator", &args, state.path());
    let addr = service.addr.clone();
    let call = |method: &str, body: &str| {
        grpcurl(&["-plaintext", "-d", body, &addr, &format!("pr3.v1.MotionOrchestrator/{method}")], None)
    };

    let (ok, out, err) = grpcurl(&["-plaintext", &addr, "list"], None);
    assert!(ok && out.lines().any(|l| l == "pr3.v1.MotionOrchestrator"), "{out}{err}");
    let (ok, out, _) = grpcurl(&["-plaintext", &addr, "describe", "pr3.v1.MotionOrchestrator"], None);
    assert!(
        ok && out
            .contains("rpc RunInspection ( .pr3.v1.RunInspectionRequest ) returns ( stream .pr3.v1.InspectionEvent )"),
        "{out}"
    );

    let (ok, out, err) = call("GetRun", &format!(r#"{{"runId": "{}"}}"#, left.id));
    assert!(ok, "{err}");
    let run: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(run["run"]["state"], "RUN_STATE_INTERRUPTED", "{out}");
    assert!(run["run"]["error"].as_str().unwrap().contains("not resumed"), "{out}");
    let (_, out, _) = call("GetRun", &format!(r#"{{"runId": "{}"}}"#, other_cell.id));
    assert!(out.contains("RUN_STATE_RUNNING"), "another cell's run is not this orchestrator's to end: {out}");

    let (ok, out, err) = call("GetRobotState", "{}");
    assert!(ok, "{err}");
    assert!(!out.contains("\"connected\": true"), "{out}");

    let (ok, _, err) = call("RunInspection", r#"{"recipe": "duck"}"#);
    assert!(!ok && err.contains("Code: Unavailable") && err.contains("teach store"), "{err}");
    let (ok, _, err) = call("RunInspection", "{}");
    assert!(!ok && err.contains("Code: InvalidArgument") && err.contains("recipe: is empty"), "{err}");

    let pid = service.child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    assert!(service.child.wait().unwrap().success(), "exit 0 after SIGTERM");
}
