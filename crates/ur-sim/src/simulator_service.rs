//! `pr3.v1.SimulatorService` (proto/pr3/v1/simulator.proto): the simulator's own
//! controls over gRPC, so that a scenario can be run from outside with grpcurl
//! only: place the object, read the truth, inject the faults a cell has.

use crate::camera_server::SharedScene;
use crate::scene::ObjectPose;
use crate::state::{ControllerState, SharedState};
use pr3_proto::v1::simulator_service_server::{SimulatorService, SimulatorServiceServer};
use pr3_proto::v1::{
    ClearFaultsRequest, ControllerLog, ControllerStatus, Fault, GetControllerLogRequest, GetGroundTruthRequest,
    GroundTruth, HandGuideRequest, ImagePose, InjectFaultRequest, ObjectPlacement, Pose, SetObjectPoseRequest,
    SetRemoteControlRequest, SetSpeedSliderRequest,
};
use std::sync::Arc;
use std::time::Duration;
use tonic::server::NamedService;
use tonic::{Request, Response, Status};
use ur_kinematics::{TcpPose, UR5E};

/// The service's full name, for health and reflection.
pub const NAME: &str = <SimulatorServiceServer<Simulator> as NamedService>::NAME;

/// How slow FAULT_DASHBOARD_SLOW makes the dashboard when no duration is given.
const DEFAULT_SLOW: Duration = Duration::from_millis(1000);

pub struct Simulator {
    scene: Option<SharedScene>,
    state: SharedState,
}

pub fn server(scene: Option<SharedScene>, state: SharedState) -> SimulatorServiceServer<Simulator> {
    SimulatorServiceServer::new(Simulator { scene, state })
}

fn status(s: &ControllerState) -> ControllerStatus {
    ControllerStatus {
        robot_mode: s.robot_mode.name().into(),
        safety_mode: s.safety_mode.name().into(),
        runtime_state: s.runtime_state.name().into(),
        freedrive: s.freedrive,
        speed_slider: s.speed_slider,
        program: s.program.as_ref().map(|p| p.name().to_string()).unwrap_or_default(),
        remote_control: s.remote_control,
    }
}

fn pose(p: [f64; 6]) -> Pose {
    let [x, y, z, rx, ry, rz] = p;
    Pose { x, y, z, rx, ry, rz }
}

impl Simulator {
    fn scene(&self) -> Result<&SharedScene, Status> {
        self.scene.as_ref().ok_or_else(|| {
            Status::failed_precondition("the simulator runs without a scene: start it with --scene DATASET")
        })
    }

    fn truth(&self) -> GroundTruth {
        let s = self.state.lock().expect("state lock");
        let flange = TcpPose::from_isometry(&(TcpPose(s.actual_tcp_pose).to_isometry() * s.tcp().inverse()));
        let mut truth =
            GroundTruth { tcp_pose: Some(pose(s.actual_tcp_pose)), status: Some(status(&s)), ..Default::default() };
        drop(s);
        if let Some(scene) = &self.scene {
            let t = scene.lock().expect("scene lock").ground_truth(&flange);
            truth.object =
                Some(ObjectPlacement { x_m: t.object.x, y_m: t.object.y, yaw_deg: t.object.alpha.to_degrees() });
            truth.image_pose = t.image.map(|p| ImagePose { u: p.u, v: p.v, theta_deg: p.theta_deg });
            truth.in_view = t.in_view;
        }
        truth
    }
}

#[tonic::async_trait]
impl SimulatorService for Simulator {
    async fn set_object_pose(&self, request: Request<SetObjectPoseRequest>) -> Result<Response<GroundTruth>, Status> {
        let r = request.into_inner();
        for (name, value) in [("x_m", r.x_m), ("y_m", r.y_m), ("yaw_deg", r.yaw_deg)] {
            if !value.is_finite() {
                return Err(Status::invalid_argument(format!("{name} {value}: not a finite number")));
            }
        }
        self.scene()?.lock().expect("scene lock").object =
            ObjectPose { x: r.x_m, y: r.y_m, alpha: r.yaw_deg.to_radians() };
        Ok(Response::new(self.truth()))
    }

    async fn get_ground_truth(&self, _: Request<GetGroundTruthRequest>) -> Result<Response<GroundTruth>, Status> {
        Ok(Response::new(self.truth()))
    }

    async fn inject_fault(&self, request: Request<InjectFaultRequest>) -> Result<Response<ControllerStatus>, Status> {
        let r = request.into_inner();
        let fault = Fault::try_from(r.fault)
            .map_err(|_| Status::invalid_argument(format!("fault {}: not a Fault value", r.fault)))?;
        let duration = Duration::from_millis(u64::from(r.duration_ms));
        let mut s = self.state.lock().expect("state lock");
        match fault {
            Fault::Unspecified => {
                return Err(Status::invalid_argument(
                    "fault: unspecified; name one, e.g. {\"fault\": \"FAULT_PROTECTIVE_STOP\"}",
                ))
            }
            Fault::ProtectiveStop => s.protective_stop(),
            Fault::SafeguardStop => s.safeguard_stop(),
            Fault::EmergencyStop => s.emergency_stop(),
            Fault::ProgramStop => s.stop_program("program stop (fault injection)"),
            Fault::RtdeDrop => s.drop_connections(),
            Fault::RtdeStall => {
                s.stall_stream = true;
                if !duration.is_zero() {
                    let state = Arc::clone(&self.state);
                    tokio::spawn(async move {
                        tokio::time::sleep(duration).await;
                        state.lock().expect("state lock").stall_stream = false;
                    });
                }
            }
            Fault::DashboardSlow => s.reply_delay = if duration.is_zero() { DEFAULT_SLOW } else { duration },
        }
        s.log(format!("fault injected: {}", fault.as_str_name()));
        Ok(Response::new(status(&s)))
    }

    async fn clear_faults(&self, _: Request<ClearFaultsRequest>) -> Result<Response<ControllerStatus>, Status> {
        let mut s = self.state.lock().expect("state lock");
        s.clear_faults();
        Ok(Response::new(status(&s)))
    }

    async fn hand_guide(&self, request: Request<HandGuideRequest>) -> Result<Response<ControllerStatus>, Status> {
        let p = request.into_inner().tcp_pose.ok_or_else(|| Status::invalid_argument("tcp_pose: missing"))?;
        let target = [p.x, p.y, p.z, p.rx, p.ry, p.rz];
        if target.iter().any(|x| !x.is_finite()) {
            return Err(Status::invalid_argument(format!("tcp_pose {target:?}: not finite")));
        }
        let mut s = self.state.lock().expect("state lock");
        if !s.freedrive {
            return Err(Status::failed_precondition(
                "freedrive is off: the arm does not give way to a hand (the program must call freedrive_mode())",
            ));
        }
        let flange = TcpPose(target).to_isometry() * s.tcp().inverse();
        let q = UR5E
            .inverse_nearest(&flange, &s.actual_q)
            .map_err(|e| Status::invalid_argument(format!("tcp_pose: the arm cannot be guided there: {e}")))?;
        s.set_joints(q);
        Ok(Response::new(status(&s)))
    }

    async fn set_speed_slider(
        &self,
        request: Request<SetSpeedSliderRequest>,
    ) -> Result<Response<ControllerStatus>, Status> {
        let f = request.into_inner().fraction;
        if !(0.0..=1.0).contains(&f) {
            return Err(Status::invalid_argument(format!("fraction {f}: the speed slider goes from 0 to 1")));
        }
        let mut s = self.state.lock().expect("state lock");
        s.speed_slider = f;
        Ok(Response::new(status(&s)))
    }

    async fn set_remote_control(
        &self,
        request: Request<SetRemoteControlRequest>,
    ) -> Result<Response<ControllerStatus>, Status> {
        let remote = request.into_inner().remote;
        let mut s = self.state.lock().expect("state lock");
        s.remote_control = remote;
        s.log(format!("control mode: {}", if remote { "remote" } else { "local" }));
        Ok(Response::new(status(&s)))
    }

    async fn get_controller_log(&self, _: Request<GetControllerLogRequest>) -> Result<Response<ControllerLog>, Status> {
        let lines = self.state.lock().expect("state lock").log.clone();
        Ok(Response::new(ControllerLog { lines }))
    }
}
