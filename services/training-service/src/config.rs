//! The service's settings: the command line (each flag with its `PR3_...`
//! environment twin) and the typed [`Config`] the library takes.

use pr3_grpc::{GrpcServerArgs, ServerLimits};
use pr3_store::state::{default_artifacts, default_database};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// `training-service` flags.
#[derive(Clone, Debug, clap::Parser)]
#[command(
    name = "training-service",
    version,
    about = "PR3Net training jobs over gRPC (pr3.v1.TrainingService)",
    // Beside the pose service's 50052, so both run on one machine with defaults.
    mut_arg("listen", |a| a.default_value("127.0.0.1:50053"))
)]
pub struct TrainingServiceArgs {
    #[command(flatten)]
    pub grpc: GrpcServerArgs,
    /// The database of data sets, jobs and the model registry, shared with the pose
    /// service: `sqlite:PATH` (created when missing) or `postgres://USER@HOST:PORT/DB`.
    /// Default: sqlite:STATE/registry.db, STATE being $PR3_STATE_DIR, else
    /// $XDG_STATE_HOME/pr3, else ~/.local/state/pr3.
    #[arg(long, env = "PR3_DATABASE")]
    pub database: Option<String>,
    /// The artifact folder (data set revisions, model folders by content), shared
    /// with the pose service. Default: STATE/artifacts.
    #[arg(long, env = "PR3_ARTIFACTS")]
    pub artifacts: Option<PathBuf>,
    /// Where running jobs keep their epoch checkpoints (what a resumed job goes on
    /// from) and their model until it is stored. Default: STATE/jobs.
    #[arg(long, env = "PR3_WORK_DIR")]
    pub work_dir: Option<PathBuf>,
    /// Trainings run at once; the rest wait QUEUED. One on a CPU machine: a second
    /// would only halve the speed of both.
    #[arg(long, env = "PR3_WORKERS", default_value_t = 1)]
    pub workers: usize,
    /// Where training runs: `cpu`, or `cuda` / `cuda:N` where libtorch has CUDA.
    #[arg(long, env = "PR3_DEVICE", default_value = "cpu", value_parser = parse_device)]
    pub device: tch::Device,
    /// How often a running job's progress is written to the database (what
    /// GetJob and ListJobs read; WatchJob sees every step at once).
    #[arg(long, env = "PR3_PROGRESS_INTERVAL", default_value = "2s", value_parser = humantime::parse_duration)]
    pub progress_interval: Duration,
}

fn parse_device(text: &str) -> Result<tch::Device, String> {
    match text {
        "cpu" => Ok(tch::Device::Cpu),
        "cuda" => Ok(tch::Device::Cuda(0)),
        _ => text
            .strip_prefix("cuda:")
            .and_then(|n| n.parse().ok())
            .map(tch::Device::Cuda)
            .ok_or_else(|| format!("{text:?}: expected cpu, cuda or cuda:N")),
    }
}

/// What [`crate::serve`] runs with.
#[derive(Clone, Debug)]
pub struct Config {
    /// The database URL.
    pub database: String,
    /// The artifact folder.
    pub artifacts: PathBuf,
    /// The jobs' work folder.
    pub work_dir: PathBuf,
    pub workers: usize,
    pub device: tch::Device,
    pub progress_interval: Duration,
    pub limits: ServerLimits,
}

impl Config {
    /// Defaults for tests and embedding: one worker on the CPU, the database and
    /// artifacts in `state_dir`.
    pub fn new(state_dir: &Path) -> Self {
        Self {
            database: default_database(state_dir),
            artifacts: default_artifacts(state_dir),
            work_dir: state_dir.join("jobs"),
            workers: 1,
            device: tch::Device::Cpu,
            progress_interval: Duration::from_secs(2),
            limits: ServerLimits::default(),
        }
    }

    /// The config `args` describe, with defaults under `state_dir`.
    pub fn from_args(args: &TrainingServiceArgs, state_dir: &Path) -> Result<Self, String> {
        if args.workers == 0 {
            return Err("--workers must be at least 1".into());
        }
        if args.progress_interval.is_zero() {
            return Err("--progress-interval must be longer than 0s".into());
        }
        Ok(Self {
            database: args.database.clone().unwrap_or_else(|| default_database(state_dir)),
            artifacts: args.artifacts.clone().unwrap_or_else(|| default_artifacts(state_dir)),
            work_dir: args.work_dir.clone().unwrap_or_else(|| state_dir.join("jobs")),
            workers: args.workers,
            device: args.device,
            progress_interval: args.progress_interval,
            limits: ServerLimits::from(&args.grpc),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn flags_default_beside_the_pose_service_and_bad_values_are_named() {
        let args = TrainingServiceArgs::try_parse_from(["training-service"]).unwrap();
        assert_eq!(args.grpc.listen.port(), 50053);
        let config = Config::from_args(&args, Path::new("/srv/pr3")).unwrap();
        assert_eq!(config.database, "sqlite:/srv/pr3/registry.db");
        assert_eq!((config.workers, config.device), (1, tch::Device::Cpu));
        let args = TrainingServiceArgs::try_parse_from(["training-service", "--device", "cuda:1"]).unwrap();
        assert_eq!(args.device, tch::Device::Cuda(1));
        let error = TrainingServiceArgs::try_parse_from(["training-service", "--device", "gpu"]).unwrap_err();
        assert!(error.to_string().contains("expected cpu, cuda or cuda:N"), "{error}");
        let args = TrainingServiceArgs::try_parse_from(["training-service", "--workers", "0"]).unwrap();
        assert!(Config::from_args(&args, Path::new("/srv")).unwrap_err().contains("--workers"));
    }
}
