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
    #[arg(long, env = "PR3_CPU_WORKERS")]
    pub cpu_workers: Option<usize>,
}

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
        validate_model_name(name)?;
        if dir.is_empty() {
            return Err(format!("{text:?}: the model folder after '=' is empty"));
        }
        Ok(Self { name: name.into(), dir: dir.into() })
    }
}

/// A model name: letters, digits, '_', '-' and '.', starting with a letter or
/// digit (no '@', which separates a version).
pub fn validate_model_name(name: &str) -> Result<(), String> {
    let valid_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    match name.chars().next() {
        None => Err("the model name is empty".into()),
        Some(first) if !first.is_ascii_alphanumeric() => {
            Err(format!("model name {name:?} must start with a letter or digit"))
        }
        _ if !name.chars().all(valid_char) => {
            Err(format!("model name {name:?} may hold only letters, digits, '_', '-' and '.'"))
        }
        _ => Ok(()),
    }
}

/// What [`crate::serve`] runs with.
#[derive(Clone, Debug)]
pub struct Config {
    pub models: Vec<ModelArg>,
    pub limits: ServerLimits,
    pub batching: BatchConfig,
    pub torch_threads: usize,
    pub cpu_workers: usize,
}

impl Config {
    /// Defaults for tests and embedding: no models, the server's default limits.
    pub fn new(models: Vec<ModelArg>) -> Self {
        Self {
            models,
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

impl TryFrom<&PoseServiceArgs> for Config {
    type Error = String;
    fn try_from(args: &PoseServiceArgs) -> Result<Self, String> {
        let positive = |flag: &str, n: usize| if n == 0 { Err(format!("{flag} must be at least 1")) } else { Ok(n) };
        let mut names = std::collections::HashSet::new();
        if let Some(twice) = args.models.iter().find(|m| !names.insert(&m.name)) {
            return Err(format!("--model {}: the name is given twice", twice.name));
        }
        Ok(Self {
            models: args.models.clone(),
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
        assert!("=/m".parse::<ModelArg>().unwrap_err().contains("empty"));
        assert!("duck=".parse::<ModelArg>().unwrap_err().contains("folder"));
    }
}
