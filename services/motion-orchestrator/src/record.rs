//! A run's audit record: the document kept in the run store's `record_json`
//! (readable with any SQL tool: plain JSON, poses as `[x, y, z, rx, ry, rz]`) and
//! its form in the API.

use crate::placement::Placement;
use crate::plan::Plan;
use pr3_grpc::time::timestamp;
use pr3_proto::v1 as pb;
use pr3_store::RunRecord;
use serde::{Deserialize, Serialize};
use ur_kinematics::TcpPose;

/// Fields a record lacks read as empty: a run ended before it got that far, or
/// was written by a version that did not have them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunDoc {
    /// W3C trace id of the run's trace.
    pub trace_id: String,
    pub measurement: Option<MeasurementDoc>,
    pub plan: Option<PlanDoc>,
    pub visits: Vec<VisitDoc>,
    /// Time outside robot motion: capture, pose, planning, checks, storage (ms).
    pub overhead_ms: f64,
    /// Time in robot motion (ms).
    pub motion_ms: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeasurementDoc {
    pub u: f64,
    pub v: f64,
    pub theta_deg: f64,
    pub score: f64,
    /// The proto name without its prefix: FOUND, NOT_FOUND, AMBIGUOUS, ...
    pub outcome: String,
    pub reason: String,
    pub model_id: String,
    pub image_sha256: String,
    /// The placement on the platform (x m, y m, α degrees), when the pose was usable.
    pub placement: Option<[f64; 3]>,
    /// D from the reference placement (angle degrees, tx m, ty m).
    pub motion: Option<[f64; 3]>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CheckDoc {
    pub check: String,
    pub passed: bool,
    pub detail: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlannedDoc {
    pub name: String,
    pub taught: [f64; 6],
    pub adapted: [f64; 6],
    pub joints: Option<[f64; 6]>,
    pub speed: f64,
    pub checks: Vec<CheckDoc>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlanDoc {
    pub viewpoints: Vec<PlannedDoc>,
    pub passed: bool,
    pub refusal: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VisitDoc {
    pub name: String,
    pub commanded: [f64; 6],
    pub reached: [f64; 6],
    pub reached_joints: [f64; 6],
    pub image_sha256: String,
    pub move_ms: f64,
    pub capture_ms: f64,
}

impl MeasurementDoc {
    pub fn with_placement(mut self, placement: &Placement) -> Self {
        let p = placement.current;
        self.placement = Some([p.x, p.y, p.alpha.to_degrees()]);
        let m = placement.motion;
        self.motion = Some([m.angle.to_degrees(), m.translation.x, m.translation.y]);
        self
    }
}

impl From<&Plan> for PlanDoc {
    fn from(plan: &Plan) -> Self {
        let viewpoints = plan
            .viewpoints
            .iter()
            .map(|v| PlannedDoc {
                name: v.name.clone(),
                taught: v.taught.0,
                adapted: v.adapted.0,
                joints: v.joints,
                speed: v.speed,
                checks: v
                    .checks
                    .iter()
                    .map(|c| CheckDoc { check: c.kind.as_str().into(), passed: c.passed, detail: c.detail.clone() })
                    .collect(),
            })
            .collect();
        Self { viewpoints, passed: plan.passed(), refusal: plan.refusal().unwrap_or_default() }
    }
}

pub fn pose(p: &[f64; 6]) -> pb::Pose {
    teach_store::convert::pose(p)
}

fn duration_ms(ms: f64) -> prost_types::Duration {
    let nanos = (ms * 1e6).round() as i64;
    prost_types::Duration { seconds: nanos.div_euclid(1_000_000_000), nanos: nanos.rem_euclid(1_000_000_000) as i32 }
}

impl From<&MeasurementDoc> for pb::Measurement {
    fn from(m: &MeasurementDoc) -> Self {
        let [x_m, y_m, alpha_deg] = m.placement.unwrap_or_default();
        pb::Measurement {
            pose: Some(pb::ImagePose { u: m.u, v: m.v, theta_deg: m.theta_deg }),
            score: m.score,
            outcome: pb::Outcome::from_str_name(&format!("OUTCOME_{}", m.outcome)).unwrap_or_default() as i32,
            reason: m.reason.clone(),
            model_id: m.model_id.clone(),
            image_sha256: m.image_sha256.clone(),
            x_m,
            y_m,
            alpha_deg,
            motion: m.motion.map(|[angle_deg, tx_m, ty_m]| pb::PlanarMotion { angle_deg, tx_m, ty_m }),
        }
    }
}

impl From<&PlanDoc> for pb::InspectionPlan {
    fn from(plan: &PlanDoc) -> Self {
        let viewpoints = plan
            .viewpoints
            .iter()
            .map(|v| pb::PlannedViewpoint {
                name: v.name.clone(),
                taught: Some(pose(&v.taught)),
                adapted: Some(pose(&v.adapted)),
                joints: v.joints.map(|q| q.to_vec()).unwrap_or_default(),
                speed: v.speed,
                checks: v
                    .checks
                    .iter()
                    .map(|c| pb::ViewpointCheck { check: c.check.clone(), passed: c.passed, detail: c.detail.clone() })
                    .collect(),
                passed: v.checks.iter().all(|c| c.passed),
            })
            .collect();
        pb::InspectionPlan { viewpoints, passed: plan.passed, refusal: plan.refusal.clone() }
    }
}

impl From<&VisitDoc> for pb::ViewpointVisit {
    fn from(v: &VisitDoc) -> Self {
        pb::ViewpointVisit {
            name: v.name.clone(),
            commanded: Some(pose(&v.commanded)),
            reached: Some(pose(&v.reached)),
            reached_joints: v.reached_joints.to_vec(),
            image_sha256: v.image_sha256.clone(),
            move_time: Some(duration_ms(v.move_ms)),
            capture_time: Some(duration_ms(v.capture_ms)),
        }
    }
}

pub fn run_state(state: pr3_store::RunState) -> pb::RunState {
    use pr3_store::RunState as S;
    match state {
        S::Running => pb::RunState::Running,
        S::Succeeded => pb::RunState::Succeeded,
        S::Refused => pb::RunState::Refused,
        S::Failed => pb::RunState::Failed,
        S::Stopped => pb::RunState::Stopped,
        S::Interrupted => pb::RunState::Interrupted,
    }
}

/// The API's view of a stored run (a record this version cannot read shows its
/// columns only, and says so in `error`).
pub fn run_to_wire(record: &RunRecord) -> pb::Run {
    let (doc, error) = match serde_json::from_str::<RunDoc>(&record.record_json) {
        Ok(doc) => (doc, record.error.clone()),
        Err(e) => (RunDoc::default(), format!("{} (the run's details do not parse: {e})", record.error)),
    };
    pb::Run {
        id: record.id.clone(),
        recipe: record.recipe.clone(),
        revision: record.revision,
        state: run_state(record.state) as i32,
        error,
        started_at: Some(timestamp(record.started_at_ms)),
        finished_at: record.finished_at_ms.map(timestamp),
        measurement: doc.measurement.as_ref().map(pb::Measurement::from),
        plan: doc.plan.as_ref().map(pb::InspectionPlan::from),
        visits: doc.visits.iter().map(pb::ViewpointVisit::from).collect(),
        overhead: Some(duration_ms(doc.overhead_ms)),
        trace_id: doc.trace_id,
    }
}

/// The distance (m) and angle (degrees) between two TCP poses.
pub fn pose_error(a: &[f64; 6], b: &[f64; 6]) -> (f64, f64) {
    let (d, angle) = TcpPose(*a).error_to(&TcpPose(*b));
    (d, angle.to_degrees())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_reads_back_into_the_api_form() {
        let doc = RunDoc {
            trace_id: "4bf92f3577b34da6a3ce929d0e0e4736".into(),
            measurement: Some(MeasurementDoc {
                u: 410.0,
                outcome: "FOUND".into(),
                placement: Some([0.01, -0.44, 12.0]),
                motion: Some([12.0, 0.1, 0.05]),
                ..Default::default()
            }),
            plan: None,
            visits: vec![VisitDoc { name: "left".into(), move_ms: 1234.5, ..Default::default() }],
            overhead_ms: 80.25,
            motion_ms: 4000.0,
        };
        let record = RunRecord {
            id: "run-1".into(),
            cell: "cell-1".into(),
            recipe: "duck".into(),
            revision: 4,
            model_id: "m".into(),
            state: pr3_store::RunState::Succeeded,
            error: String::new(),
            record_json: serde_json::to_string(&doc).unwrap(),
            started_at_ms: 1000,
            finished_at_ms: Some(2500),
        };
        let run = run_to_wire(&record);
        assert_eq!(run.state, pb::RunState::Succeeded as i32);
        let measurement = run.measurement.unwrap();
        assert_eq!(measurement.outcome, pb::Outcome::Found as i32);
        assert_eq!((measurement.alpha_deg, measurement.motion.unwrap().tx_m), (12.0, 0.1));
        let visit_time = run.visits[0].move_time.unwrap();
        assert_eq!((visit_time.seconds, visit_time.nanos), (1, 234_500_000));
        assert_eq!(run.overhead.unwrap().nanos, 80_250_000);
        let sparse = RunRecord { record_json: "{}".into(), error: "stopped".into(), ..record.clone() };
        assert_eq!(run_to_wire(&sparse).error, "stopped", "missing fields read as empty");
        let broken = RunRecord { record_json: "{".into(), error: "stopped".into(), ..record };
        assert!(run_to_wire(&broken).error.starts_with("stopped (the run's details do not parse"));
    }
}
