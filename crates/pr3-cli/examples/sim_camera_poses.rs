//! PR3Net on the simulated cell, end to end as the motion orchestrator will run it:
//! the object at random poses on the platform, the arm at the measurement viewpoint
//! P0, one capture through the camera's gRPC API (JPEG), the pose estimated and
//! compared with the simulator's ground truth by the data sets' metrics.
//!
//! `cargo run -p pr3-cli --example sim_camera_poses -- MODEL_DIR DATASET_DIR [N] [SEED]`

use anyhow::{anyhow, Context, Result};
use pr3_proto::v1::camera_service_client::CameraServiceClient;
use pr3_proto::v1::{CaptureRequest, ImageEncoding};
use pr3_types::{ImagePose, PoseErrors, PoseMetrics};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use ur_sim::scene::{Scene, SceneGeometry};
use ur_sim::{Ports, Simulator};

#[tokio::main]
async fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, dataset, rest @ ..] = args.as_slice() else {
        return Err(anyhow!("usage: sim_camera_poses MODEL_DIR DATASET_DIR [N] [SEED]"));
    };
    let n: usize = rest.first().map(|s| s.parse()).transpose().context("N")?.unwrap_or(50);
    let seed: u64 = rest.get(1).map(|s| s.parse()).transpose().context("SEED")?.unwrap_or(1);
    let estimator = pr3_net::Estimator::load(&PathBuf::from(model), tch::Device::Cpu).context("loading the model")?;
    let symmetry = estimator.checkpoint().net.symmetry_order;
    let dataset = pr3_synth::Dataset::load(&PathBuf::from(dataset))?;
    let scene = Scene::from_dataset(&dataset, SceneGeometry::default())?;
    let (width, height) = (scene.camera().width, scene.camera().height);
    let p0 = scene.geometry().nominal_tcp;

    let sim = Simulator::start_with_scene(&Ports::ephemeral(), scene).await?;
    let scene = sim.scene.clone().expect("started with a scene");
    sim.state.lock().unwrap().actual_tcp_pose = p0.0;
    let mut camera = CameraServiceClient::connect(format!("http://{}", sim.camera_addr().unwrap())).await?;

    // Poses as the data sets sample them: the reference point in the middle 80 % of
    // the image, any angle.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut errors = Vec::new();
    println!("capture,true_u,true_v,true_theta,u,v,theta,position_px_448,angle_deg");
    for i in 0..n {
        let seen = ImagePose::new(
            rng.gen_range(0.1..0.9) * width as f64,
            rng.gen_range(0.12..0.88) * height as f64,
            rng.gen_range(0.0..360.0),
        );
        let truth = {
            let mut scene = scene.lock().unwrap();
            scene.object = scene.object_pose_seen_at_p0(&seen).context("pose outside the nominal view")?;
            scene.ground_truth(&p0).image.context("object behind the camera")?
        };
        let request = CaptureRequest { encoding: ImageEncoding::Jpeg.into(), jpeg_quality: 0 };
        let image = camera.capture(request).await?.into_inner().image.context("capture without an image")?;
        let image = image::load_from_memory(&image.data).context("decoding the capture")?;
        let estimate = estimator.estimate_one(&image)?.pose;
        let e = PoseErrors::measure(&estimate, &truth, (width, height), symmetry);
        println!(
            "{i},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2}",
            truth.u, truth.v, truth.theta_deg, estimate.u, estimate.v, estimate.theta_deg, e.position_px, e.angle_deg
        );
        errors.push(e);
    }
    let m = PoseMetrics::aggregate(&errors).context("no captures")?;
    eprintln!(
        "simulated camera, {n} captures: APE {:.2} px, AAE {:.2} deg, SR {:.1} % (448x300 scale)",
        m.ape, m.aae, m.sr
    );
    Ok(())
}
