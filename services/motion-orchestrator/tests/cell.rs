//! The orchestrator driving the simulated cell, in process: the real controller
//! simulator with its camera and scene (RTDE, script port, the real control
//! program interpreted), the real teach store, and a pose service that answers
//! the scene's ground truth instead of a network's estimate, so that what is
//! tested here is the motion: calibration, teaching by hand-guiding (and a commit
//! over a recipe changed meanwhile: ABORTED), adapted viewpoints, the checks
//! before motion, an operator's Stop, faults. (The cell with a trained network
//! is the top-level end-to-end test.)

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use pr3_proto::v1 as pb;
use pr3_proto::v1::motion_orchestrator_client::MotionOrchestratorClient;
use pr3_proto::v1::pose_service_server::{PoseService, PoseServiceServer};
use pr3_proto::v1::simulator_service_client::SimulatorServiceClient;
use pr3_proto::v1::teach_store_client::TeachStoreClient;
use pr3_store::testing::TestDatabase;
use std::path::Path;
use std::time::Duration;
use tonic::transport::Channel;
use ur_kinematics::{TcpPose, UR5E};
use ur_sim::camera_server::SharedScene;
use ur_sim::scene::{ObjectPose, Scene, SceneGeometry};
use ur_sim::{Ports, SharedState, Simulator};

/// A pose service that reads the object's image pose off the scene for the arm's
/// pose now (FOUND when it is on the sensor, NOT_FOUND otherwise).
struct TruthPose {
    scene: SharedScene,
    state: SharedState,
}

#[tonic::async_trait]
impl PoseService for TruthPose {
    async fn estimate_pose(
        &self,
        _: tonic::Request<pb::EstimatePoseRequest>,
    ) -> Result<tonic::Response<pb::EstimatePoseResponse>, tonic::Status> {
        let tcp = TcpPose(self.state.lock().unwrap().actual_tcp_pose);
        let truth = self.scene.lock().unwrap().ground_truth(&tcp);
        let model = Some(pb::ModelRef { name: "truth".into(), version: 1, id: "sha256:truth".into() });
        let answer = match truth.image.filter(|_| truth.in_view) {
            Some(p) => pb::EstimatePoseResponse {
                pose: Some(pb::ImagePose { u: p.u, v: p.v, theta_deg: p.theta_deg }),
                score: 1.0,
                outcome: pb::Outcome::Found as i32,
                model,
                ..Default::default()
            },
            None => pb::EstimatePoseResponse {
                outcome: pb::Outcome::NotFound as i32,
                reason: "the object is not in view".into(),
                model,
                ..Default::default()
            },
        };
        Ok(tonic::Response::new(answer))
    }

    async fn list_served_models(
        &self,
        _: tonic::Request<pb::ListServedModelsRequest>,
    ) -> Result<tonic::Response<pb::ListServedModelsResponse>, tonic::Status> {
        let model = pb::ServedModel {
            model: Some(pb::ModelRef { name: "truth".into(), version: 1, id: "sha256:truth".into() }),
            symmetry_order: 1,
            ..Default::default()
        };
        Ok(tonic::Response::new(pb::ListServedModelsResponse { models: vec![model] }))
    }
}

/// Serves `routes` on an ephemeral port of `host`; returns its URL.
async fn serve_on(host: &str, service: PoseServiceServer<TruthPose>) -> String {
    let listener = tokio::net::TcpListener::bind((host, 0)).await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let incoming = tonic::transport::server::TcpIncoming::from(listener);
    tokio::spawn(tonic::transport::Server::builder().add_service(service).serve_with_incoming(incoming));
    url
}

struct Cell {
    sim: Simulator,
    orchestrator: MotionOrchestratorClient<Channel>,
    teach: TeachStoreClient<Channel>,
    control: SimulatorServiceClient<Channel>,
    host: String,
    _databases: (TestDatabase, TestDatabase),
    _state: tempfile::TempDir,
}

async fn client_of<T>(url: &str, make: impl Fn(Channel) -> T) -> T {
    for _ in 0..200 {
        if let Ok(channel) = tonic::transport::Endpoint::from_shared(url.to_owned()).unwrap().connect().await {
            return make(channel);
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    panic!("{url} does not answer");
}

async fn start(host: &str) -> Cell {
    let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/duck");
    let scene = Scene::from_dataset(&pr3_synth::Dataset::load(&folder).unwrap(), SceneGeometry::default()).unwrap();
    let sim = Simulator::start_with_scene(&Ports::standard(host), scene).await.unwrap();
    // The operator's start of a shift: power on, brakes released.
    let mut dashboard =
        ur_dashboard::DashboardClient::connect(&format!("{host}:29999"), Duration::from_secs(2)).await.unwrap();
    let mode = || sim.state.lock().unwrap().robot_mode;
    dashboard.power_on().await.unwrap();
    for _ in 0..500 {
        if mode() == ur_rtde::modes::RobotMode::Idle {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    dashboard.brake_release().await.unwrap();
    assert_eq!(mode(), ur_rtde::modes::RobotMode::Running);
    let scene = sim.scene.clone().unwrap();
    let pose_url = serve_on(host, PoseServiceServer::new(TruthPose { scene, state: sim.state.clone() })).await;

    let state = tempfile::tempdir().unwrap();
    let databases = (TestDatabase::sqlite(), TestDatabase::sqlite());
    let mut teach_config = teach_store::Config::new(&state.path().join("teach"));
    teach_config.database = databases.0.url.clone();
    let listener = tokio::net::TcpListener::bind((host, 0)).await.unwrap();
    let teach_url = format!("http://{}", listener.local_addr().unwrap());
    tokio::spawn(teach_store::serve(teach_config, listener, std::future::pending()));

    let args = <motion_orchestrator::OrchestratorArgs as clap::Parser>::parse_from([
        "motion-orchestrator",
        "--robot",
        host,
        "--camera",
        &sim.grpc_addr().to_string(),
        "--pose-service",
        &pose_url,
        "--teach-store",
        &teach_url,
        // Brisk moves keep the test short; the checks do not depend on speed.
        "--default-speed",
        "0.8",
        "--max-speed",
        "1.0",
        "--acceleration",
        "4",
    ]);
    let mut config = motion_orchestrator::Config::from_args(&args, &state.path().join("orchestrator")).unwrap();
    config.database = databases.1.url.clone();
    let listener = tokio::net::TcpListener::bind((host, 0)).await.unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    tokio::spawn(motion_orchestrator::serve(config, listener, std::future::pending()));

    Cell {
        orchestrator: client_of(&url, MotionOrchestratorClient::new).await,
        teach: client_of(&teach_url, TeachStoreClient::new).await,
        control: client_of(&format!("http://{}", sim.grpc_addr()), SimulatorServiceClient::new).await,
        sim,
        host: host.into(),
        _databases: databases,
        _state: state,
    }
}

fn wire(p: &TcpPose) -> Option<pb::Pose> {
    let [x, y, z, rx, ry, rz] = p.0;
    Some(pb::Pose { x, y, z, rx, ry, rz })
}

fn tcp(p: &pb::Pose) -> TcpPose {
    TcpPose([p.x, p.y, p.z, p.rx, p.ry, p.rz])
}

/// The object's frame in the base frame (at platform height 0: the heights cancel).
fn object_frame(o: &ObjectPose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(o.x, o.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), o.alpha),
    )
}

/// The camera's pose relative to the object.
fn relative(object: &ObjectPose, tcp: &TcpPose) -> Isometry3<f64> {
    object_frame(object).inverse() * tcp.to_isometry()
}

impl Cell {
    fn object(&self) -> ObjectPose {
        self.sim.scene.as_ref().unwrap().lock().unwrap().object
    }

    async fn place(&mut self, o: ObjectPose) {
        let request = pb::SetObjectPoseRequest { x_m: o.x, y_m: o.y, yaw_deg: o.alpha.to_degrees() };
        self.control.set_object_pose(request).await.unwrap();
    }

    /// A recipe with P0 (the scene's nominal view, in the sim's elbow-up
    /// configuration), the truth model and a window.
    async fn create_recipe(&mut self, name: &str, max_offset_m: f64) {
        let p0 = SceneGeometry::default().nominal_tcp;
        let q0 = self.sim.state.lock().unwrap().actual_q;
        let joints = UR5E.inverse_nearest(&p0.to_isometry(), &q0).unwrap();
        let recipe = pb::Recipe {
            object: "duck".into(),
            model: "truth".into(),
            min_score: 0.5,
            window: Some(pb::PlatformWindow { max_offset_m, max_angle_deg: 90.0 }),
            measurement: Some(pb::Viewpoint {
                name: "P0".into(),
                tcp_pose: wire(&p0),
                joints: joints.to_vec(),
                ..Default::default()
            }),
            ..Default::default()
        };
        let request = pb::CreateRecipeRequest { name: name.into(), recipe: Some(recipe), change: String::new() };
        self.teach.create_recipe(request).await.unwrap();
    }

    /// Records one viewpoint the way a person does: RecordViewpoint turns
    /// freedrive on, the "hand" (HandGuide) puts the arm at `pose`, it stays still.
    /// The hand is quick: it moves the arm the moment the controller gives way,
    /// often before the orchestrator has heard that freedrive is on.
    async fn hand_guide(&mut self, session: &str, name: &str, pose: TcpPose) -> pb::Viewpoint {
        let mut orchestrator = self.orchestrator.clone();
        let request = pb::RecordViewpointRequest {
            session_id: session.into(),
            name: name.into(),
            hold: Some(prost_types::Duration { seconds: 0, nanos: 300_000_000 }),
            timeout: Some(prost_types::Duration { seconds: 20, nanos: 0 }),
            ..Default::default()
        };
        let recording = tokio::spawn(async move { orchestrator.record_viewpoint(request).await });
        for _ in 0..4000 {
            if self.sim.state.lock().unwrap().freedrive {
                break;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        self.control.hand_guide(pb::HandGuideRequest { tcp_pose: wire(&pose) }).await.unwrap();
        let recorded = recording.await.unwrap().unwrap().into_inner();
        assert!(!self.sim.state.lock().unwrap().freedrive, "freedrive is off again");
        recorded.viewpoint.unwrap()
    }

    async fn inspect(&mut self, recipe: &str) -> (Vec<pb::InspectionEvent>, pb::Run) {
        let request = pb::RunInspectionRequest { recipe: recipe.into(), revision: 0 };
        let mut stream = self.orchestrator.run_inspection(request).await.unwrap().into_inner();
        let mut events = Vec::new();
        while let Some(event) = stream.message().await.unwrap() {
            events.push(event);
        }
        let Some(pb::inspection_event::Event::Ended(run)) = events.last().and_then(|e| e.event.clone()) else {
            panic!("the stream ends with the run's record: {events:?}");
        };
        (events, run)
    }

    /// Starts an inspection in a task of its own (so that the test can act while it
    /// runs); the task yields the run's last event.
    fn start_inspection(&self, recipe: &str) -> tokio::task::JoinHandle<Option<pb::InspectionEvent>> {
        let mut orchestrator = self.orchestrator.clone();
        let request = pb::RunInspectionRequest { recipe: recipe.into(), revision: 0 };
        tokio::spawn(async move {
            let mut stream = orchestrator.run_inspection(request).await.unwrap().into_inner();
            let mut last = None;
            while let Some(event) = stream.message().await.unwrap() {
                last = Some(event);
            }
            last
        })
    }

    async fn unlock_protective_stop(&self) {
        let address = format!("{}:29999", self.host);
        let mut client = ur_dashboard::DashboardClient::connect(&address, Duration::from_secs(2)).await.unwrap();
        client.unlock_protective_stop().await.unwrap();
    }
}

/// The taught viewpoints, relative to P0: beside, turned, tilted.
fn viewpoints() -> Vec<(&'static str, TcpPose)> {
    let p0 = SceneGeometry::default().nominal_tcp.to_isometry();
    let at = |x: f64, y: f64, z: f64, turn: f64, tilt: f64| {
        let moved = Translation3::new(x, y, z) * p0 * UnitQuaternion::from_euler_angles(tilt, 0.0, turn);
        TcpPose::from_isometry(&moved)
    };
    vec![
        ("left", at(-0.05, 0.0, -0.10, 0.0, 0.0)),
        ("right", at(0.05, 0.02, -0.15, 0.5, 0.0)),
        ("front", at(0.0, -0.04, -0.05, 0.0, 0.1)),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn calibrated_and_taught_the_cell_revisits_every_viewpoint_relative_to_the_moved_object() {
    let mut cell = start("127.0.0.81").await;
    cell.create_recipe("duck", 0.05).await;

    let calibrated = cell
        .orchestrator
        .calibrate(pb::CalibrateRequest { recipe: "duck".into(), ..Default::default() })
        .await
        .unwrap()
        .into_inner();
    let calibration = calibrated.calibration.unwrap();
    assert_eq!(calibrated.samples.len(), 7);
    assert!(calibration.rms_residual_px < 0.05, "exact truth fits to {} px", calibration.rms_residual_px);
    eprintln!(
        "calibration: {:.4} px RMS, {:.4} px worst, condition {:.2}, over {} poses",
        calibration.rms_residual_px, calibration.max_residual_px, calibration.condition, calibration.samples
    );

    let taught_object = cell.object();
    let begun = cell
        .orchestrator
        .begin_teach(pb::BeginTeachRequest { recipe: "duck".into(), p0_from_current_pose: false })
        .await;
    let begun = begun.unwrap().into_inner();
    let mut taught = Vec::new();
    for (name, pose) in viewpoints() {
        let recorded = cell.hand_guide(&begun.session_id, name, pose).await;
        let (d, a) = tcp(recorded.tcp_pose.as_ref().unwrap()).error_to(&pose);
        assert!(d < 1e-6 && a < 1e-6, "{name} recorded where the hand left it: {d} m, {a} rad");
        taught.push((name, relative(&taught_object, &pose)));
    }
    let committed =
        cell.orchestrator.commit_teach(pb::CommitTeachRequest { session_id: begun.session_id, change: String::new() });
    let revision = committed.await.unwrap().into_inner().revision.unwrap();
    assert_eq!((revision.revision, revision.missing.len()), (3, 0), "{:?}", revision.missing);

    // Placements within the window: every viewpoint is reached relative to the
    // object as it was taught.
    let placements =
        [(0.02, -0.01, 25.0), (-0.03, 0.015, -40.0), (0.0, 0.03, 70.0), (0.025, 0.02, -80.0), (-0.01, -0.035, 10.0)];
    let mut worst = (0.0f64, 0.0f64);
    let (mut sum, mut count) = ((0.0f64, 0.0f64), 0.0);
    let mut overheads = Vec::new();
    for (dx, dy, da) in placements {
        let placed = ObjectPose {
            x: taught_object.x + dx,
            y: taught_object.y + dy,
            alpha: taught_object.alpha + f64::to_radians(da),
        };
        cell.place(placed).await;
        let (events, run) = cell.inspect("duck").await;
        assert_eq!(run.state, pb::RunState::Succeeded as i32, "{}", run.error);
        assert_eq!(run.visits.len(), 3);
        assert!(events.iter().any(|e| matches!(e.event, Some(pb::inspection_event::Event::Planned(_)))));
        let overhead = run.overhead.unwrap();
        overheads.push(overhead.seconds as f64 * 1e3 + f64::from(overhead.nanos) / 1e6);
        let measured = run.measurement.as_ref().unwrap();
        assert!((measured.alpha_deg - placed.alpha.to_degrees()).abs() < 1e-3, "{measured:?}");
        for (visit, (name, taught_relative)) in run.visits.iter().zip(&taught) {
            assert_eq!(&visit.name, name);
            let reached = relative(&placed, &tcp(visit.reached.as_ref().unwrap()));
            let position = (reached.translation.vector - taught_relative.translation.vector).norm();
            let angle = reached.rotation.angle_to(&taught_relative.rotation).to_degrees();
            assert!(position < 2e-3 && angle < 1.0, "{name} at {dx},{dy},{da}: {position} m, {angle}°");
            worst = (worst.0.max(position), worst.1.max(angle));
            sum = (sum.0 + position, sum.1 + angle);
            count += 1.0;
            assert_eq!(visit.image_sha256.len(), 64);
        }
    }
    eprintln!(
        "relative-pose error over {} placements x 3 viewpoints: mean {:.4} mm / {:.5}°, worst {:.4} mm / {:.5}°",
        placements.len(),
        sum.0 / count * 1e3,
        sum.1 / count,
        worst.0 * 1e3,
        worst.1
    );
    eprintln!("run overhead outside motion (ms): {overheads:.1?}");
    let listed = cell.orchestrator.list_runs(pb::ListRunsRequest { recipe: "duck".into(), limit: 0 }).await.unwrap();
    assert_eq!(listed.into_inner().runs.len(), placements.len());

    // Outside the window, and an absent object: refused at P0, nothing else moves.
    cell.place(ObjectPose { x: taught_object.x + 0.08, ..taught_object }).await;
    let (_, run) = cell.inspect("duck").await;
    assert_eq!(run.state, pb::RunState::Refused as i32);
    assert!(run.error.contains("mm from its taught position") && run.visits.is_empty(), "{}", run.error);
    cell.place(ObjectPose { x: taught_object.x + 1.5, ..taught_object }).await;
    let (_, run) = cell.inspect("duck").await;
    assert_eq!(run.state, pb::RunState::Refused as i32);
    assert!(run.error.contains("NOT_FOUND"), "{}", run.error);
    let p0 = SceneGeometry::default().nominal_tcp;
    let (d, _) = TcpPose(cell.sim.state.lock().unwrap().actual_tcp_pose).error_to(&p0);
    assert!(d < 1e-3, "the arm stayed at P0 ({d} m away)");

    // An operator's Stop while the arm travels to a viewpoint: the arm decelerates,
    // the run ends STOPPED (no fault to clear), and the next run goes through.
    cell.place(ObjectPose { x: taught_object.x + 0.01, ..taught_object }).await;
    let running = cell.start_inspection("duck");
    loop {
        let moving = cell.sim.state.lock().unwrap().motion.is_some();
        let visited = cell.orchestrator.list_runs(pb::ListRunsRequest::default()).await.unwrap().into_inner().runs;
        if moving && visited.first().is_some_and(|r| r.state == pb::RunState::Running as i32 && !r.visits.is_empty()) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let stopped = cell.orchestrator.stop(pb::StopRequest {}).await.unwrap().into_inner();
    assert!(!stopped.run_id.is_empty(), "Stop names the run it stopped");
    let last = running.await.unwrap().unwrap();
    let Some(pb::inspection_event::Event::Ended(run)) = last.event else { panic!("{last:?}") };
    assert_eq!((run.state, run.id.as_str()), (pb::RunState::Stopped as i32, stopped.run_id.as_str()), "{}", run.error);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let at = TcpPose(cell.sim.state.lock().unwrap().actual_tcp_pose);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (drift, _) = TcpPose(cell.sim.state.lock().unwrap().actual_tcp_pose).error_to(&at);
    assert!(drift < 1e-9, "the arm stays where it stopped: {drift} m");
    let (_, run) = cell.inspect("duck").await;
    assert_eq!(run.state, pb::RunState::Succeeded as i32, "after a stop: {}", run.error);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_protective_stop_mid_run_fails_it_and_nothing_moves_until_clear_fault() {
    let mut cell = start("127.0.0.82").await;
    // Wide window, so that a dry run can ask for a placement the arm cannot serve.
    cell.create_recipe("duck", 1.0).await;
    cell.orchestrator.calibrate(pb::CalibrateRequest { recipe: "duck".into(), ..Default::default() }).await.unwrap();

    // Someone changes the recipe while a teach session is open: CommitTeach is
    // ABORTED and writes nothing; the session stays open until it is cancelled.
    let begun = cell
        .orchestrator
        .begin_teach(pb::BeginTeachRequest { recipe: "duck".into(), p0_from_current_pose: false })
        .await;
    let stale = begun.unwrap().into_inner();
    let (name, pose) = viewpoints().remove(0);
    cell.hand_guide(&stale.session_id, name, pose).await;
    let latest = |teach: &mut TeachStoreClient<Channel>| {
        let mut teach = teach.clone();
        async move {
            let request = pb::GetRecipeRequest { name: "duck".into(), revision: 0 };
            teach.get_recipe(request).await.unwrap().into_inner().revision.unwrap()
        }
    };
    let before = latest(&mut cell.teach).await;
    assert_eq!(before.revision, stale.base_revision);
    let other = pb::UpdateRecipeRequest {
        name: "duck".into(),
        expected_revision: before.revision,
        recipe: Some(pb::Recipe { min_score: 0.6, ..Default::default() }),
        update_mask: Some(prost_types::FieldMask { paths: vec!["min_score".into()] }),
        change: "stricter".into(),
    };
    cell.teach.update_recipe(other).await.unwrap();
    let commit = pb::CommitTeachRequest { session_id: stale.session_id.clone(), change: String::new() };
    let conflict = cell.orchestrator.commit_teach(commit).await.unwrap_err();
    assert_eq!(conflict.code(), tonic::Code::Aborted, "{conflict:?}");
    let after = latest(&mut cell.teach).await;
    assert_eq!(
        (after.revision, after.recipe.unwrap().viewpoints.len()),
        (before.revision + 1, 0),
        "nothing taught was written"
    );
    let again = cell
        .orchestrator
        .begin_teach(pb::BeginTeachRequest { recipe: "duck".into(), p0_from_current_pose: false })
        .await;
    assert_eq!(again.unwrap_err().code(), tonic::Code::FailedPrecondition, "the stale session is still open");
    cell.orchestrator.cancel_teach(pb::CancelTeachRequest { session_id: stale.session_id }).await.unwrap();

    let begun = cell
        .orchestrator
        .begin_teach(pb::BeginTeachRequest { recipe: "duck".into(), p0_from_current_pose: false })
        .await;
    let session = begun.unwrap().into_inner().session_id;
    for (name, pose) in viewpoints() {
        cell.hand_guide(&session, name, pose).await;
    }
    cell.orchestrator
        .commit_teach(pb::CommitTeachRequest { session_id: session, change: String::new() })
        .await
        .unwrap();

    // An unreachable adapted viewpoint: the dry run names it; nothing moves.
    let before = TcpPose(cell.sim.state.lock().unwrap().actual_tcp_pose);
    let dry = pb::DryRunInspectionRequest {
        recipe: "duck".into(),
        revision: 0,
        assumed_pose: Some(pb::ImagePose { u: 448.0 + 2400.0, v: 300.0, theta_deg: 0.0 }),
    };
    let dry = cell.orchestrator.dry_run_inspection(dry).await.unwrap().into_inner();
    assert!(!dry.would_move, "{dry:?}");
    assert!(dry.refusal.contains("viewpoint \"left\""), "{}", dry.refusal);
    let after = TcpPose(cell.sim.state.lock().unwrap().actual_tcp_pose);
    assert_eq!(before, after, "a dry run moves nothing");

    // A protective stop while the arm travels to the second viewpoint.
    let running = cell.start_inspection("duck");
    loop {
        let runs = cell.orchestrator.list_runs(pb::ListRunsRequest::default()).await.unwrap().into_inner().runs;
        if runs.first().is_some_and(|r| r.visits.len() == 1) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // The stop comes while the arm is on its way to viewpoint 2, not between moves.
    loop {
        {
            let mut state = cell.sim.state.lock().unwrap();
            if state.motion.is_some() {
                state.protective_stop();
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let last = running.await.unwrap().unwrap();
    let Some(pb::inspection_event::Event::Ended(run)) = last.event else { panic!("{last:?}") };
    assert_eq!(run.state, pb::RunState::Failed as i32);
    assert!(run.error.contains("protective stop"), "{}", run.error);
    // The servos settle within milliseconds of the stop; after that nothing moves.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let stopped_at = TcpPose(cell.sim.state.lock().unwrap().actual_tcp_pose);
    tokio::time::sleep(Duration::from_millis(400)).await;
    let later = TcpPose(cell.sim.state.lock().unwrap().actual_tcp_pose);
    let (drift, _) = later.error_to(&stopped_at);
    assert!(drift < 1e-9, "the arm stays stopped: {drift} m");

    let state = cell.orchestrator.get_robot_state(pb::GetRobotStateRequest {}).await.unwrap().into_inner();
    assert!(state.fault.contains("protective stop"), "{state:?}");
    let refused =
        cell.orchestrator.run_inspection(pb::RunInspectionRequest { recipe: "duck".into(), revision: 0 }).await;
    let refused = refused.unwrap_err();
    assert_eq!(refused.code(), tonic::Code::FailedPrecondition);
    assert!(refused.message().contains("ClearFault"), "{}", refused.message());
    let early = cell.orchestrator.clear_fault(pb::ClearFaultRequest {}).await.unwrap_err();
    assert!(early.message().contains("ProtectiveStop"), "the controller must be unlocked first: {}", early.message());

    tokio::time::sleep(Duration::from_secs(5)).await;
    cell.unlock_protective_stop().await;
    let cleared = cell.orchestrator.clear_fault(pb::ClearFaultRequest {}).await.unwrap().into_inner();
    assert!(cleared.cleared.contains("protective stop"));
    // The paused program is replaced by a fresh upload; the next run goes through.
    let (_, run) = cell.inspect("duck").await;
    assert_eq!(run.state, pb::RunState::Succeeded as i32, "{}", run.error);
}
