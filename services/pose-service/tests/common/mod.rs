//! Shared set-up of the pose service's tests: a toy data set, an untrained but
//! complete model for it (its template alignment finds the toy object), and a
//! server on an ephemeral port.
#![allow(dead_code)] // each test file uses its own part

use pose_service::{Config, ModelArg};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use tokio::sync::oneshot;

pub struct Toy {
    pub dir: tempfile::TempDir,
    pub data: PathBuf,
    pub model: PathBuf,
}

impl Toy {
    /// The toy data set's test images (PNG).
    pub fn test_images(&self) -> Vec<PathBuf> {
        let mut images: Vec<PathBuf> = std::fs::read_dir(self.data.join("test"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "png"))
            .collect();
        images.sort();
        images
    }
}

/// A toy data set with `test` labeled images and a model trained on it for no
/// steps (the quick preset at 64×48: synthesis, calibration, template, weights).
pub fn toy(test: usize) -> Toy {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("toy");
    pr3_synth::toy::write_toy_dataset(&data, 2, test, 9).unwrap();
    let model = dir.path().join("model");
    train_toy(&data, 1, &model);
    Toy { dir, data, model }
}

/// Trains the toy model (no steps) with `seed` into `out`: another seed, other weights.
pub fn train_toy(data: &Path, seed: u64, out: &Path) {
    pr3_testkit::untrained_toy_model(data, seed, out)
}

/// A running in-process server; dropping `stop` (or sending on it) drains it.
pub struct Running {
    pub addr: SocketAddr,
    pub stop: oneshot::Sender<()>,
    pub task: tokio::task::JoinHandle<Result<(), pose_service::PoseError>>,
}

impl Running {
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stops the server and returns how `serve` ended.
    pub async fn stop(self) -> Result<(), pose_service::PoseError> {
        let _ = self.stop.send(());
        self.task.await.unwrap()
    }
}

/// Starts `serve(config)` on 127.0.0.1:0.
pub async fn spawn(config: Config) -> Running {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(pose_service::serve(config, listener, async {
        let _ = stopped.await;
    }));
    Running { addr, stop, task }
}

/// A config that serves the toy model as `toy`.
pub fn toy_config(toy: &Toy) -> Config {
    Config::new(vec![ModelArg { name: "toy".into(), dir: toy.model.clone() }], &toy.dir.path().join("state"))
}

/// Waits (bounded) until the health service reports SERVING.
pub async fn wait_until_serving(url: &str) {
    use tonic_health::pb::health_client::HealthClient;
    use tonic_health::pb::HealthCheckRequest;
    let channel = tonic::transport::Endpoint::from_shared(url.to_owned()).unwrap().connect().await.unwrap();
    let mut health = HealthClient::new(channel);
    for _ in 0..600 {
        let status = health.check(HealthCheckRequest { service: String::new() }).await.unwrap().into_inner().status;
        if status == tonic_health::pb::health_check_response::ServingStatus::Serving as i32 {
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    panic!("the pose service did not become SERVING within 30 s");
}

pub fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap()
}
