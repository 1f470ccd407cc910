//! The whole cell, end to end: the UR simulator and the four services as
//! processes on loopback ports, a model trained through the training service
//! from the cell's own captures, a calibration, three viewpoints taught by
//! hand-guiding, ten inspections at random placements within the window (every
//! viewpoint within 2 mm and 1° of the taught pose relative to the object, its
//! image matching the teach-time image on the object's region), then what must
//! not move the arm (a placement outside the window, no object, a placement
//! that puts an adapted viewpoint out of the arm's reach), a
//! teach-store crash mid-run, a protective stop mid-run, and one recipe taught
//! and inspected with the real grpcurl alone. One cell for all of it: training
//! is the expensive part.
//!
//! The processes are the workspace's binaries in cargo's target folder, which
//! `cargo test --workspace` builds; alone, build them first (`cargo build
//! --workspace --bins`). Their logs stay in target/tmp/pr3-e2e-cell/logs.

use pr3_cell::report::{MAX_ANGLE_DEG, MAX_POSITION_MM, MIN_NCC};
use pr3_cell::scenario::{describe, taught_viewpoints, within_window};
use pr3_cell::{Cell, ScenarioOptions, StackOptions};
use pr3_proto::v1 as pb;
use pr3_testkit::process::grpcurl;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use ur_kinematics::TcpPose;
use ur_sim::scene::SceneGeometry;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The workspace's binaries: beside this test's folder (target/debug/deps/..).
fn bin_dir() -> PathBuf {
    std::env::current_exe().unwrap().parent().unwrap().parent().unwrap().to_owned()
}

fn state_name(run: &pb::Run) -> &'static str {
    pb::RunState::try_from(run.state).map_or("?", |s| s.as_str_name())
}

/// Where the arm is now, from the simulator.
async fn arm(cell: &Cell) -> TcpPose {
    pr3_cell::cell::tcp(&cell.truth().await.unwrap().tcp_pose.unwrap())
}

/// Asserts that the arm is at P0 and stays there.
async fn assert_still_at_p0(cell: &Cell, why: &str) {
    let p0 = SceneGeometry::default().nominal_tcp;
    let (d, _) = arm(cell).await.error_to(&p0);
    assert!(d < 1e-3, "{why}: the arm is {d} m from P0");
}

/// Runs an inspection, calling `on` with each event as it arrives (awaited, so it
/// can act on the cell mid-run); returns the final record.
async fn inspect_with<F, Fut>(cell: &Cell, recipe: &str, mut on: F) -> pb::Run
where
    F: FnMut(pb::InspectionEvent) -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    let request = pb::RunInspectionRequest { recipe: recipe.into(), revision: 0 };
    let mut stream = cell.orchestrator.clone().run_inspection(request).await.unwrap().into_inner();
    let mut ended = None;
    while let Some(event) = stream.message().await.unwrap() {
        eprintln!("    {}", describe(&event));
        if let Some(pb::inspection_event::Event::Ended(run)) = &event.event {
            ended = Some(run.clone());
        }
        on(event).await;
    }
    ended.expect("the stream ends with the run's record")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_taught_cell_revisits_every_viewpoint_relative_to_the_moved_object() {
    // In cargo's folder for test files, kept after the test (its logs tell what
    // happened), replaced by the next run.
    let state = Path::new(env!("CARGO_TARGET_TMPDIR")).join("pr3-e2e-cell");
    if state.exists() {
        std::fs::remove_dir_all(&state).unwrap();
    }
    let sample = repo().join("data/duck");
    let options = StackOptions {
        bin_dir: bin_dir(),
        state_dir: state.clone(),
        scene: sample.clone(),
        robot_host: "127.0.0.61".into(),
        orchestrator_args: vec![
            "--default-speed".into(),
            "0.8".into(),
            "--max-speed".into(),
            "1.0".into(),
            "--acceleration".into(),
            "4".into(),
        ],
    };
    let started = Instant::now();
    let progress: pr3_cell::Progress =
        Arc::new(move |text: &str| eprintln!("[{:>6.1} s] {text}", started.elapsed().as_secs_f64()));
    let mut cell = Cell::start(&options, progress).await.unwrap();

    // --- The story: train, calibrate, teach, ten inspections.
    let window = pb::PlatformWindow { max_offset_m: 0.05, max_angle_deg: 60.0 };
    let scenario = ScenarioOptions {
        sample: sample.clone(),
        recipe: "duck".into(),
        model_name: "duck-cell".into(),
        // Shorter than the quick preset: the network only has to bring the template
        // alignment within reach, which does the precision; the cell aligns, so
        // the heading stage would not be used.
        training: pb::TrainingOptions {
            preset: "quick".into(),
            seed: 1,
            epochs: 2,
            samples_per_epoch: 1000,
            no_heading: true,
            ..Default::default()
        },
        unlabeled: 40,
        placements: 10,
        seed: 7,
        window,
    };
    let story = cell.run_story(&scenario).await.unwrap();
    let calibration = story.calibration.calibration.clone().unwrap();
    assert!(calibration.rms_residual_px < 1.0, "calibration residual {} px RMS", calibration.rms_residual_px);
    assert_eq!(story.inspections.len(), 10);
    for (i, inspection) in story.inspections.iter().enumerate() {
        let run = &inspection.run;
        assert_eq!(run.state, pb::RunState::Succeeded as i32, "run {i}: {} {}", state_name(run), run.error);
        assert_eq!(inspection.scores.len(), 3, "run {i} visits every viewpoint");
        for s in &inspection.scores {
            assert!(
                s.position_mm <= MAX_POSITION_MM && s.angle_deg <= MAX_ANGLE_DEG,
                "run {i} at {:?}, viewpoint {}: {:.3} mm, {:.3}° from the taught relative pose",
                inspection.placement,
                s.name,
                s.position_mm,
                s.angle_deg
            );
            assert!(s.ncc >= MIN_NCC, "run {i}, viewpoint {}: NCC {:.3} with the teach-time image", s.name, s.ncc);
        }
    }
    let taught = story.taught.clone();

    // --- One inspection is one trace: the orchestrator's record names it, and the
    // pose service and the teach store served their calls of the run in it.
    let trace_id = &story.inspections[0].run.trace_id;
    assert!(trace_id.len() == 32 && trace_id.chars().all(|c| c.is_ascii_hexdigit()), "trace id {trace_id:?}");
    for service in [&cell.stack.pose, &cell.stack.teach_store] {
        let log = std::fs::read_to_string(service.log()).unwrap();
        assert!(log.contains(&format!("trace_id={trace_id}")), "{} never saw trace {trace_id}", service.name);
    }
    let traces: std::collections::HashSet<_> = story.inspections.iter().map(|i| i.run.trace_id.clone()).collect();
    assert_eq!(traces.len(), story.inspections.len(), "every run has a trace of its own");

    // --- Outside the window, and no object: refused at P0, nothing else moves.
    let outside = pb::ObjectPlacement { x_m: taught.object.x_m + 0.065, ..taught.object };
    cell.place(&outside).await.unwrap();
    let run = inspect_with(&cell, "duck", |_| async {}).await;
    assert_eq!(run.state, pb::RunState::Refused as i32, "{} {}", state_name(&run), run.error);
    assert!(run.error.contains("from its taught position") && run.visits.is_empty(), "{}", run.error);
    assert_still_at_p0(&cell, "outside the window").await;
    let absent = pb::ObjectPlacement { x_m: taught.object.x_m + 1.5, ..taught.object };
    cell.place(&absent).await.unwrap();
    let run = inspect_with(&cell, "duck", |_| async {}).await;
    assert_eq!(run.state, pb::RunState::Refused as i32, "{} {}", state_name(&run), run.error);
    assert!(run.visits.is_empty(), "{run:?}");
    assert_still_at_p0(&cell, "no object").await;

    // --- A second recipe whose one viewpoint is near the edge of the arm's reach
    // (taught with the object where it was): the object placed 7 cm further from
    // the base, inside that recipe's window, puts the adapted viewpoint out of
    // reach. The dry run and the run both refuse, naming it; nothing moves.
    let first = cell.teach.clone().get_recipe(pb::GetRecipeRequest { name: "duck".into(), revision: 0 }).await.unwrap();
    let first = first.into_inner().revision.unwrap().recipe.unwrap();
    let reach = pb::Recipe {
        window: Some(pb::PlatformWindow { max_offset_m: 0.10, max_angle_deg: 60.0 }),
        viewpoints: Vec::new(),
        reference: None,
        ..first
    };
    let create = pb::CreateRecipeRequest { name: "duck-reach".into(), recipe: Some(reach), change: String::new() };
    cell.teach.clone().create_recipe(create).await.unwrap();
    cell.place(&taught.object).await.unwrap();
    let edge = TcpPose([0.0, -0.86, -0.10, std::f64::consts::PI, 0.0, 0.0]);
    cell.teach("duck-reach", &[("reach-edge".into(), edge)]).await.unwrap();
    let further = pb::ObjectPlacement { y_m: taught.object.y_m - 0.07, ..taught.object };
    cell.place(&further).await.unwrap();
    // The dry run measures where the arm is: at P0.
    cell.capture_at_p0("duck-reach").await.unwrap();
    let dry = pb::DryRunInspectionRequest { recipe: "duck-reach".into(), revision: 0, assumed_pose: None };
    let dry = cell.orchestrator.clone().dry_run_inspection(dry).await.unwrap().into_inner();
    assert!(!dry.would_move && dry.refusal.contains("viewpoint \"reach-edge\""), "{dry:?}");
    let run = inspect_with(&cell, "duck-reach", |_| async {}).await;
    assert_eq!(run.state, pb::RunState::Refused as i32, "{} {}", state_name(&run), run.error);
    assert!(run.error.contains("viewpoint \"reach-edge\"") && run.visits.is_empty(), "{}", run.error);
    assert_still_at_p0(&cell, "an unreachable viewpoint").await;
    eprintln!("refused: {}", run.error);

    // --- The teach store crashes and comes back while a run is under way: the run
    // ends as it would have, and the recipe's history and images are all there.
    let history = |cell: &Cell| {
        let mut teach = cell.teach.clone();
        async move {
            let request = pb::ListRecipeRevisionsRequest { name: "duck".into() };
            teach.list_recipe_revisions(request).await.unwrap().into_inner().revisions
        }
    };
    let before = history(&cell).await;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(11);
    let placement = within_window(&taught.object, &window, 0.8, &mut rng);
    cell.place(&placement).await.unwrap();
    let mut restarted = false;
    let request = pb::RunInspectionRequest { recipe: "duck".into(), revision: 0 };
    let mut stream = cell.orchestrator.clone().run_inspection(request).await.unwrap().into_inner();
    let mut run = None;
    while let Some(event) = stream.message().await.unwrap() {
        eprintln!("    {}", describe(&event));
        match event.event {
            Some(pb::inspection_event::Event::Measured(_)) if !restarted => {
                cell.stack.teach_store.restart().unwrap();
                restarted = true;
            }
            Some(pb::inspection_event::Event::Ended(r)) => run = Some(r),
            _ => {}
        }
    }
    let run = run.unwrap();
    assert!(restarted);
    assert_eq!(run.state, pb::RunState::Succeeded as i32, "{} {}", state_name(&run), run.error);
    let after = pr3_cell::stack::until("the teach store is back", Duration::from_secs(30), || async {
        let mut teach = cell.teach.clone();
        let request = pb::ListRecipeRevisionsRequest { name: "duck".into() };
        Ok(teach.list_recipe_revisions(request).await?.into_inner().revisions)
    })
    .await
    .unwrap();
    assert_eq!(after, before, "every revision survives the crash");
    for v in &taught.viewpoints {
        assert!(!cell.teach_image(&v.image_sha256).await.unwrap().is_empty());
    }

    // --- A protective stop while the arm travels to a viewpoint: FAILED, the arm
    // stopped, nothing moves until the stop is unlocked and ClearFault is called.
    let placement = within_window(&taught.object, &window, 0.8, &mut rng);
    cell.place(&placement).await.unwrap();
    let sim = cell.sim.clone();
    let run = inspect_with(&cell, "duck", |event| {
        let mut sim = sim.clone();
        async move {
            if let Some(pb::inspection_event::Event::Planned(_)) = event.event {
                // The arm leaves P0 for the first viewpoint right after the plan.
                tokio::time::sleep(Duration::from_millis(150)).await;
                let fault = pb::InjectFaultRequest { fault: pb::Fault::ProtectiveStop as i32, duration_ms: 0 };
                sim.inject_fault(fault).await.unwrap();
            }
        }
    })
    .await;
    assert_eq!(run.state, pb::RunState::Failed as i32, "{} {}", state_name(&run), run.error);
    assert!(run.error.contains("protective stop"), "{}", run.error);
    tokio::time::sleep(Duration::from_millis(100)).await;
    let stopped = arm(&cell).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(arm(&cell).await.error_to(&stopped).0 < 1e-9, "the arm stays where the stop left it");
    let refused =
        cell.orchestrator.clone().run_inspection(pb::RunInspectionRequest { recipe: "duck".into(), revision: 0 }).await;
    assert_eq!(refused.unwrap_err().code(), tonic::Code::FailedPrecondition);
    tokio::time::sleep(Duration::from_secs(5)).await;
    let dashboard = format!("{}:29999", options.robot_host);
    let mut dashboard = ur_dashboard::DashboardClient::connect(&dashboard, Duration::from_secs(2)).await.unwrap();
    dashboard.unlock_protective_stop().await.unwrap();
    cell.orchestrator.clone().clear_fault(pb::ClearFaultRequest {}).await.unwrap();
    let run = inspect_with(&cell, "duck", |_| async {}).await;
    assert_eq!(run.state, pb::RunState::Succeeded as i32, "after ClearFault: {} {}", state_name(&run), run.error);

    // --- An integrator with grpcurl and reflection only: a second recipe with the
    // trained model, calibrated, taught by hand-guiding, inspected.
    integrator_with_grpcurl(&cell, &taught).await;
    cell.stack.check_alive().unwrap();
}

fn call(addr: &str, method: &str, body: &str) -> serde_json::Value {
    let (ok, out, err) = grpcurl(&["-plaintext", "-max-msg-sz", "67108864", "-d", body, addr, method], None);
    assert!(ok, "{method} {body}: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{method}: {e}: {out}"))
}

async fn integrator_with_grpcurl(cell: &Cell, taught: &pr3_cell::cell::Taught) {
    let orchestrator = cell.stack.orchestrator.addr.clone();
    let teach = cell.stack.teach_store.addr.clone();
    let sim = cell.stack.sim.addr.clone();
    let (ok, out, err) = grpcurl(&["-plaintext", &orchestrator, "list"], None);
    assert!(ok && out.contains("pr3.v1.MotionOrchestrator"), "{out}{err}");

    // P0 as the first recipe has it (an integrator reads it with GetRecipe).
    let first = call(&teach, "pr3.v1.TeachStore/GetRecipe", r#"{"name": "duck"}"#);
    let measurement = &first["revision"]["recipe"]["measurement"];
    let recipe = serde_json::json!({
        "name": "duck-grpcurl",
        "recipe": {
            "object": "duck", "model": "duck-cell", "minScore": 0.5,
            "window": {"maxOffsetM": 0.05, "maxAngleDeg": 60},
            "measurement": measurement,
        }
    });
    call(&teach, "pr3.v1.TeachStore/CreateRecipe", &recipe.to_string());
    let home = serde_json::json!({"xM": taught.object.x_m, "yM": taught.object.y_m, "yawDeg": taught.object.yaw_deg});
    call(&sim, "pr3.v1.SimulatorService/SetObjectPose", &home.to_string());
    let calibrated = call(&orchestrator, "pr3.v1.MotionOrchestrator/Calibrate", r#"{"recipe": "duck-grpcurl"}"#);
    assert!(calibrated["calibration"]["rmsResidualPx"].as_f64().unwrap_or(0.0) < 1.0, "{calibrated}");
    let begun = call(&orchestrator, "pr3.v1.MotionOrchestrator/BeginTeach", r#"{"recipe": "duck-grpcurl"}"#);
    let session = begun["sessionId"].as_str().unwrap().to_owned();
    let p0 = SceneGeometry::default().nominal_tcp;
    for (name, pose) in taught_viewpoints(&p0).into_iter().take(2) {
        let body =
            serde_json::json!({"sessionId": session, "name": name, "hold": "0.3s", "timeout": "30s"}).to_string();
        let addr = orchestrator.clone();
        let recording = std::thread::spawn(move || call(&addr, "pr3.v1.MotionOrchestrator/RecordViewpoint", &body));
        let deadline = Instant::now() + Duration::from_secs(20);
        while !call(&sim, "pr3.v1.SimulatorService/GetGroundTruth", "{}")["status"]["freedrive"]
            .as_bool()
            .unwrap_or(false)
        {
            assert!(Instant::now() < deadline, "freedrive never came on");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let [x, y, z, rx, ry, rz] = pose.0;
        let push = serde_json::json!({"tcpPose": {"x": x, "y": y, "z": z, "rx": rx, "ry": ry, "rz": rz}}).to_string();
        call(&sim, "pr3.v1.SimulatorService/HandGuide", &push);
        let recorded = recording.join().unwrap();
        assert_eq!(recorded["viewpoint"]["name"], name, "{recorded}");
    }
    let committed =
        call(&orchestrator, "pr3.v1.MotionOrchestrator/CommitTeach", &format!(r#"{{"sessionId": "{session}"}}"#));
    assert!(committed["revision"]["missing"].is_null(), "{committed}");
    let moved = serde_json::json!({"xM": taught.object.x_m + 0.02, "yM": taught.object.y_m - 0.015, "yawDeg": taught.object.yaw_deg + 25.0});
    call(&sim, "pr3.v1.SimulatorService/SetObjectPose", &moved.to_string());
    let (ok, out, err) = grpcurl(
        &[
            "-plaintext",
            "-d",
            r#"{"recipe": "duck-grpcurl"}"#,
            &orchestrator,
            "pr3.v1.MotionOrchestrator/RunInspection",
        ],
        None,
    );
    assert!(ok, "{err}");
    assert!(out.contains("\"RUN_STATE_SUCCEEDED\""), "{out}");
    let runs = call(&orchestrator, "pr3.v1.MotionOrchestrator/ListRuns", r#"{"recipe": "duck-grpcurl"}"#);
    let run = &runs["runs"][0];
    assert_eq!(run["state"], "RUN_STATE_SUCCEEDED", "{runs}");
    assert_eq!(run["visits"].as_array().map(Vec::len), Some(2), "{run}");
}
