//! The cell driven as an integrator drives it, over gRPC only: the operator's
//! start of a shift (power on, brakes off: the dashboard), a recipe with its
//! measurement viewpoint P0, training images captured at P0 and a model trained
//! from them by the training service, calibration, teaching by hand-guiding (in
//! the simulator, `SimulatorService/HandGuide` plays the person's hand) and
//! inspections; the simulator's ground truth is read for scoring only.

use crate::stack::{until, Stack, StackOptions};
use anyhow::{anyhow, bail, Context, Result};
use pr3_proto::v1 as pb;
use pr3_proto::v1::motion_orchestrator_client::MotionOrchestratorClient;
use pr3_proto::v1::simulator_service_client::SimulatorServiceClient;
use pr3_proto::v1::teach_store_client::TeachStoreClient;
use pr3_proto::v1::training_service_client::TrainingServiceClient;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tonic::transport::Channel;
use ur_kinematics::{TcpPose, UR5E};

/// Where the driver says what it is doing (a library never prints).
pub type Progress = Arc<dyn Fn(&str) + Send + Sync>;

/// Images up to this size travel in one message (a 896x600 PNG is about 1 MB).
const MAX_MESSAGE: usize = 64 << 20;

pub struct Cell {
    pub stack: Stack,
    pub orchestrator: MotionOrchestratorClient<Channel>,
    pub teach: TeachStoreClient<Channel>,
    pub training: TrainingServiceClient<Channel>,
    pub sim: SimulatorServiceClient<Channel>,
    pub progress: Progress,
}

async fn channel(url: &str) -> Result<Channel> {
    let endpoint = tonic::transport::Endpoint::from_shared(url.to_owned())?;
    until(&format!("{url} answers"), Duration::from_secs(60), || {
        let endpoint = endpoint.clone();
        async move { Ok(endpoint.connect().await?) }
    })
    .await
}

pub fn wire(p: &TcpPose) -> pb::Pose {
    let [x, y, z, rx, ry, rz] = p.0;
    pb::Pose { x, y, z, rx, ry, rz }
}

pub fn tcp(p: &pb::Pose) -> TcpPose {
    TcpPose([p.x, p.y, p.z, p.rx, p.ry, p.rz])
}

/// How long a gRPC `Duration` field says.
pub fn seconds(d: Option<&prost_types::Duration>) -> f64 {
    d.map_or(0.0, |d| d.seconds as f64 + f64::from(d.nanos) * 1e-9)
}

impl Cell {
    /// Starts the processes and connects to each.
    pub async fn start(options: &StackOptions, progress: Progress) -> Result<Self> {
        progress(&format!(
            "starting the simulator (robot at {}, scene {}) and the four services; logs in {}",
            options.robot_host,
            options.scene.display(),
            options.state_dir.join("logs").display()
        ));
        let stack = Stack::start(options)?;
        let orchestrator = MotionOrchestratorClient::new(channel(&stack.orchestrator.url()).await?)
            .max_decoding_message_size(MAX_MESSAGE);
        let teach = TeachStoreClient::new(channel(&stack.teach_store.url()).await?)
            .max_decoding_message_size(MAX_MESSAGE)
            .max_encoding_message_size(MAX_MESSAGE);
        let training =
            TrainingServiceClient::new(channel(&stack.training.url()).await?).max_encoding_message_size(MAX_MESSAGE);
        let sim = SimulatorServiceClient::new(channel(&stack.sim.url()).await?);
        progress(&format!(
            "up: orchestrator {}, teach store {}, training service {}, pose service {}, camera {}",
            stack.orchestrator.addr, stack.teach_store.addr, stack.training.addr, stack.pose.addr, stack.sim.addr
        ));
        Ok(Self { stack, orchestrator, teach, training, sim, progress })
    }

    pub fn say(&self, text: &str) {
        (self.progress)(text)
    }

    /// The operator's start of a shift: power on, wait for IDLE, release the brakes.
    pub async fn power_on(&self) -> Result<()> {
        let address = format!("{}:{}", self.stack.options.robot_host, ur_dashboard::DEFAULT_PORT);
        let mut dashboard = until("the dashboard answers", Duration::from_secs(30), || {
            let address = address.clone();
            async move { Ok(ur_dashboard::DashboardClient::connect(&address, Duration::from_secs(2)).await?) }
        })
        .await?;
        self.say(&format!("dashboard {address}: power on, brake release"));
        dashboard.power_on().await?;
        for _ in 0..300 {
            if dashboard.robot_mode().await? == ur_rtde::modes::RobotMode::Idle {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        dashboard.brake_release().await?;
        let mode = dashboard.robot_mode().await?;
        if mode != ur_rtde::modes::RobotMode::Running {
            bail!("the arm is {mode:?} after brake release, not RUNNING");
        }
        Ok(())
    }

    /// The simulator's ground truth now.
    pub async fn truth(&self) -> Result<pb::GroundTruth> {
        Ok(self.sim.clone().get_ground_truth(pb::GetGroundTruthRequest {}).await?.into_inner())
    }

    /// Puts the object at `placement` on the platform (metres, degrees).
    pub async fn place(&self, placement: &pb::ObjectPlacement) -> Result<()> {
        let request = pb::SetObjectPoseRequest { x_m: placement.x_m, y_m: placement.y_m, yaw_deg: placement.yaw_deg };
        self.sim.clone().set_object_pose(request).await?;
        Ok(())
    }

    /// A new recipe: P0 (TCP pose and the joints of the arm's configuration there),
    /// the model that will measure, the minimum score and the placement window.
    pub async fn create_recipe(
        &self,
        name: &str,
        object: &str,
        p0: &TcpPose,
        model: &str,
        window: pb::PlatformWindow,
    ) -> Result<u32> {
        let state = self.orchestrator.clone().get_robot_state(pb::GetRobotStateRequest {}).await?.into_inner();
        let here: [f64; 6] = state
            .joints
            .as_slice()
            .try_into()
            .map_err(|_| anyhow!("the robot state has {} joints: is the robot connected?", state.joints.len()))?;
        let joints = UR5E.inverse_nearest(&p0.to_isometry(), &here).map_err(|e| anyhow!("P0 {:?}: {e}", p0.0))?;
        let recipe = pb::Recipe {
            object: object.into(),
            model: model.into(),
            min_score: 0.5,
            window: Some(window),
            measurement: Some(pb::Viewpoint {
                name: "P0".into(),
                tcp_pose: Some(wire(p0)),
                joints: joints.to_vec(),
                ..Default::default()
            }),
            ..Default::default()
        };
        let request = pb::CreateRecipeRequest { name: name.into(), recipe: Some(recipe), change: "created".into() };
        let created = self.teach.clone().create_recipe(request).await.context("CreateRecipe")?.into_inner();
        Ok(created.revision.map_or(0, |r| r.revision))
    }

    /// One image at the recipe's P0 (PNG bytes).
    pub async fn capture_at_p0(&self, recipe: &str) -> Result<Vec<u8>> {
        let request = pb::CaptureAtMeasurementPoseRequest { recipe: recipe.into() };
        let answer = self.orchestrator.clone().capture_at_measurement_pose(request).await?.into_inner();
        Ok(answer.image.ok_or_else(|| anyhow!("CaptureAtMeasurementPose answered without an image"))?.data)
    }

    /// Calibrates the recipe's camera model at P0 with the object lying still.
    pub async fn calibrate(&self, recipe: &str) -> Result<pb::CalibrateResponse> {
        let request = pb::CalibrateRequest { recipe: recipe.into(), ..Default::default() };
        Ok(self.orchestrator.clone().calibrate(request).await.context("Calibrate")?.into_inner())
    }

    /// Teaches `viewpoints` by hand-guiding, one after the other, and commits them
    /// as one recipe revision.
    pub async fn teach(&self, recipe: &str, viewpoints: &[(String, TcpPose)]) -> Result<Taught> {
        let begun = pb::BeginTeachRequest { recipe: recipe.into(), p0_from_current_pose: false };
        let begun = self.orchestrator.clone().begin_teach(begun).await.context("BeginTeach")?.into_inner();
        let object = self.truth().await?.object.ok_or_else(|| anyhow!("the simulator has no scene"))?;
        let mut recorded = Vec::new();
        for (name, pose) in viewpoints {
            self.say(&format!("  hand-guiding the arm to viewpoint {name:?} and holding it still"));
            recorded.push(self.hand_guide(&begun.session_id, name, pose).await?);
        }
        let commit = pb::CommitTeachRequest { session_id: begun.session_id, change: String::new() };
        let committed = self.orchestrator.clone().commit_teach(commit).await.context("CommitTeach")?.into_inner();
        let revision = committed.revision.ok_or_else(|| anyhow!("CommitTeach answered without a revision"))?;
        Ok(Taught { revision, reference: begun.reference.unwrap_or_default(), object, viewpoints: recorded })
    }

    /// RecordViewpoint turns freedrive on and waits for the arm to be held still;
    /// the "hand" moves the arm once freedrive is on.
    async fn hand_guide(&self, session: &str, name: &str, pose: &TcpPose) -> Result<pb::Viewpoint> {
        let mut orchestrator = self.orchestrator.clone();
        let request = pb::RecordViewpointRequest {
            session_id: session.into(),
            name: name.into(),
            hold: Some(prost_types::Duration { seconds: 0, nanos: 300_000_000 }),
            timeout: Some(prost_types::Duration { seconds: 30, nanos: 0 }),
            ..Default::default()
        };
        let recording = tokio::spawn(async move { orchestrator.record_viewpoint(request).await });
        until("freedrive is on", Duration::from_secs(20), || async {
            let status = self.truth().await?.status.unwrap_or_default();
            if status.freedrive {
                Ok(())
            } else {
                Err(anyhow!("freedrive is off"))
            }
        })
        .await?;
        self.sim.clone().hand_guide(pb::HandGuideRequest { tcp_pose: Some(wire(pose)) }).await?;
        let recorded = recording.await?.with_context(|| format!("RecordViewpoint {name}"))?.into_inner();
        recorded.viewpoint.ok_or_else(|| anyhow!("RecordViewpoint answered without a viewpoint"))
    }

    /// Runs one inspection, passing every event to `seen` as it comes.
    pub async fn inspect(&self, recipe: &str, mut seen: impl FnMut(&pb::InspectionEvent)) -> Result<pb::Run> {
        let request = pb::RunInspectionRequest { recipe: recipe.into(), revision: 0 };
        let mut stream = self.orchestrator.clone().run_inspection(request).await.context("RunInspection")?.into_inner();
        let mut last = None;
        while let Some(event) = stream.message().await? {
            seen(&event);
            last = Some(event);
        }
        match last.and_then(|e| e.event) {
            Some(pb::inspection_event::Event::Ended(run)) => Ok(run),
            other => bail!("the inspection stream ended without the run's record (last: {other:?})"),
        }
    }

    /// An image a run captured.
    pub async fn run_image(&self, sha256: &str) -> Result<Vec<u8>> {
        let request = pb::GetRunImageRequest { sha256: sha256.into() };
        let image = self.orchestrator.clone().get_run_image(request).await?.into_inner().image;
        Ok(image.ok_or_else(|| anyhow!("GetRunImage answered without an image"))?.data)
    }

    /// An image a teach session stored in the teach store.
    pub async fn teach_image(&self, sha256: &str) -> Result<Vec<u8>> {
        let image = self.teach.clone().get_image(pb::GetImageRequest { sha256: sha256.into() }).await?.into_inner();
        Ok(image.image.ok_or_else(|| anyhow!("GetImage answered without an image"))?.data)
    }
}

/// What a teach session left: the committed revision, the reference pose, where
/// the object lay (ground truth) and the recorded viewpoints.
#[derive(Clone, Debug)]
pub struct Taught {
    pub revision: pb::RecipeRevision,
    pub reference: pb::ReferencePose,
    pub object: pb::ObjectPlacement,
    pub viewpoints: Vec<pb::Viewpoint>,
}

/// The bundled data set's annotated view, label, mask and facts (dataset.json).
pub struct Sample {
    pub image_png: Vec<u8>,
    pub mask_png: Vec<u8>,
    pub label: pb::ImagePose,
    pub keypoints: Vec<pb::Keypoint>,
    pub facts: serde_json::Value,
}

impl Sample {
    pub fn read(folder: &Path) -> Result<Self> {
        let read = |p: &str| std::fs::read(folder.join(p)).with_context(|| folder.join(p).display().to_string());
        let json = |p: &str| -> Result<serde_json::Value> {
            serde_json::from_slice(&read(p)?).with_context(|| format!("{}: not JSON", folder.join(p).display()))
        };
        let label = json("annotated/label.json")?;
        let number = |key: &str| label[key].as_f64().ok_or_else(|| anyhow!("annotated/label.json: no number {key}"));
        let keypoints = label["keypoints"]
            .as_array()
            .map(|points| {
                points.iter().filter_map(|p| Some(pb::Keypoint { u: p[0].as_f64()?, v: p[1].as_f64()? })).collect()
            })
            .unwrap_or_default();
        Ok(Self {
            image_png: read("annotated/image.png")?,
            mask_png: read("annotated/mask.png")?,
            label: pb::ImagePose { u: number("u")?, v: number("v")?, theta_deg: number("theta_deg")? },
            keypoints,
            facts: json("dataset.json")?,
        })
    }
}

/// A JSON value as a `google.protobuf.Value`.
pub fn proto_value(value: &serde_json::Value) -> prost_types::Value {
    use prost_types::value::Kind;
    let kind = match value {
        serde_json::Value::Null => Kind::NullValue(0),
        serde_json::Value::Bool(b) => Kind::BoolValue(*b),
        serde_json::Value::Number(n) => Kind::NumberValue(n.as_f64().unwrap_or(f64::NAN)),
        serde_json::Value::String(s) => Kind::StringValue(s.clone()),
        serde_json::Value::Array(items) => {
            Kind::ListValue(prost_types::ListValue { values: items.iter().map(proto_value).collect() })
        }
        serde_json::Value::Object(map) => Kind::StructValue(proto_struct(map)),
    };
    prost_types::Value { kind: Some(kind) }
}

pub fn proto_struct(map: &serde_json::Map<String, serde_json::Value>) -> prost_types::Struct {
    prost_types::Struct { fields: map.iter().map(|(k, v)| (k.clone(), proto_value(v))).collect() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost_types::value::Kind;

    #[test]
    fn facts_keep_their_structure_as_a_protobuf_struct() {
        let facts = serde_json::json!({"name": "duck", "symmetry_order": 1, "camera": {"fx": 2400.0},
            "keypoints": [{"name": "beak_tip", "object_frame_m": [0.04, 0.0, 0.06]}], "flat": true, "none": null});
        let s = proto_struct(facts.as_object().unwrap());
        assert_eq!(s.fields["name"].kind, Some(Kind::StringValue("duck".into())));
        assert_eq!(s.fields["symmetry_order"].kind, Some(Kind::NumberValue(1.0)));
        assert_eq!(s.fields["flat"].kind, Some(Kind::BoolValue(true)));
        assert_eq!(s.fields["none"].kind, Some(Kind::NullValue(0)));
        let Some(Kind::StructValue(camera)) = &s.fields["camera"].kind else { panic!("{s:?}") };
        assert_eq!(camera.fields["fx"].kind, Some(Kind::NumberValue(2400.0)));
        let Some(Kind::ListValue(points)) = &s.fields["keypoints"].kind else { panic!("{s:?}") };
        let Some(Kind::StructValue(first)) = &points.values[0].kind else { panic!("{points:?}") };
        let Some(Kind::ListValue(xyz)) = &first.fields["object_frame_m"].kind else { panic!("{first:?}") };
        assert_eq!(xyz.values.len(), 3);
    }
}
