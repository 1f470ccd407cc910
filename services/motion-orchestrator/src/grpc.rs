//! `pr3.v1.MotionOrchestrator`: decode the request, call the cell, encode the answer.

use crate::calibrate;
use crate::cell::Cell;
use crate::error::OrchestratorError;
use crate::inspect::{self, Events};
use crate::record::{pose, run_to_wire};
use crate::teach::{self, Recording};
use pr3_proto::v1 as pb;
use pr3_proto::v1::motion_orchestrator_server::MotionOrchestrator;
use pr3_store::RunStore;
use std::sync::Arc;
use std::time::Duration;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};
use tracing::Instrument;

pub struct OrchestratorApi {
    pub cell: Arc<Cell>,
}

fn duration(
    value: Option<prost_types::Duration>,
    field: &str,
    default: Duration,
) -> Result<Duration, OrchestratorError> {
    match value {
        None => Ok(default),
        Some(d) if d.seconds == 0 && d.nanos == 0 => Ok(default),
        Some(d) => Duration::try_from(d).map_err(|_| OrchestratorError::invalid(field, "is negative")),
    }
}

fn required(text: &str, field: &str) -> Result<(), OrchestratorError> {
    if text.is_empty() {
        return Err(OrchestratorError::invalid(field, "is empty"));
    }
    Ok(())
}

type EventStream = ReceiverStream<Result<pb::InspectionEvent, Status>>;

#[tonic::async_trait]
impl MotionOrchestrator for OrchestratorApi {
    #[tracing::instrument(skip_all, fields(recipe = %request.get_ref().recipe))]
    async fn calibrate(
        &self,
        request: Request<pb::CalibrateRequest>,
    ) -> Result<Response<pb::CalibrateResponse>, Status> {
        let r = request.into_inner();
        required(&r.recipe, "recipe")?;
        let step = if r.step_m == 0.0 { 0.02 } else { r.step_m };
        let turn = if r.turn_deg == 0.0 { 8.0 } else { r.turn_deg };
        let done = calibrate::calibrate(&self.cell, &r.recipe, step, turn, r.p0_from_current_pose).await?;
        let samples = done
            .samples
            .iter()
            .map(|s| pb::CalibrationSample {
                tcp_pose: Some(pose(&s.tcp_pose.0)),
                measured: Some(pb::ImagePose { u: s.seen.u, v: s.seen.v, theta_deg: s.seen.theta_deg }),
                score: s.score,
                residual_px: s.residual_px,
            })
            .collect();
        Ok(Response::new(pb::CalibrateResponse {
            calibration: Some(teach_store::convert::calibration_to(&done.calibration)),
            samples,
            revision: done.revision.revision,
        }))
    }

    #[tracing::instrument(skip_all, fields(recipe = %request.get_ref().recipe))]
    async fn capture_at_measurement_pose(
        &self,
        request: Request<pb::CaptureAtMeasurementPoseRequest>,
    ) -> Result<Response<pb::CaptureAtMeasurementPoseResponse>, Status> {
        let r = request.into_inner();
        required(&r.recipe, "recipe")?;
        let (capture, reached) = crate::capture::at_p0(&self.cell, &r.recipe).await?;
        let image = pb::Image {
            data: capture.png,
            encoding: pb::ImageEncoding::Png as i32,
            width: capture.width,
            height: capture.height,
        };
        Ok(Response::new(pb::CaptureAtMeasurementPoseResponse { image: Some(image), tcp_pose: Some(pose(&reached.0)) }))
    }

    #[tracing::instrument(skip_all, fields(recipe = %request.get_ref().recipe))]
    async fn begin_teach(
        &self,
        request: Request<pb::BeginTeachRequest>,
    ) -> Result<Response<pb::BeginTeachResponse>, Status> {
        let r = request.into_inner();
        required(&r.recipe, "recipe")?;
        let session = teach::begin(&self.cell, &r.recipe, r.p0_from_current_pose).await?;
        Ok(Response::new(pb::BeginTeachResponse {
            session_id: session.id,
            base_revision: session.base_revision,
            reference: Some(teach_store::convert::reference_to(&session.reference)),
            outcome: session.outcome as i32,
        }))
    }

    #[tracing::instrument(skip_all, fields(session = %request.get_ref().session_id, name = %request.get_ref().name))]
    async fn record_viewpoint(
        &self,
        request: Request<pb::RecordViewpointRequest>,
    ) -> Result<Response<pb::RecordViewpointResponse>, Status> {
        let r = request.into_inner();
        required(&r.session_id, "session_id")?;
        if let Some(speed) = r.speed {
            if !(speed.is_finite() && speed > 0.0 && speed <= self.cell.limits.max_speed) {
                return Err(OrchestratorError::invalid(
                    "speed",
                    format!("{speed} m/s: the cell allows (0, {}]", self.cell.limits.max_speed),
                )
                .into());
            }
        }
        let recording = Recording {
            name: r.name,
            speed: r.speed,
            current_pose: r.current_pose,
            hold: duration(r.hold, "hold", Duration::from_millis(1500))?,
            timeout: duration(r.timeout, "timeout", Duration::from_secs(300))?,
        };
        let (viewpoint, recorded) = teach::record(&self.cell, &r.session_id, recording).await?;
        Ok(Response::new(pb::RecordViewpointResponse {
            viewpoint: Some(teach_store::convert::viewpoint_to(&viewpoint)),
            recorded,
        }))
    }

    async fn commit_teach(
        &self,
        request: Request<pb::CommitTeachRequest>,
    ) -> Result<Response<pb::CommitTeachResponse>, Status> {
        let r = request.into_inner();
        let revision = teach::commit(&self.cell, &r.session_id, &r.change).await?;
        let wire = teach_store::convert::revision_to(&revision);
        Ok(Response::new(pb::CommitTeachResponse { revision: Some(wire) }))
    }

    async fn cancel_teach(
        &self,
        request: Request<pb::CancelTeachRequest>,
    ) -> Result<Response<pb::CancelTeachResponse>, Status> {
        teach::cancel(&self.cell, &request.into_inner().session_id)?;
        Ok(Response::new(pb::CancelTeachResponse {}))
    }

    type RunInspectionStream = EventStream;

    #[tracing::instrument(skip_all, fields(recipe = %request.get_ref().recipe))]
    async fn run_inspection(
        &self,
        request: Request<pb::RunInspectionRequest>,
    ) -> Result<Response<Self::RunInspectionStream>, Status> {
        let r = request.into_inner();
        required(&r.recipe, "recipe")?;
        // What refuses the call before a run exists is answered as the call's status.
        self.cell.robot.ensure_no_fault().map_err(OrchestratorError::from)?;
        if let Some(activity) = self.cell.activity() {
            return Err(OrchestratorError::Busy(activity).into());
        }
        let recipe = self.cell.clients.recipe(&r.recipe, r.revision).await.map_err(OrchestratorError::from)?;
        let (sender, receiver) = tokio::sync::mpsc::channel(64);
        let cell = Arc::clone(&self.cell);
        // The run goes on if the caller goes away: it is recorded either way. Its
        // span is this call's child, so the whole run is the call's trace.
        let span = tracing::info_span!("inspection", recipe = %recipe.name, revision = recipe.revision);
        tokio::spawn(
            async move {
                let events = Events::new(sender.clone());
                if let Err(e) = inspect::run(&cell, recipe, events).await {
                    let _ = sender.send(Err(Status::from(e))).await;
                }
            }
            .instrument(span),
        );
        Ok(Response::new(ReceiverStream::new(receiver)))
    }

    #[tracing::instrument(skip_all, fields(recipe = %request.get_ref().recipe))]
    async fn dry_run_inspection(
        &self,
        request: Request<pb::DryRunInspectionRequest>,
    ) -> Result<Response<pb::DryRunInspectionResponse>, Status> {
        let r = request.into_inner();
        required(&r.recipe, "recipe")?;
        let recipe = self.cell.clients.recipe(&r.recipe, r.revision).await.map_err(OrchestratorError::from)?;
        let assumed = r.assumed_pose.map(|p| pr3_types::ImagePose::new(p.u, p.v, p.theta_deg));
        let dry = inspect::dry_run(&self.cell, &recipe, assumed).await?;
        Ok(Response::new(pb::DryRunInspectionResponse {
            measurement: Some(pb::Measurement::from(&dry.measurement)),
            plan: dry.plan.as_ref().map(pb::InspectionPlan::from),
            would_move: dry.refusal.is_none(),
            refusal: dry.refusal.unwrap_or_default(),
        }))
    }

    async fn get_run(&self, request: Request<pb::GetRunRequest>) -> Result<Response<pb::GetRunResponse>, Status> {
        let run = self.cell.db.run(&request.into_inner().run_id).await.map_err(OrchestratorError::from)?;
        Ok(Response::new(pb::GetRunResponse { run: Some(run_to_wire(&run)) }))
    }

    async fn list_runs(&self, request: Request<pb::ListRunsRequest>) -> Result<Response<pb::ListRunsResponse>, Status> {
        let r = request.into_inner();
        let limit = if r.limit == 0 { 50 } else { r.limit.min(1000) };
        let recipe = (!r.recipe.is_empty()).then_some(r.recipe.as_str());
        let runs = self.cell.db.list_runs(recipe, limit).await.map_err(OrchestratorError::from)?;
        Ok(Response::new(pb::ListRunsResponse { runs: runs.iter().map(run_to_wire).collect() }))
    }

    async fn get_run_image(
        &self,
        request: Request<pb::GetRunImageRequest>,
    ) -> Result<Response<pb::GetRunImageResponse>, Status> {
        let sha256 = request.into_inner().sha256;
        let images = Arc::clone(&self.cell.images);
        let data = tokio::task::spawn_blocking(move || images.blob(&sha256))
            .await
            .map_err(|e| OrchestratorError::Worker { stage: "reading an image", message: e.to_string() })?
            .map_err(OrchestratorError::from)?;
        let image = pb::Image { data, encoding: pb::ImageEncoding::Png as i32, width: 0, height: 0 };
        Ok(Response::new(pb::GetRunImageResponse { image: Some(image) }))
    }

    async fn stop(&self, _: Request<pb::StopRequest>) -> Result<Response<pb::StopResponse>, Status> {
        let stopped = self.cell.stop();
        tracing::warn!(activity = ?stopped, "stop requested");
        Ok(Response::new(pb::StopResponse { run_id: stopped.unwrap_or_default() }))
    }

    async fn get_robot_state(
        &self,
        _: Request<pb::GetRobotStateRequest>,
    ) -> Result<Response<pb::GetRobotStateResponse>, Status> {
        let s = self.cell.robot.snapshot().await;
        let session = self.cell.teach.lock().expect("teach session").as_ref().map(|s| s.id.clone());
        Ok(Response::new(pb::GetRobotStateResponse {
            connected: s.connected,
            tcp_pose: Some(pose(&s.tcp_pose.0)),
            joints: s.joints.to_vec(),
            robot_mode: s.robot_mode,
            safety_mode: s.safety_mode,
            runtime_state: s.runtime_state,
            freedrive: s.freedrive,
            speed_scaling: s.speed_scaling,
            fault: s.fault.unwrap_or_default(),
            active_run: self.cell.activity().unwrap_or_default(),
            teach_session: session.unwrap_or_default(),
        }))
    }

    async fn clear_fault(&self, _: Request<pb::ClearFaultRequest>) -> Result<Response<pb::ClearFaultResponse>, Status> {
        let cleared = self.cell.robot.clear_fault().await.map_err(OrchestratorError::from)?;
        Ok(Response::new(pb::ClearFaultResponse { cleared: cleared.unwrap_or_default() }))
    }
}
