//! `pr3.v1.TrainingService`: each handler checks its request, calls the domain, and
//! converts the answer; errors become statuses in one place (`error.rs`).

use crate::convert;
use crate::dataset_files::DatasetFiles;
use crate::edits::{self, Annotation, Unlabeled, Upload};
use crate::error::TrainingError;
use crate::jobs::Jobs;
use crate::request::JobRequest;
use pr3_proto::v1 as pb;
use pr3_proto::v1::training_service_server::TrainingService;
use pr3_store::DatasetStore;
use pr3_types::ImagePose;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

/// How long CancelJob waits for a running job to stop at its next step.
const CANCEL_WAIT: Duration = Duration::from_secs(20);

pub struct TrainingApi {
    pub datasets: Arc<DatasetFiles>,
    pub jobs: Arc<Jobs>,
    pub db: pr3_store::Database,
}

/// An image field of a request, decoded; `field` is `image`, `mask` or `background`.
fn upload(field: &'static str, image: Option<pb::Image>) -> Result<Upload, TrainingError> {
    let data_field = match field {
        "mask" => "mask.data",
        "background" => "background.data",
        _ => "image.data",
    };
    let image = image.ok_or_else(|| TrainingError::invalid(field, "is missing"))?;
    Upload::decode(data_field, image.data)
}

fn required<'a>(field: &'static str, value: &'a str) -> Result<&'a str, TrainingError> {
    if value.is_empty() {
        return Err(TrainingError::invalid(field, "is empty"));
    }
    Ok(value)
}

type JobStream = Pin<Box<dyn Stream<Item = Result<pb::Job, Status>> + Send>>;

#[tonic::async_trait]
impl TrainingService for TrainingApi {
    async fn create_dataset(
        &self,
        request: Request<pb::CreateDatasetRequest>,
    ) -> Result<Response<pb::DatasetRevision>, Status> {
        let revision = self.datasets.create(&request.into_inner().name).await?;
        Ok(Response::new(convert::revision(&revision)))
    }

    async fn get_dataset(
        &self,
        request: Request<pb::GetDatasetRequest>,
    ) -> Result<Response<pb::DatasetRevision>, Status> {
        let request = request.into_inner();
        let revision = (request.revision > 0).then_some(request.revision);
        let (record, _) = self.datasets.revision(required("dataset", &request.dataset)?, revision).await?;
        Ok(Response::new(convert::revision(&record)))
    }

    async fn list_datasets(
        &self,
        _: Request<pb::ListDatasetsRequest>,
    ) -> Result<Response<pb::ListDatasetsResponse>, Status> {
        let all = self.db.list_datasets().await.map_err(TrainingError::from)?;
        Ok(Response::new(pb::ListDatasetsResponse { datasets: all.iter().map(convert::revision).collect() }))
    }

    async fn set_annotation(
        &self,
        request: Request<pb::SetAnnotationRequest>,
    ) -> Result<Response<pb::DatasetRevision>, Status> {
        let request = request.into_inner();
        let dataset = required("dataset", &request.dataset)?.to_owned();
        let label =
            request.label.ok_or_else(|| TrainingError::invalid("label", "is missing: the object's u, v, theta_deg"))?;
        let annotation = Annotation {
            image: upload("image", request.image)?,
            label: ImagePose::new(label.u, label.v, label.theta_deg),
            keypoints: request.keypoints.iter().map(|k| [k.u, k.v]).collect(),
            mask: request.mask.map(|m| upload("mask", Some(m))).transpose()?,
            background: request.background.map(|b| upload("background", Some(b))).transpose()?,
        };
        let revision = self.datasets.change(&dataset, edits::set_annotation(annotation)).await?;
        Ok(Response::new(convert::revision(&revision)))
    }

    async fn set_background(
        &self,
        request: Request<pb::SetBackgroundRequest>,
    ) -> Result<Response<pb::DatasetRevision>, Status> {
        let request = request.into_inner();
        let dataset = required("dataset", &request.dataset)?.to_owned();
        let background = upload("image", request.image)?;
        let revision = self.datasets.change(&dataset, edits::set_background(background)).await?;
        Ok(Response::new(convert::revision(&revision)))
    }

    async fn set_facts(&self, request: Request<pb::SetFactsRequest>) -> Result<Response<pb::DatasetRevision>, Status> {
        let request = request.into_inner();
        let dataset = required("dataset", &request.dataset)?.to_owned();
        let facts =
            request.facts.ok_or_else(|| TrainingError::invalid("facts", "is missing: dataset.json's content"))?;
        let revision = self.datasets.change(&dataset, edits::set_facts(convert::struct_to_json(facts))).await?;
        Ok(Response::new(convert::revision(&revision)))
    }

    async fn add_unlabeled_images(
        &self,
        request: Request<Streaming<pb::AddUnlabeledImageRequest>>,
    ) -> Result<Response<pb::DatasetRevision>, Status> {
        let mut stream = request.into_inner();
        let mut dataset = String::new();
        let mut images = Vec::new();
        while let Some(message) = stream.next().await {
            let message = message?;
            if dataset.is_empty() {
                dataset = required("dataset", &message.dataset)?.to_owned();
            } else if !message.dataset.is_empty() && message.dataset != dataset {
                let reason = format!(
                    "{:?} in message {}, but the stream began with {dataset:?}",
                    message.dataset,
                    images.len() + 1
                );
                return Err(TrainingError::invalid("dataset", reason).into());
            }
            let n = images.len() + 1;
            let upload = upload("image", message.image).map_err(|e| match e {
                TrainingError::InvalidField { field, reason } => {
                    TrainingError::InvalidField { field, reason: format!("message {n}: {reason}") }
                }
                other => other,
            })?;
            let file_name = edits::unlabeled_name(&message.file_name, &upload)?;
            images.push(Unlabeled { file_name, image: upload });
        }
        if dataset.is_empty() {
            return Err(TrainingError::invalid("dataset", "the stream held no message").into());
        }
        let revision = self.datasets.change(&dataset, edits::add_unlabeled(images)).await?;
        Ok(Response::new(convert::revision(&revision)))
    }

    async fn submit_job(&self, request: Request<pb::SubmitJobRequest>) -> Result<Response<pb::Job>, Status> {
        let request = request.into_inner();
        let dataset = required("dataset", &request.dataset)?.to_owned();
        let model_name = if request.model_name.is_empty() { dataset.clone() } else { request.model_name };
        let job = JobRequest {
            dataset,
            revision: request.revision,
            model_name,
            options: convert::options_from(request.options),
        };
        let key = (!request.idempotency_key.is_empty()).then_some(request.idempotency_key);
        let record = self.jobs.submit(job, key).await?;
        Ok(Response::new(convert::job(&record)))
    }

    async fn get_job(&self, request: Request<pb::GetJobRequest>) -> Result<Response<pb::Job>, Status> {
        let record = self.jobs.get(required("job_id", &request.into_inner().job_id)?).await?;
        Ok(Response::new(convert::job(&record)))
    }

    async fn list_jobs(&self, request: Request<pb::ListJobsRequest>) -> Result<Response<pb::ListJobsResponse>, Status> {
        let request = request.into_inner();
        let dataset = (!request.dataset.is_empty()).then_some(request.dataset.as_str());
        let jobs = self.jobs.list(dataset).await?;
        Ok(Response::new(pb::ListJobsResponse { jobs: jobs.iter().map(convert::job).collect() }))
    }

    type WatchJobStream = JobStream;

    async fn watch_job(&self, request: Request<pb::WatchJobRequest>) -> Result<Response<Self::WatchJobStream>, Status> {
        let id = required("job_id", &request.into_inner().job_id)?.to_owned();
        let mut updates = self.jobs.watch(&id).await?;
        let mut stopping = self.jobs.stopping();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        tokio::spawn(async move {
            loop {
                let job = updates.borrow_and_update().clone();
                let ended = job.state.is_final();
                if tx.send(Ok(convert::job(&job))).await.is_err() || ended {
                    break;
                }
                tokio::select! {
                    changed = updates.changed() => if changed.is_err() { break },
                    () = async { drop(stopping.wait_for(|s| *s).await) } => {
                        let _ = tx.send(Err(Status::unavailable("the training service is stopping; watch again after it restarts"))).await;
                        break;
                    }
                    () = tx.closed() => break,
                }
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn cancel_job(&self, request: Request<pb::CancelJobRequest>) -> Result<Response<pb::Job>, Status> {
        let record = self.jobs.cancel(required("job_id", &request.into_inner().job_id)?, CANCEL_WAIT).await?;
        Ok(Response::new(convert::job(&record)))
    }

    async fn resume_job(&self, request: Request<pb::ResumeJobRequest>) -> Result<Response<pb::Job>, Status> {
        let record = self.jobs.resume(required("job_id", &request.into_inner().job_id)?).await?;
        Ok(Response::new(convert::job(&record)))
    }
}
