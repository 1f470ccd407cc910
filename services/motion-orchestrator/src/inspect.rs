//! One inspection: P0, the pose, the adapted viewpoints checked before any motion,
//! each visited and captured, back to P0; every step written to the run's audit
//! record as it happens and streamed to the caller. And the dry run: the same up
//! to the first motion, nothing moves.

use crate::cell::Cell;
use crate::error::OrchestratorError;
use crate::placement::{judge, Measured, Placement};
use crate::plan::{plan, Plan};
use crate::record::{run_to_wire, MeasurementDoc, PlanDoc, RunDoc, VisitDoc};
use crate::robot::RobotError;
use pr3_grpc::time::timestamp;
use pr3_proto::v1 as pb;
use pr3_store::{NewRun, RecipeRevision, RunRecord, RunState, RunStore};
use std::time::Instant;
use tokio::sync::mpsc;
use ur_kinematics::TcpPose;

/// How far from P0 (m, degrees) the arm may be for a dry run to measure there.
const AT_P0_M: f64 = 1e-3;
const AT_P0_DEG: f64 = 0.2;

/// The stream of one run's events; a caller that went away does not stop the run.
pub struct Events {
    run_id: String,
    sender: mpsc::Sender<Result<pb::InspectionEvent, tonic::Status>>,
}

impl Events {
    pub fn new(sender: mpsc::Sender<Result<pb::InspectionEvent, tonic::Status>>) -> Self {
        Self { run_id: String::new(), sender }
    }

    async fn emit(&self, event: pb::inspection_event::Event) {
        let now = now_ms();
        let message =
            pb::InspectionEvent { run_id: self.run_id.clone(), time: Some(timestamp(now)), event: Some(event) };
        let _ = self.sender.send(Ok(message)).await;
    }
}

pub(crate) fn now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64)
}

/// How a run ended, when not SUCCEEDED.
struct Ended {
    state: RunState,
    error: String,
}

impl Ended {
    fn refused(why: impl std::fmt::Display) -> Self {
        Self { state: RunState::Refused, error: why.to_string() }
    }
}

impl From<OrchestratorError> for Ended {
    fn from(error: OrchestratorError) -> Self {
        // A robot that refuses a move in the middle of a run (a safety stop came
        // between two moves) has failed the run; REFUSED is the cell's own verdict
        // before any viewpoint motion.
        let state = match &error {
            OrchestratorError::Robot(RobotError::Stopped) => RunState::Stopped,
            _ => RunState::Failed,
        };
        Self { state, error: error.to_string() }
    }
}

/// What a measurement at P0 gives: the record and, when usable, the placement.
fn measurement_doc(measured: &Measured, model_id: &str, image_sha256: &str) -> MeasurementDoc {
    MeasurementDoc {
        u: measured.pose.u,
        v: measured.pose.v,
        theta_deg: measured.pose.theta_deg,
        score: measured.score,
        outcome: measured.outcome.as_str_name().trim_start_matches("OUTCOME_").into(),
        reason: measured.reason.clone(),
        model_id: model_id.into(),
        image_sha256: image_sha256.into(),
        placement: None,
        motion: None,
    }
}

/// Judges the measurement and plans the viewpoints: the placement and the plan,
/// or why not to move.
async fn judge_and_plan(
    cell: &Cell,
    recipe: &RecipeRevision,
    measured: &Measured,
    doc: &mut MeasurementDoc,
) -> Result<(Placement, Plan), String> {
    let symmetry = cell.clients.symmetry_order(&recipe.recipe.model).await.map_err(|e| e.to_string())?;
    let placement = judge(&recipe.recipe, measured, symmetry).map_err(|e| e.to_string())?;
    *doc = doc.clone().with_placement(&placement);
    let p0 = TcpPose(recipe.recipe.measurement.as_ref().expect("judge checked the recipe").tcp_pose);
    let tcp_offset = cell.robot.snapshot().await.tcp_offset.to_isometry();
    let plan = plan(&recipe.recipe.viewpoints, &placement.motion, &p0, &tcp_offset, &cell.limits, &cell.arm);
    Ok((placement, plan))
}

/// Runs one inspection of `recipe` (a revision read by the caller) and returns its
/// final record. Errors before the run is recorded (a latched fault, a busy cell)
/// are the caller's; everything after is the run's outcome.
pub async fn run(cell: &Cell, recipe: RecipeRevision, mut events: Events) -> Result<RunRecord, OrchestratorError> {
    cell.robot.ensure_no_fault()?;
    let activity = cell.begin(format!("inspection of {}@{}", recipe.name, recipe.revision))?;
    let mut doc = RunDoc { trace_id: pr3_grpc::trace::current_trace_id().unwrap_or_default(), ..RunDoc::default() };
    let started = cell
        .db
        .start_run(NewRun {
            cell: cell.name.clone(),
            recipe: recipe.name.clone(),
            revision: recipe.revision,
            model_id: String::new(),
            record_json: serde_json::to_string(&doc).expect("a run document encodes"),
        })
        .await?;
    events.run_id = started.id.clone();
    *cell.current_run.lock().expect("current run") = Some(started.id.clone());
    tracing::info!(run = %started.id, recipe = %recipe.name, revision = recipe.revision, "inspection started");
    let outcome = steps(cell, &recipe, &started.id, &mut doc, &events).await;
    let (state, error) = match outcome {
        Ok(()) => (RunState::Succeeded, String::new()),
        Err(ended) => (ended.state, ended.error),
    };
    let record_json = serde_json::to_string(&doc).expect("a run document encodes");
    let finished = cell.db.finish_run(&started.id, state, &error, &record_json).await;
    *cell.current_run.lock().expect("current run") = None;
    drop(activity);
    let finished = finished?;
    tracing::info!(run = %finished.id, state = state.as_str(), error = %finished.error, "inspection ended");
    events.emit(pb::inspection_event::Event::Ended(run_to_wire(&finished))).await;
    Ok(finished)
}

async fn steps(
    cell: &Cell,
    recipe: &RecipeRevision,
    run_id: &str,
    doc: &mut RunDoc,
    events: &Events,
) -> Result<(), Ended> {
    use pb::inspection_event::Event;
    let missing = recipe.recipe.missing();
    if !missing.is_empty() {
        return Err(Ended::refused(format!(
            "the recipe is not ready for inspections: it lacks {}",
            missing.join("; ")
        )));
    }
    let p0 = recipe.recipe.measurement.clone().expect("checked");
    let save = |doc: &RunDoc, model_id: &str| {
        let json = serde_json::to_string(doc).expect("a run document encodes");
        let (db, run_id, model_id) = (cell.db.clone(), run_id.to_owned(), model_id.to_owned());
        async move { db.save_run(&run_id, &model_id, &json).await }
    };

    to_p0(cell, &p0, doc).await?;
    events.emit(Event::AtMeasurementPose(crate::record::pose(&p0.tcp_pose))).await;

    let measurement = cell.measure(&recipe.recipe.model).await?;
    let thinking = Instant::now();
    let measured = measurement.estimate.measured.clone();
    let mut mdoc = measurement_doc(&measured, &measurement.estimate.model_id, &measurement.image_sha256);
    let judged = judge_and_plan(cell, recipe, &measured, &mut mdoc).await;
    doc.measurement = Some(mdoc.clone());
    events.emit(Event::Measured(pb::Measurement::from(&mdoc))).await;
    let (_, plan) = judged.map_err(Ended::refused)?;
    let plan_doc = PlanDoc::from(&plan);
    doc.plan = Some(plan_doc.clone());
    doc.overhead_ms += (measurement.elapsed + thinking.elapsed()).as_secs_f64() * 1e3;
    save(doc, &measurement.estimate.model_id).await.map_err(OrchestratorError::from)?;
    events.emit(Event::Planned(pb::InspectionPlan::from(&plan_doc))).await;
    if let Some(refusal) = plan.refusal() {
        return Err(Ended::refused(refusal));
    }

    for viewpoint in &plan.viewpoints {
        if cell.stop_requested() {
            return Err(Ended { state: RunState::Stopped, error: "stopped by an operator".into() });
        }
        let moving = Instant::now();
        let (reached, joints) =
            cell.robot.move_l(viewpoint.adapted, viewpoint.speed).await.map_err(OrchestratorError::from)?;
        let move_ms = moving.elapsed().as_secs_f64() * 1e3;
        let capturing = Instant::now();
        let capture = cell.clients.capture().await.map_err(OrchestratorError::from)?;
        let image_sha256 = cell.store_image(capture.png).await?;
        let capture_ms = capturing.elapsed().as_secs_f64() * 1e3;
        let visit = VisitDoc {
            name: viewpoint.name.clone(),
            commanded: viewpoint.adapted.0,
            reached: reached.0,
            reached_joints: joints,
            image_sha256,
            move_ms,
            capture_ms,
        };
        doc.motion_ms += move_ms;
        doc.overhead_ms += capture_ms;
        doc.visits.push(visit.clone());
        save(doc, &measurement.estimate.model_id).await.map_err(OrchestratorError::from)?;
        events.emit(Event::Visited(pb::ViewpointVisit::from(&visit))).await;
    }
    to_p0(cell, &p0, doc).await?;
    Ok(())
}

/// Moves to P0 (at its own speed, else the cell's default), counting motion time.
async fn to_p0(cell: &Cell, p0: &pr3_store::recipes::Viewpoint, doc: &mut RunDoc) -> Result<(), Ended> {
    let moving = Instant::now();
    let speed = p0.speed.unwrap_or(cell.limits.default_speed);
    cell.robot.move_l(TcpPose(p0.tcp_pose), speed).await.map_err(OrchestratorError::from)?;
    doc.motion_ms += moving.elapsed().as_secs_f64() * 1e3;
    Ok(())
}

/// The dry run's answer.
pub struct DryRun {
    pub measurement: MeasurementDoc,
    pub plan: Option<PlanDoc>,
    pub refusal: Option<String>,
}

/// Everything an inspection does before its first motion; nothing moves. The pose
/// is `assumed` or measured where the arm is, which must then be P0.
pub async fn dry_run(
    cell: &Cell,
    recipe: &RecipeRevision,
    assumed: Option<pr3_types::ImagePose>,
) -> Result<DryRun, OrchestratorError> {
    let missing = recipe.recipe.missing();
    if !missing.is_empty() {
        return Err(OrchestratorError::NotSafeToMove(format!(
            "the recipe is not ready for inspections: it lacks {}",
            missing.join("; ")
        )));
    }
    let (measured, model_id, image) = match assumed {
        Some(pose) => {
            let measured = Measured { pose, score: 1.0, outcome: pb::Outcome::Found, reason: "assumed".into() };
            (measured, String::new(), String::new())
        }
        None => {
            let _activity = cell.begin(format!("dry run of {}", recipe.name))?;
            let p0 = recipe.recipe.measurement.as_ref().expect("checked").tcp_pose;
            let here = cell.robot.snapshot().await;
            if !here.connected {
                return Err(OrchestratorError::Robot(crate::robot::RobotError::Unavailable {
                    address: cell.robot.config().host.clone(),
                    reason: "not connected".into(),
                }));
            }
            let (d, angle) = crate::record::pose_error(&here.tcp_pose.0, &p0);
            if d > AT_P0_M || angle > AT_P0_DEG {
                return Err(OrchestratorError::NotSafeToMove(format!(
                    "the arm is {:.1} mm / {angle:.2}° from P0: a dry run measures only at P0 (an inspection moves \
                     there first) or plans for an assumed_pose",
                    d * 1e3
                )));
            }
            let m = cell.measure(&recipe.recipe.model).await?;
            (m.estimate.measured, m.estimate.model_id, m.image_sha256)
        }
    };
    let mut doc = measurement_doc(&measured, &model_id, &image);
    match judge_and_plan(cell, recipe, &measured, &mut doc).await {
        Ok((_, plan)) => Ok(DryRun { measurement: doc, refusal: plan.refusal(), plan: Some(PlanDoc::from(&plan)) }),
        Err(refusal) => Ok(DryRun { measurement: doc, plan: None, refusal: Some(refusal) }),
    }
}
