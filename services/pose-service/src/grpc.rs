//! `pr3.v1.PoseService`: decode the request, call the pipeline, encode the answer.

use crate::error::PoseError;
use crate::pipeline::{Pipeline, PoseRequest};
use crate::serving::Models;
use pr3_grpc::Deadline;
use pr3_proto::v1 as proto;
use pr3_proto::v1::pose_service_server::PoseService;
use std::sync::Arc;
use tonic::{Request, Response, Status};

pub struct PoseApi {
    models: Arc<Models>,
    pipeline: Arc<Pipeline>,
}

impl PoseApi {
    pub fn new(models: Arc<Models>, pipeline: Arc<Pipeline>) -> Self {
        Self { models, pipeline }
    }
}

#[tonic::async_trait]
impl PoseService for PoseApi {
    #[tracing::instrument(skip_all, fields(model = %request.get_ref().model))]
    async fn estimate_pose(
        &self,
        request: Request<proto::EstimatePoseRequest>,
    ) -> Result<Response<proto::EstimatePoseResponse>, Status> {
        let deadline = Deadline::of(&request);
        let request = request.into_inner();
        if request.model.is_empty() {
            return Err(
                PoseError::InvalidField { field: "model", reason: "is empty: name a served model".into() }.into()
            );
        }
        let model = self.models.resolve(&request.model).await?;
        let request = PoseRequest::try_from(request)?;
        let answer = self.pipeline.estimate(model, request, deadline).await?;
        tracing::debug!(outcome = ?answer.outcome, batch = answer.batch_size, elapsed = ?answer.elapsed, "estimated");
        Ok(Response::new(answer.into()))
    }

    async fn list_served_models(
        &self,
        _: Request<proto::ListServedModelsRequest>,
    ) -> Result<Response<proto::ListServedModelsResponse>, Status> {
        let models = self.models.table.list().iter().map(|m| proto::ServedModel::from(m.as_ref())).collect();
        Ok(Response::new(proto::ListServedModelsResponse { models }))
    }
}
