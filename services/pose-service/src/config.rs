//! The service's settings: the command line (each flag with its `PR3_...`
//! environment twin) and the typed [`Config`] the library takes.

use crate::batcher::BatchConfig;
use pr3_grpc::{GrpcServerArgs, ServerLimits};
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

/// `pose-service` flags.
#[derive(Clone, Debug, clap::Parser)]
#[command(name = "pose-service", version, about = "PR3Net pose estimation over gRPC (pr3.v1.PoseService)")]
pub struct PoseServiceArgs {
    #[command(flatten)]
    pub grpc: GrpcServerArgs,
    /// A model folder written by `pr3 train`, served as NAME (repeat for more
    /// models; in the environment, separate them with commas).
    #[arg(long = "model", env = "PR3_MODELS", value_name = "NAME=DIR", value_delimiter = ',')]
    pub models: Vec<ModelArg>,
    /// Most requests the network runs together (dynamic batching); 1 turns it off.
    #[arg(long, env = "PR3_MAX_BATCH", default_value_t = 8)]
    pub max_batch: usize,
    /// How long the inference thread waits for more requests after the first of a
    /// batch (`0ms`: it takes what is queued and runs at once).
    #[arg(long, env = "PR3_BATCH_DELAY", default_value = "0ms", value_parser = humantime::parse_duration)]
    pub batch_delay: Duration,
    /// Requests that may wait for a model's network; one more is answered
    /// RESOURCE_EXHAUSTED at once.
    #[arg(long, env = "PR3_QUEUE_CAPACITY", default_value_t = 64)]
    pub queue_capacity: usize,
    /// libtorch's threads for the network (intra-op). The alignment and decoding run
    /// beside it on `--cpu-workers` threads: on 2 cores, 1 here and 2 there.
    #[arg(long, env = "PR3_TORCH_THREADS", default_value_t = 1)]
    pub torch_threads: usize,
    /// Threads that decode images and align templates at once (default: the cores).
    /// Each alignment spreads its search over rayon's pool as well (all cores;
    /// `RAYON_NUM_THREADS` caps it), so one request alone uses them all.
    #[arg(long, env = "PR3_CPU_WORKERS")]
    pub cpu_workers: Option<usize>,
    /// The model registry database, shared with the training service:
    /// `sqlite:PATH` (created when missing) or `postgres://USER@HOST:PORT/DB`.
    /// Default: sqlite:STATE/registry.db, STATE being $PR3_STATE_DIR, else
    /// $XDG_STATE_HOME/pr3, else ~/.local/state/pr3.
    #[arg(long, env = "PR3_DATABASE")]
    pub database: Option<String>,
    /// The artifact folder model folders are stored in by content (shared with the
    /// training service). Default: STATE/artifacts.
    #[arg(long, env = "PR3_ARTIFACTS")]
    pub artifacts: Option<PathBuf>,
    /// How often the registry is read again for versions and aliases another
    /// replica or the training service changed.
    #[arg(long, env = "PR3_REGISTRY_REFRESH", default_value = "10s", value_parser = humantime::parse_duration)]
    pub registry_refresh: Duration,
}

pub use pr3_store::state::default_state_dir;

/// `--model NAME=DIR`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelArg {
    pub name: String,
    pub dir: PathBuf,
}

impl FromStr for ModelArg {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        let Some((name, dir)) = text.split_once('=') else {
            return Err(format!("{text:?}: expected NAME=DIR (a name, '=', a model folder)"));
        };
        pr3_store::registry::validate_name("model", name).map_err(|e| format!("{text:?}: {e}"))?;
        if dir.is_empty() {
            return Err(format!("{text:?}: the model folder after '=' is empty"));
        }
        Ok(Self { name: name.into(), dir: dir.into() })
    }
}

use pr3_store::state::{default_artifacts, default_database};

/// What [`crate::serve`] runs with.
#[derive(Clone, Debug)]
pub struct Config {
    pub models: Vec<ModelArg>,
    /// The registry database URL.
    pub database: String,
    /// The artifact folder.
    pub artifacts: PathBuf,
    pub registry_refresh: Duration,
    pub limits: ServerLimits,
    pub batching: BatchConfig,
    pub torch_threads: usize,
    pub cpu_workers: usize,
}

impl Config {
    /// Defaults for tests and embedding: the server's default limits, the
    /// registry in `state_dir` (SQLite) with its artifacts beside it.
    pub fn new(models: Vec<ModelArg>, state_dir: &std::path::Path) -> Self {
        Self {
            models,
            database: default_database(state_dir),
            artifacts: default_artifacts(state_dir),
            registry_refresh: Duration::from_secs(10),
            limits: ServerLimits::default(),
            batching: BatchConfig::default(),
            torch_threads: 1,
            cpu_workers: default_cpu_workers(),
        }
    }
}

fn default_cpu_workers() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2)
}

impl Config {
    /// The config `args` describe, with defaults under `state_dir`.
    pub fn from_args(args: &PoseServiceArgs, state_dir: &std::path::Path) -> Result<Self, String> {
        let positive = |flag: &str, n: usize| if n == 0 { Err(format!("{flag} must be at least 1")) } else { Ok(n) };
        let mut names = std::collections::HashSet::new();
        if let Some(twice) = args.models.iter().find(|m| !names.insert(&m.name)) {
            return Err(format!("--model {}: the name is given twice", twice.name));
        }
        if args.registry_refresh.is_zero() {
            return Err("--registry-refresh must be longer than 0s".into());
        }
        Ok(Self {
            models: args.models.clone(),
            database: args.database.clone().unwrap_or_else(|| default_database(state_dir)),
            artifacts: args.artifacts.clone().unwrap_or_else(|| default_artifacts(state_dir)),
            registry_refresh: args.registry_refresh,
            limits: ServerLimits::from(&args.grpc),
            batching: BatchConfig {
                max_batch: positive("--max-batch", args.max_batch)?,
                max_delay: args.batch_delay,
                queue_capacity: positive("--queue-capacity", args.queue_capacity)?,
            },
            torch_threads: positive("--torch-threads", args.torch_threads)?,
            cpu_workers: positive("--cpu-workers", args.cpu_workers.unwrap_or_else(default_cpu_workers))?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_arguments_parse_or_say_what_is_wrong() {
        let m: ModelArg = "duck=/models/duck".parse().unwrap();
        assert_eq!((m.name.as_str(), m.dir.to_str()), ("duck", Some("/models/duck")));
        assert!("duck".parse::<ModelArg>().unwrap_err().contains("NAME=DIR"));
        assert!("duck@2=/m".parse::<ModelArg>().unwrap_err().contains("may hold only"));
    }

    #[test]
    fn empty_halves_of_a_model_argument_are_named() {
        assert!("=/m".parse::<ModelArg>().unwrap_err().contains("empty"));
        assert!("duck=".parse::<ModelArg>().unwrap_err().contains("folder"));
    }
}
