//! The services an orchestrator calls: the camera, the pose service and the teach
//! store, each over a lazily connected channel (the orchestrator starts before
//! them and rides out their restarts: every call connects anew if it must), each
//! call under the orchestrator's own deadline.

use crate::placement::Measured;
use pr3_proto::v1 as pb;
use pr3_proto::v1::camera_service_client::CameraServiceClient;
use pr3_proto::v1::pose_service_client::PoseServiceClient;
use pr3_proto::v1::teach_store_client::TeachStoreClient;
use pr3_store::{Recipe, RecipeRevision};
use pr3_types::ImagePose;
use std::time::Duration;
use tonic::transport::{Channel, Endpoint};

/// A call to another service that failed: which service, and its status.
#[derive(Debug, thiserror::Error)]
#[error("{service}: {}: {}", status.code(), status.message())]
pub struct ServiceError {
    pub service: &'static str,
    pub status: tonic::Status,
}

/// Where the other services are.
#[derive(Clone, Debug, PartialEq)]
pub struct Endpoints {
    /// `http://HOST:PORT` of each.
    pub camera: String,
    pub pose_service: String,
    pub teach_store: String,
    /// Deadline of one call.
    pub timeout: Duration,
}

/// One captured image.
#[derive(Clone, Debug)]
pub struct Capture {
    pub png: Vec<u8>,
    pub width: u32,
    pub height: u32,
}

/// The pose service's answer, with the model it came from.
#[derive(Clone, Debug)]
pub struct Estimate {
    pub measured: Measured,
    /// `sha256:...` and `name@version`.
    pub model_id: String,
}

#[derive(Clone)]
pub struct Clients {
    camera: CameraServiceClient<Channel>,
    pose: PoseServiceClient<Channel>,
    teach: TeachStoreClient<Channel>,
    timeout: Duration,
}

fn channel(url: &str, what: &str, timeout: Duration) -> Result<Channel, String> {
    let endpoint = Endpoint::from_shared(url.to_owned())
        .map_err(|e| format!("{what} {url:?} is not a URL ({e}): expected http://HOST:PORT"))?
        .connect_timeout(timeout.min(Duration::from_secs(5)))
        .timeout(timeout);
    Ok(endpoint.connect_lazy())
}

impl Clients {
    /// Lazily connected clients (no connection is made here).
    pub fn new(endpoints: &Endpoints) -> Result<Self, String> {
        let t = endpoints.timeout;
        let max = pr3_grpc::MAX_MESSAGE_BYTES;
        Ok(Self {
            camera: CameraServiceClient::new(channel(&endpoints.camera, "--camera", t)?).max_decoding_message_size(max),
            pose: PoseServiceClient::new(channel(&endpoints.pose_service, "--pose-service", t)?)
                .max_encoding_message_size(max),
            teach: TeachStoreClient::new(channel(&endpoints.teach_store, "--teach-store", t)?)
                .max_encoding_message_size(max)
                .max_decoding_message_size(max),
            timeout: t,
        })
    }

    /// A request under the orchestrator's deadline.
    fn request<T>(&self, message: T) -> tonic::Request<T> {
        let mut request = tonic::Request::new(message);
        request.set_timeout(self.timeout);
        // One inspection is one trace: the pose service and the teach store join it.
        pr3_grpc::trace::inject(request.metadata_mut());
        request
    }

    /// One PNG image from the camera.
    pub async fn capture(&self) -> Result<Capture, ServiceError> {
        let error = |status| ServiceError { service: "camera", status };
        let request = pb::CaptureRequest { encoding: pb::ImageEncoding::Png as i32, jpeg_quality: 0 };
        let image = self.camera.clone().capture(self.request(request)).await.map_err(error)?.into_inner().image;
        let image = image.ok_or_else(|| error(tonic::Status::data_loss("the camera answered without an image")))?;
        Ok(Capture { png: image.data, width: image.width, height: image.height })
    }

    /// The object's pose in `png` by `model`.
    pub async fn estimate(&self, model: &str, png: &[u8]) -> Result<Estimate, ServiceError> {
        let error = |status| ServiceError { service: "pose service", status };
        let request = pb::EstimatePoseRequest {
            model: model.into(),
            image: Some(pb::Image { data: png.to_vec(), encoding: pb::ImageEncoding::Png as i32, width: 0, height: 0 }),
            window: None,
        };
        let answer = self.pose.clone().estimate_pose(self.request(request)).await.map_err(error)?.into_inner();
        let pose = answer.pose.unwrap_or_default();
        let model = answer.model.unwrap_or_default();
        Ok(Estimate {
            measured: Measured {
                pose: ImagePose::new(pose.u, pose.v, pose.theta_deg),
                score: answer.score,
                outcome: pb::Outcome::try_from(answer.outcome).unwrap_or(pb::Outcome::Unspecified),
                reason: answer.reason,
            },
            model_id: format!("{} {}@{}", model.id, model.name, model.version),
        })
    }

    /// The rotational symmetry order of the object `model` names (1 when the pose
    /// service does not say).
    pub async fn symmetry_order(&self, model: &str) -> Result<u32, ServiceError> {
        let error = |status| ServiceError { service: "pose service", status };
        let served = self.pose.clone().list_served_models(self.request(pb::ListServedModelsRequest {})).await;
        let name = model.split('@').next().unwrap_or(model);
        let order = served
            .map_err(error)?
            .into_inner()
            .models
            .into_iter()
            .find(|m| m.model.as_ref().is_some_and(|r| r.name == name))
            .map_or(1, |m| m.symmetry_order.max(1));
        Ok(order)
    }

    fn teach_error(status: tonic::Status) -> ServiceError {
        ServiceError { service: "teach store", status }
    }

    /// A recipe revision (the latest when `revision` is 0).
    pub async fn recipe(&self, name: &str, revision: u32) -> Result<RecipeRevision, ServiceError> {
        let request = pb::GetRecipeRequest { name: name.into(), revision };
        let answer = self.teach.clone().get_recipe(self.request(request)).await.map_err(Self::teach_error)?;
        let revision = answer.into_inner().revision.unwrap_or_default();
        from_wire(revision)
    }

    /// Stores `png` in the teach store; returns its SHA-256.
    pub async fn put_image(&self, png: &[u8]) -> Result<String, ServiceError> {
        let image = pb::Image { data: png.to_vec(), ..Default::default() };
        let request = pb::PutImageRequest { image: Some(image) };
        let answer = self.teach.clone().put_image(self.request(request)).await.map_err(Self::teach_error)?;
        Ok(answer.into_inner().sha256)
    }

    /// Writes the `fields` of `recipe` as the revision after `expected`.
    pub async fn update_recipe(
        &self,
        name: &str,
        expected: u32,
        recipe: &Recipe,
        fields: &[&str],
        change: &str,
    ) -> Result<RecipeRevision, ServiceError> {
        let request = pb::UpdateRecipeRequest {
            name: name.into(),
            expected_revision: expected,
            recipe: Some(teach_store::convert::recipe_to(recipe)),
            update_mask: Some(prost_types::FieldMask { paths: fields.iter().map(|f| f.to_string()).collect() }),
            change: change.into(),
        };
        let answer = self.teach.clone().update_recipe(self.request(request)).await.map_err(Self::teach_error)?;
        from_wire(answer.into_inner().revision.unwrap_or_default())
    }
}

fn from_wire(revision: pb::RecipeRevision) -> Result<RecipeRevision, ServiceError> {
    let recipe = revision.recipe.as_ref().map(|r| teach_store::convert::recipe_from(r, "recipe")).transpose();
    let recipe =
        recipe.map_err(|e| ServiceError { service: "teach store", status: tonic::Status::data_loss(e.to_string()) })?;
    Ok(RecipeRevision {
        name: revision.name,
        revision: revision.revision,
        change: revision.change,
        recipe: recipe.unwrap_or_default(),
        created_at_ms: revision.created_at.as_ref().map(pr3_grpc::time::millis).unwrap_or_default(),
    })
}
