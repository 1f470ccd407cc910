//! Shared set-up of the training service's tests: a toy data set, a server on an
//! ephemeral port, and the client calls that upload a data set folder.
#![allow(dead_code)] // each test file uses its own part

use pr3_proto::v1 as pb;
use pr3_proto::v1::training_service_client::TrainingServiceClient;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::sync::oneshot;
use tonic::transport::Channel;

/// A toy data set (192x128, 4 unlabeled images) in a temporary folder.
pub fn toy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("toy");
    pr3_synth::toy::write_toy_dataset(&data, 4, 0, 9).unwrap();
    (dir, data)
}

/// Options that train the toy in seconds: one short epoch, no fine-tuning, no
/// heading stage.
pub fn quick_options(seed: u64) -> pb::TrainingOptions {
    pb::TrainingOptions {
        preset: "quick".into(),
        seed,
        epochs: 1,
        samples_per_epoch: 16,
        val_samples: 8,
        parallax_images: 4,
        no_ssf: true,
        no_heading: true,
        ..Default::default()
    }
}

/// Options that train long enough to be stopped mid-way.
pub fn long_options() -> pb::TrainingOptions {
    pb::TrainingOptions { epochs: 50, samples_per_epoch: 800, ..quick_options(1) }
}

/// A running in-process server; `stop` drains it.
pub struct Running {
    pub addr: SocketAddr,
    pub stop: oneshot::Sender<()>,
    pub task: tokio::task::JoinHandle<Result<(), training_service::TrainingError>>,
}

impl Running {
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    pub async fn client(&self) -> TrainingServiceClient<Channel> {
        TrainingServiceClient::connect(self.url()).await.unwrap()
    }

    /// Stops the server and returns how `serve` ended.
    pub async fn stop(self) -> Result<(), training_service::TrainingError> {
        let _ = self.stop.send(());
        tokio::time::timeout(Duration::from_secs(60), self.task).await.expect("drains in time").unwrap()
    }
}

/// Serves `config` on 127.0.0.1 and an ephemeral port.
pub async fn spawn(config: training_service::Config) -> Running {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(training_service::serve(config, listener, async {
        let _ = stopped.await;
    }));
    wait_until_serving(&format!("http://{addr}")).await;
    Running { addr, stop, task }
}

/// Waits for health to say SERVING.
pub async fn wait_until_serving(url: &str) {
    use tonic_health::pb::{health_check_response::ServingStatus, health_client::HealthClient, HealthCheckRequest};
    for _ in 0..600 {
        let connected = tonic::transport::Endpoint::from_shared(url.to_owned()).unwrap().connect().await;
        if let Ok(mut health) = connected.map(HealthClient::new) {
            let asked = health.check(HealthCheckRequest { service: String::new() }).await;
            if asked.is_ok_and(|r| r.into_inner().status == ServingStatus::Serving as i32) {
                return;
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("{url} never reported SERVING");
}

pub fn image(path: &Path) -> Option<pb::Image> {
    Some(pb::Image { data: std::fs::read(path).unwrap(), ..Default::default() })
}

/// Uploads the data set folder `dir` as `name`, the way an integrator would: facts,
/// background, annotation with its mask, unlabeled images in one stream. Returns
/// the last revision.
pub async fn upload(client: &mut TrainingServiceClient<Channel>, name: &str, dir: &Path) -> pb::DatasetRevision {
    client.create_dataset(pb::CreateDatasetRequest { name: name.into() }).await.unwrap();
    let facts: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("dataset.json")).unwrap()).unwrap();
    let facts = training_service::convert::json_to_struct(&facts);
    client.set_facts(pb::SetFactsRequest { dataset: name.into(), facts }).await.unwrap();
    client
        .set_background(pb::SetBackgroundRequest { dataset: name.into(), image: image(&dir.join("background.png")) })
        .await
        .unwrap();
    let label: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("annotated/label.json")).unwrap()).unwrap();
    let keypoints = label["keypoints"]
        .as_array()
        .map(|k| k.iter().map(|p| pb::Keypoint { u: p[0].as_f64().unwrap(), v: p[1].as_f64().unwrap() }).collect())
        .unwrap_or_default();
    let annotation = pb::SetAnnotationRequest {
        dataset: name.into(),
        image: image(&dir.join("annotated/image.png")),
        label: Some(pb::ImagePose {
            u: label["u"].as_f64().unwrap(),
            v: label["v"].as_f64().unwrap(),
            theta_deg: label["theta_deg"].as_f64().unwrap(),
        }),
        keypoints,
        mask: image(&dir.join("annotated/mask.png")),
        background: None,
    };
    client.set_annotation(annotation).await.unwrap();
    let files = pr3_synth::dataset::list_images(&dir.join("unlabeled")).unwrap();
    let messages: Vec<pb::AddUnlabeledImageRequest> = files
        .iter()
        .enumerate()
        .map(|(i, path)| pb::AddUnlabeledImageRequest {
            dataset: if i == 0 { name.into() } else { String::new() },
            file_name: path.file_name().unwrap().to_string_lossy().into_owned(),
            image: image(path),
        })
        .collect();
    client.add_unlabeled_images(tokio_stream::iter(messages)).await.unwrap().into_inner()
}

/// Follows WatchJob until the stream ends; returns every update.
pub async fn watch(client: &mut TrainingServiceClient<Channel>, job_id: &str) -> Vec<pb::Job> {
    let mut stream = client.watch_job(pb::WatchJobRequest { job_id: job_id.into() }).await.unwrap().into_inner();
    let mut updates = Vec::new();
    while let Some(update) = stream.message().await.unwrap() {
        updates.push(update);
    }
    updates
}

/// Waits until `job_id`'s progress satisfies `reached` (while it trains).
pub async fn wait_for(
    client: &mut TrainingServiceClient<Channel>,
    job_id: &str,
    reached: impl Fn(&pb::JobProgress) -> bool,
) -> pb::Job {
    let mut stream = client.watch_job(pb::WatchJobRequest { job_id: job_id.into() }).await.unwrap().into_inner();
    while let Some(update) = stream.message().await.unwrap() {
        if update.progress.as_ref().is_some_and(|p| p.stage == "train" && reached(p)) {
            return update;
        }
    }
    panic!("{job_id} ended before its progress got there");
}

/// The hex SHA-256 of a model folder's weights.
pub fn weights_sha256(model_dir: &Path) -> String {
    pr3_store::artifacts::model_folder_sha256(model_dir).unwrap()
}
