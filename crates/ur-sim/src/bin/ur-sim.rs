//! `ur-sim`: the UR controller simulator on the controller's standard ports of an
//! address, so that third-party clients (which assume those ports) connect to it;
//! with `--scene`, also a simulated camera on the flange, served over gRPC.

use clap::Parser;
use std::path::PathBuf;
use ur_sim::scene::{Lighting, Scene, SceneGeometry};
use ur_sim::{Ports, Simulator};

/// Simulated UR e-Series controller: RTDE, dashboard and script ports, and a camera.
#[derive(Parser)]
#[command(name = "ur-sim", version, about)]
struct Args {
    /// Address to serve on; several simulators run side by side on 127.0.0.x.
    #[arg(long, default_value = "127.0.0.1")]
    bind: String,
    /// RTDE port (the controller's is 30004; 0 = any free port).
    #[arg(long, default_value_t = 30004)]
    rtde_port: u16,
    /// Dashboard port (the controller's is 29999; 0 = any free port).
    #[arg(long, default_value_t = 29999)]
    dashboard_port: u16,
    /// A data set folder (e.g. data/duck) whose object and platform the simulated
    /// camera sees; without it there is no camera.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// The camera's gRPC port (pr3.v1.CameraService).
    #[arg(long, default_value_t = 50051)]
    camera_port: u16,
    /// Capture-to-capture light and noise variation: 0 = none, 1 = mild.
    #[arg(long, default_value_t = 1.0)]
    light_variation: f64,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match run(args).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

async fn run(args: Args) -> Result<(), String> {
    if !(args.light_variation.is_finite() && args.light_variation >= 0.0) {
        return Err(format!("--light-variation {}: must be 0 or more", args.light_variation));
    }
    let ports = Ports {
        rtde: args.rtde_port,
        dashboard: args.dashboard_port,
        camera: args.camera_port,
        ..Ports::standard(&args.bind)
    };
    let sim = match &args.scene {
        Some(folder) => {
            let dataset = pr3_synth::Dataset::load(folder).map_err(|e| format!("--scene: {e}"))?;
            let mut scene =
                Scene::from_dataset(&dataset, SceneGeometry::default()).map_err(|e| format!("--scene: {e}"))?;
            scene.lighting = Lighting { strength: args.light_variation, ..Lighting::default() };
            Simulator::start_with_scene(&ports, scene).await
        }
        None => Simulator::start(&ports).await,
    }
    .map_err(|e| format!("cannot start the simulator: {e}"))?;
    let script: Vec<String> = sim.script.iter().map(|s| s.local_addr().port().to_string()).collect();
    let camera = match sim.camera_addr() {
        Some(addr) => format!("camera (gRPC pr3.v1.CameraService) on {addr}"),
        None => "no camera (--scene DATASET adds one)".into(),
    };
    eprintln!(
        "ur-sim: RTDE on {}, dashboard on {}, script ports {}, {camera}; Ctrl-C stops",
        sim.rtde_addr(),
        sim.dashboard_addr(),
        script.join(", ")
    );
    let _ = tokio::signal::ctrl_c().await;
    Ok(())
}
