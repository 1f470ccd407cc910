//! Teaching a recipe: BeginTeach measures the reference pose at P0, each
//! RecordViewpoint lets a person hand-guide the arm (freedrive) to a viewpoint and
//! keeps the TCP pose, the joints and an image there, CommitTeach writes it all as
//! one recipe revision. Nothing is written before the commit, and a commit on a
//! recipe that changed since BeginTeach is refused (ABORTED), the session kept.

use crate::cell::Cell;
use crate::error::OrchestratorError;
use pr3_proto::v1::Outcome;
use pr3_store::recipes::{ReferencePose, Viewpoint};
use pr3_store::RecipeRevision;
use std::time::{Duration, Instant};
use ur_kinematics::TcpPose;

/// A teach session, held in memory until committed or cancelled (an orchestrator
/// restart loses it: nothing of it was written).
#[derive(Clone, Debug)]
pub struct Session {
    pub id: String,
    pub recipe: String,
    pub base_revision: u32,
    pub p0: Viewpoint,
    /// Whether P0 was taken from the arm (and is written at the commit).
    pub p0_taught: bool,
    pub reference: ReferencePose,
    pub outcome: Outcome,
    pub viewpoints: Vec<Viewpoint>,
}

/// How a person's hand-guiding is recognised: the arm moved at least `MOVED`
/// from where freedrive began, then stood within `STILL` for the hold time.
const MOVED_M: f64 = 2e-3;
const MOVED_DEG: f64 = 1.0;
const STILL_M: f64 = 5e-4;
const STILL_DEG: f64 = 0.2;
const POLL: Duration = Duration::from_millis(50);

fn open_session(cell: &Cell, id: &str) -> Result<Session, OrchestratorError> {
    cell.teach
        .lock()
        .expect("teach session")
        .as_ref()
        .filter(|s| s.id == id)
        .cloned()
        .ok_or_else(|| OrchestratorError::NoSession(id.into()))
}

/// P0 for a teach step or a calibration: the arm's current pose (`from_arm`) or
/// the recipe's; the bool says whether it came from the arm.
pub(crate) async fn p0_of(
    cell: &Cell,
    recipe: &RecipeRevision,
    from_arm: bool,
) -> Result<(Viewpoint, bool), OrchestratorError> {
    if from_arm {
        let here = cell.robot.snapshot().await;
        if !here.connected {
            return Err(OrchestratorError::Robot(crate::robot::RobotError::Unavailable {
                address: cell.robot.config().host.clone(),
                reason: "not connected".into(),
            }));
        }
        let p0 =
            Viewpoint { name: "P0".into(), tcp_pose: here.tcp_pose.0, joints: here.joints, ..Viewpoint::default() };
        return Ok((p0, true));
    }
    let p0 = recipe.recipe.measurement.clone().ok_or_else(|| {
        OrchestratorError::NotSafeToMove(format!(
            "recipe {} has no measurement viewpoint P0: put the arm there and ask again with p0_from_current_pose",
            recipe.name
        ))
    })?;
    Ok((p0, false))
}

/// BeginTeach: P0, capture, the reference pose (which must be FOUND and score at
/// least the recipe's minimum: a doubtful reference would misplace every run).
pub async fn begin(cell: &Cell, recipe_name: &str, p0_from_arm: bool) -> Result<Session, OrchestratorError> {
    if let Some(open) = cell.teach.lock().expect("teach session").as_ref() {
        return Err(OrchestratorError::Session(format!(
            "teach session {} of recipe {} is open: commit or cancel it first",
            open.id, open.recipe
        )));
    }
    let recipe = cell.clients.recipe(recipe_name, 0).await?;
    if recipe.recipe.model.is_empty() {
        return Err(OrchestratorError::NotSafeToMove(format!("recipe {recipe_name} names no model to measure with")));
    }
    let _activity = cell.begin(format!("teaching {recipe_name}"))?;
    let (p0, p0_taught) = p0_of(cell, &recipe, p0_from_arm).await?;
    if !p0_taught {
        cell.robot.move_l(TcpPose(p0.tcp_pose), p0.speed.unwrap_or(cell.limits.default_speed)).await?;
    }
    let measurement = cell.measure(&recipe.recipe.model).await?;
    let measured = &measurement.estimate.measured;
    if measured.outcome != Outcome::Found || measured.score < recipe.recipe.min_score {
        return Err(OrchestratorError::NotSafeToMove(format!(
            "the reference pose is not sure enough to teach on: {} with score {:.3} (the recipe needs FOUND and \
             {:.3}){}",
            measured.outcome.as_str_name(),
            measured.score,
            recipe.recipe.min_score,
            if measured.reason.is_empty() { String::new() } else { format!(": {}", measured.reason) }
        )));
    }
    let session = Session {
        id: format!("teach-{:016x}", rand::random::<u64>()),
        recipe: recipe.name.clone(),
        base_revision: recipe.revision,
        p0,
        p0_taught,
        reference: ReferencePose {
            u: measured.pose.u,
            v: measured.pose.v,
            theta_deg: measured.pose.theta_deg,
            score: measured.score,
            image_sha256: measurement.image_sha256.clone(),
            model_id: measurement.estimate.model_id.clone(),
            measured_at_ms: crate::inspect::now_ms(),
        },
        outcome: measured.outcome,
        viewpoints: Vec::new(),
    };
    tracing::info!(session = %session.id, recipe = recipe_name, "teach session begun");
    *cell.teach.lock().expect("teach session") = Some(session.clone());
    Ok(session)
}

/// What RecordViewpoint asks for.
pub struct Recording {
    pub name: String,
    pub speed: Option<f64>,
    /// Record where the arm is, without freedrive.
    pub current_pose: bool,
    pub hold: Duration,
    pub timeout: Duration,
}

/// RecordViewpoint: freedrive on, wait for the person, freedrive off (whatever
/// happened), keep the pose, the joints and an image.
pub async fn record(
    cell: &Cell,
    session_id: &str,
    recording: Recording,
) -> Result<(Viewpoint, u32), OrchestratorError> {
    let session = open_session(cell, session_id)?;
    pr3_store::registry::validate_name("name", &recording.name)
        .map_err(|e| OrchestratorError::invalid("name", e.to_string().trim_start_matches("name: ").to_owned()))?;
    if recording.name == session.p0.name || session.viewpoints.iter().any(|v| v.name == recording.name) {
        return Err(OrchestratorError::invalid(
            "name",
            format!("{:?} is already taken in this session", recording.name),
        ));
    }
    let _activity = cell.begin(format!("teaching {} (viewpoint {})", session.recipe, recording.name))?;
    if !recording.current_pose {
        // Where the arm stands before it gives way: a hand that is quick (or a
        // controller that reports late) has already moved it by the time
        // freedrive is confirmed, and a start taken then would see no move at all.
        let start = cell.robot.snapshot().await.tcp_pose;
        cell.robot.set_freedrive(true).await?;
        let guided = wait_for_hand(cell, start, recording.hold, recording.timeout).await;
        // Freedrive ends whatever happened, before anything else.
        let ended = cell.robot.set_freedrive(false).await;
        guided?;
        ended?;
    }
    let here = cell.robot.snapshot().await;
    let capture = cell.clients.capture().await?;
    let image = cell.store_image(capture.png).await?;
    let viewpoint = Viewpoint {
        name: recording.name,
        tcp_pose: here.tcp_pose.0,
        joints: here.joints,
        speed: recording.speed,
        image_sha256: Some(image),
    };
    let mut guard = cell.teach.lock().expect("teach session");
    let session =
        guard.as_mut().filter(|s| s.id == session_id).ok_or_else(|| OrchestratorError::NoSession(session_id.into()))?;
    session.viewpoints.push(viewpoint.clone());
    tracing::info!(session = session_id, viewpoint = %viewpoint.name, pose = ?viewpoint.tcp_pose, "viewpoint recorded");
    Ok((viewpoint, session.viewpoints.len() as u32))
}

/// Waits until the arm was moved away from `start` and then held still for `hold`.
async fn wait_for_hand(
    cell: &Cell,
    start: TcpPose,
    hold: Duration,
    timeout: Duration,
) -> Result<(), OrchestratorError> {
    let deadline = Instant::now() + timeout;
    let mut moved = false;
    let mut anchor = start;
    let mut still_since = Instant::now();
    loop {
        if cell.stop_requested() {
            return Err(OrchestratorError::Robot(crate::robot::RobotError::Stopped));
        }
        if Instant::now() > deadline {
            return Err(OrchestratorError::Session(format!(
                "nobody guided the arm to a viewpoint and held it still for {:.1} s within {:.0} s; freedrive is off again",
                hold.as_secs_f64(),
                timeout.as_secs_f64()
            )));
        }
        tokio::time::sleep(POLL).await;
        let here = cell.robot.snapshot().await.tcp_pose;
        let (from_start, turn_start) = here.error_to(&start);
        moved |= from_start > MOVED_M || turn_start.to_degrees() > MOVED_DEG;
        let (from_anchor, turn_anchor) = here.error_to(&anchor);
        if from_anchor > STILL_M || turn_anchor.to_degrees() > STILL_DEG {
            anchor = here;
            still_since = Instant::now();
        } else if moved && still_since.elapsed() >= hold {
            return Ok(());
        }
    }
}

/// CommitTeach: the images into the teach store, then one revision with the
/// reference pose, the viewpoints (and P0 when it was taken from the arm).
pub async fn commit(cell: &Cell, session_id: &str, change: &str) -> Result<RecipeRevision, OrchestratorError> {
    let session = open_session(cell, session_id)?;
    if session.viewpoints.is_empty() {
        return Err(OrchestratorError::Session(format!(
            "teach session {session_id} has no viewpoint yet: record at least one (RecordViewpoint)"
        )));
    }
    let images = session.viewpoints.iter().filter_map(|v| v.image_sha256.clone());
    for sha in std::iter::once(session.reference.image_sha256.clone()).chain(images) {
        let store = std::sync::Arc::clone(&cell.images);
        let bytes = tokio::task::spawn_blocking(move || store.blob(&sha))
            .await
            .map_err(|e| OrchestratorError::Worker { stage: "reading a teach image", message: e.to_string() })??;
        cell.clients.put_image(&bytes).await?;
    }
    let recipe = pr3_store::Recipe {
        measurement: Some(session.p0.clone()),
        reference: Some(session.reference.clone()),
        viewpoints: session.viewpoints.clone(),
        ..pr3_store::Recipe::default()
    };
    let mut fields = vec!["reference", "viewpoints"];
    if session.p0_taught {
        fields.push("measurement");
    }
    let change =
        if change.is_empty() { format!("taught {} viewpoints", session.viewpoints.len()) } else { change.into() };
    let revision =
        cell.clients.update_recipe(&session.recipe, session.base_revision, &recipe, &fields, &change).await?;
    let mut guard = cell.teach.lock().expect("teach session");
    if guard.as_ref().is_some_and(|s| s.id == session_id) {
        *guard = None;
    }
    tracing::info!(session = session_id, recipe = %revision.name, revision = revision.revision, "teach session committed");
    Ok(revision)
}

/// CancelTeach.
pub fn cancel(cell: &Cell, session_id: &str) -> Result<(), OrchestratorError> {
    let mut guard = cell.teach.lock().expect("teach session");
    match guard.as_ref() {
        Some(s) if s.id == session_id => {
            *guard = None;
            Ok(())
        }
        _ => Err(OrchestratorError::NoSession(session_id.into())),
    }
}
