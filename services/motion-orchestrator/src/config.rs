//! The service's settings: the command line (each flag with its `PR3_...`
//! environment twin) and the typed [`Config`] the library takes. The defaults are
//! the simulator's cell (`ur-sim --scene`, the other services on their default
//! ports); a real cell changes them by configuration only.

use crate::clients::Endpoints;
use crate::plan::{Aabb, CellLimits};
use crate::robot::RobotConfig;
use pr3_grpc::{GrpcServerArgs, ServerLimits};
use pr3_store::state::{default_artifacts, default_database};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// `motion-orchestrator` flags.
#[derive(Clone, Debug, clap::Parser)]
#[command(
    name = "motion-orchestrator",
    version,
    about = "Teaches recipes and runs inspections on a UR cell over gRPC (pr3.v1.MotionOrchestrator)",
    // After the teach store's 50054; calls last as long as the arm moves.
    mut_arg("listen", |a| a.default_value("127.0.0.1:50055")),
    mut_arg("request_timeout", |a| a.default_value("10m"))
)]
pub struct OrchestratorArgs {
    #[command(flatten)]
    pub grpc: GrpcServerArgs,
    /// The UR controller's host (RTDE 30004, script port 30002).
    #[arg(long, env = "PR3_ROBOT", default_value = "127.0.0.1")]
    pub robot: String,
    /// The camera service, HOST:PORT (the simulator serves its camera on its gRPC port).
    #[arg(long, env = "PR3_CAMERA", default_value = "127.0.0.1:50051")]
    pub camera: String,
    /// The pose service's URL.
    #[arg(long, env = "PR3_POSE_SERVICE", default_value = "http://127.0.0.1:50052")]
    pub pose_service: String,
    /// The teach store's URL.
    #[arg(long, env = "PR3_TEACH_STORE", default_value = "http://127.0.0.1:50054")]
    pub teach_store: String,
    /// The run database (audit records): `sqlite:PATH` or `postgres://...`.
    /// Default: sqlite:STATE/registry.db.
    #[arg(long, env = "PR3_DATABASE")]
    pub database: Option<String>,
    /// Where captured images are kept, by content. Default: STATE/artifacts.
    #[arg(long, env = "PR3_ARTIFACTS")]
    pub artifacts: Option<PathBuf>,
    /// This cell's name; its runs carry it, and a restart marks only its own runs
    /// INTERRUPTED.
    #[arg(long, env = "PR3_CELL", default_value = "cell-1")]
    pub cell: String,
    /// The box the TCP stays in, x0,y0,z0,x1,y1,z1 (m, base frame).
    #[arg(long, env = "PR3_WORKSPACE", default_value = "-0.9,-0.95,-0.45,0.9,0.6,0.9", value_parser = Aabb::parse)]
    pub workspace: Aabb,
    /// The volume over the platform and the object no TCP or path enters,
    /// x0,y0,z0,x1,y1,z1 (m, base frame).
    #[arg(long, env = "PR3_KEEP_OUT", default_value = "-0.45,-0.85,-0.9,0.45,-0.05,-0.5", value_parser = Aabb::parse)]
    pub keep_out: Aabb,
    /// Fastest tool speed a viewpoint may ask for (m/s).
    #[arg(long, env = "PR3_MAX_SPEED", default_value_t = 0.5)]
    pub max_speed: f64,
    /// Tool speed of moves that name none (m/s).
    #[arg(long, env = "PR3_DEFAULT_SPEED", default_value_t = 0.25)]
    pub default_speed: f64,
    /// Tool acceleration (m/s²).
    #[arg(long, env = "PR3_ACCELERATION", default_value_t = 1.2)]
    pub acceleration: f64,
    /// Largest change of joints 2-5 from the taught configuration (degrees).
    #[arg(long, env = "PR3_MAX_CONFIGURATION_CHANGE", default_value_t = 60.0)]
    pub max_configuration_change_deg: f64,
    /// RTDE state rate (Hz).
    #[arg(long, env = "PR3_RTDE_FREQUENCY", default_value_t = 125.0)]
    pub rtde_frequency: f64,
    /// Longest wait for the robot, the camera, the pose service or the teach store
    /// to answer one call.
    #[arg(long, env = "PR3_CALL_TIMEOUT", default_value = "10s", value_parser = humantime::parse_duration)]
    pub call_timeout: Duration,
    /// Longest one move may take at full speed.
    #[arg(long, env = "PR3_MOVE_TIMEOUT", default_value = "30s", value_parser = humantime::parse_duration)]
    pub move_timeout: Duration,
}

/// What [`crate::serve`] runs with.
#[derive(Clone, Debug)]
pub struct Config {
    pub cell: String,
    pub database: String,
    pub artifacts: PathBuf,
    pub robot: RobotConfig,
    pub endpoints: Endpoints,
    pub limits: CellLimits,
    pub server: ServerLimits,
}

fn url(text: &str) -> String {
    if text.contains("://") {
        text.to_owned()
    } else {
        format!("http://{text}")
    }
}

impl Config {
    /// The config `args` describe, with defaults under `state_dir`.
    pub fn from_args(args: &OrchestratorArgs, state_dir: &Path) -> Result<Self, String> {
        let positive = |name: &str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(value)
            } else {
                Err(format!("{name} {value}: must be above 0"))
            }
        };
        positive("--max-speed", args.max_speed)?;
        positive("--default-speed", args.default_speed)?;
        positive("--acceleration", args.acceleration)?;
        positive("--rtde-frequency", args.rtde_frequency)?;
        positive("--max-configuration-change-deg", args.max_configuration_change_deg)?;
        if args.default_speed > args.max_speed {
            return Err(format!("--default-speed {} is above --max-speed {}", args.default_speed, args.max_speed));
        }
        pr3_store::registry::validate_name("cell", &args.cell).map_err(|e| format!("--{e}"))?;
        Ok(Self {
            cell: args.cell.clone(),
            database: args.database.clone().unwrap_or_else(|| default_database(state_dir)),
            artifacts: args.artifacts.clone().unwrap_or_else(|| default_artifacts(state_dir)),
            robot: RobotConfig {
                host: args.robot.clone(),
                timeout: args.call_timeout,
                frequency: args.rtde_frequency,
                watchdog_s: ur_rtde::control_program::DEFAULT_WATCHDOG_S,
                acceleration: args.acceleration,
                move_timeout: args.move_timeout,
            },
            endpoints: Endpoints {
                camera: url(&args.camera),
                pose_service: url(&args.pose_service),
                teach_store: url(&args.teach_store),
                timeout: args.call_timeout,
            },
            limits: CellLimits {
                workspace: args.workspace,
                keep_out: args.keep_out,
                max_speed: args.max_speed,
                default_speed: args.default_speed,
                max_configuration_change_rad: args.max_configuration_change_deg.to_radians(),
            },
            server: ServerLimits::from(&args.grpc),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn defaults_are_the_simulators_cell_and_mistakes_are_named() {
        let args = OrchestratorArgs::try_parse_from(["motion-orchestrator"]).unwrap();
        assert_eq!(args.grpc.listen.port(), 50055);
        assert_eq!(args.grpc.request_timeout, Duration::from_secs(600));
        let config = Config::from_args(&args, Path::new("/srv/pr3")).unwrap();
        assert_eq!(config.endpoints.camera, "http://127.0.0.1:50051");
        assert_eq!(config.robot.rtde_address(), "127.0.0.1:30004");
        assert_eq!(config.database, "sqlite:/srv/pr3/registry.db");
        let error = OrchestratorArgs::try_parse_from(["motion-orchestrator", "--keep-out", "1,2,3"]).unwrap_err();
        assert!(error.to_string().contains("six numbers"), "{error}");
        let args = OrchestratorArgs::try_parse_from(["motion-orchestrator", "--default-speed", "0.9"]).unwrap();
        assert!(Config::from_args(&args, Path::new("/x")).unwrap_err().contains("above --max-speed"));
        let args = OrchestratorArgs::try_parse_from(["motion-orchestrator", "--cell", "line 3"]).unwrap();
        assert!(Config::from_args(&args, Path::new("/x")).unwrap_err().starts_with("--cell"));
    }
}
