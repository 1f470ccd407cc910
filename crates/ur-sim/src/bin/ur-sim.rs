//! `ur-sim`: the UR controller simulator on the controller's standard ports of an
//! address, so that third-party clients (which assume those ports) connect to it;
//! with `--scene`, also a simulated camera on the flange, served over gRPC.

use clap::Parser;
use std::path::PathBuf;
use ur_sim::scene::{Lighting, ObjectPose, Scene, SceneGeometry};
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
    /// Script ports: primary, secondary, real-time (the controller's are 30001,
    /// 30002, 30003; 0 = any free port).
    #[arg(long, value_delimiter = ',', num_args = 1.., default_value = "30001,30002,30003")]
    script_ports: Vec<u16>,
    /// A data set folder (e.g. data/duck) whose object and platform the simulated
    /// camera sees; without it there is no camera.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// The gRPC port: pr3.v1.SimulatorService (object pose, ground truth, faults),
    /// and pr3.v1.CameraService with --scene.
    #[arg(long, alias = "camera-port", default_value_t = 50051)]
    grpc_port: u16,
    /// Capture-to-capture light and noise variation: 0 = none, 1 = mild.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    light_variation: f64,
    /// Where the object lies, in the robot base frame: X,Y (m) of its reference
    /// point and its angle about the base z axis (degrees). Default: where it lay
    /// in the annotated image, as the camera at P0 sees it.
    #[arg(long, value_name = "X,Y,DEG", value_parser = object_pose, allow_hyphen_values = true)]
    object_pose: Option<ObjectPose>,
}

fn object_pose(text: &str) -> Result<ObjectPose, String> {
    let numbers: Vec<f64> =
        text.split(',').map(|s| s.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
    match numbers.as_slice() {
        &[x, y, deg] if numbers.iter().all(|n| n.is_finite()) => Ok(ObjectPose { x, y, alpha: deg.to_radians() }),
        _ => Err(format!("expected three finite numbers X,Y,DEG, got {text:?}")),
    }
}

/// `[a, b, ...]` with 6 decimals, as JSON (and a recipe's fields) take them.
fn json_numbers(values: &[f64]) -> String {
    let parts: Vec<String> = values.iter().map(|v| format!("{v:.6}")).collect();
    format!("[{}]", parts.join(", "))
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    // The simulator's servers log through tracing (RUST_LOG overrides).
    if let Err(e) = pr3_grpc::init_tracing("warn") {
        eprintln!("error: {e}");
        return std::process::ExitCode::FAILURE;
    }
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
    if args.scene.is_none() && args.object_pose.is_some() {
        return Err("--object-pose needs --scene".into());
    }
    let ports = Ports {
        host: args.bind.clone(),
        rtde: args.rtde_port,
        dashboard: args.dashboard_port,
        script: args.script_ports.clone(),
        grpc: args.grpc_port,
    };
    let sim = match &args.scene {
        Some(folder) => {
            let dataset = pr3_synth::Dataset::load(folder).map_err(|e| format!("--scene: {e}"))?;
            let mut scene =
                Scene::from_dataset(&dataset, SceneGeometry::default()).map_err(|e| format!("--scene: {e}"))?;
            scene.lighting = Lighting { strength: args.light_variation, ..Lighting::default() };
            if let Some(pose) = args.object_pose {
                scene.object = pose;
            }
            Simulator::start_with_scene(&ports, scene).await
        }
        None => Simulator::start(&ports).await,
    }
    .map_err(|e| format!("cannot start the simulator: {e}"))?;
    let script: Vec<String> = sim.script.iter().map(|s| s.local_addr().port().to_string()).collect();
    let camera = match (sim.camera_addr(), &sim.scene) {
        (Some(addr), Some(scene)) => {
            let o = scene.lock().expect("scene lock").object;
            format!(
                "gRPC (pr3.v1.SimulatorService, pr3.v1.CameraService) on {addr}, object at x {:.4} m, y {:.4} m, {:.2}°",
                o.x,
                o.y,
                o.alpha.to_degrees()
            )
        }
        _ => format!("gRPC (pr3.v1.SimulatorService) on {}, no camera (--scene DATASET adds one)", sim.grpc_addr()),
    };
    eprintln!(
        "ur-sim: RTDE on {}, dashboard on {}, script ports {}, {camera}; Ctrl-C stops",
        sim.rtde_addr(),
        sim.dashboard_addr(),
        script.join(", ")
    );
    if let Some(scene) = &sim.scene {
        // A recipe's measurement viewpoint needs its TCP pose and the joints of the
        // arm's configuration there; an integrator with grpcurl alone has no pendant
        // to jog the simulated arm and read them off, so they are printed here.
        let p0 = scene.lock().expect("scene lock").geometry().nominal_tcp;
        let here = sim.state.lock().expect("controller state").actual_q;
        match ur_kinematics::UR5E.inverse_nearest(&p0.to_isometry(), &here) {
            Ok(q) => eprintln!(
                "ur-sim: the scene's measurement viewpoint P0: TCP pose {}, joints {}",
                json_numbers(&p0.0),
                json_numbers(&q)
            ),
            Err(e) => eprintln!("ur-sim: the scene's measurement viewpoint {:?} is out of reach: {e}", p0.0),
        }
    }
    let _ = tokio::signal::ctrl_c().await;
    Ok(())
}
