//! An independent gRPC client against the simulated camera: grpcio (gRPC's own
//! Python implementation, installed by scripts/setup into `.venv-ur`) finds the API
//! by server reflection alone and calls it (tests/python/camera_client.py).

use std::path::Path;
use std::process::Command;
use std::time::{SystemTime, UNIX_EPOCH};
use ur_sim::scene::{Scene, SceneGeometry};
use ur_sim::{Ports, Simulator};

const PYTHON: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv-ur/bin/python");
const CLIENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/camera_client.py");

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpcio_finds_the_camera_by_reflection_and_captures() {
    let dataset = pr3_synth::Dataset::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/duck")).unwrap();
    let scene = Scene::from_dataset(&dataset, SceneGeometry::default()).unwrap();
    let sim = Simulator::start_with_scene(&Ports::ephemeral(), scene).await.unwrap();
    let address = sim.camera_addr().unwrap().to_string();
    let out = tokio::task::spawn_blocking(move || {
        Command::new(PYTHON)
            .args([CLIENT, &address])
            .output()
            .unwrap_or_else(|e| panic!("cannot run {PYTHON} ({e}): run scripts/setup, which installs grpcio"))
    })
    .await
    .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "the Python client failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let reply: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));

    let services: Vec<&str> = reply["services"].as_array().unwrap().iter().map(|s| s.as_str().unwrap()).collect();
    assert!(services.contains(&"pr3.v1.CameraService"), "{services:?}");
    let capture = &reply["capture"];
    assert_eq!((capture["width"].as_u64(), capture["height"].as_u64()), (Some(896), Some(600)));
    assert_eq!(capture["encoding"].as_u64(), Some(2), "IMAGE_ENCODING_JPEG");
    assert_eq!(capture["magic"].as_str(), Some("ffd8ff"), "JPEG start of image");
    assert!(capture["bytes"].as_u64().unwrap() > 10_000);
    assert_eq!(capture["frame_number"].as_u64(), Some(1));
    let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_secs();
    assert!(now.abs_diff(capture["capture_time_s"].as_u64().unwrap()) < 60, "{capture}");
    assert_eq!(reply["info"]["fx"].as_f64(), Some(2400.0));
    assert_eq!(reply["info"]["cy"].as_f64(), Some(300.0));
    assert_eq!(reply["bad_request"]["code"].as_str(), Some("INVALID_ARGUMENT"), "{}", reply["bad_request"]);
    assert!(reply["bad_request"]["details"].as_str().unwrap().contains("encoding 7"));
}
