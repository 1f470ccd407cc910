//! The service's settings: the command line (each flag with its `PR3_...`
//! environment twin) and the typed [`Config`] the library takes.

use pr3_grpc::{GrpcServerArgs, ServerLimits};
use pr3_store::state::{default_artifacts, default_database};
use std::path::{Path, PathBuf};

/// `teach-store` flags.
#[derive(Clone, Debug, clap::Parser)]
#[command(
    name = "teach-store",
    version,
    about = "Recipes with immutable revisions over gRPC (pr3.v1.TeachStore)",
    // After the pose service's 50052 and the training service's 50053.
    mut_arg("listen", |a| a.default_value("127.0.0.1:50054"))
)]
pub struct TeachStoreArgs {
    #[command(flatten)]
    pub grpc: GrpcServerArgs,
    /// The recipe database: `sqlite:PATH` (created when missing) or
    /// `postgres://USER@HOST:PORT/DB`. Default: sqlite:STATE/registry.db, STATE being
    /// $PR3_STATE_DIR, else $XDG_STATE_HOME/pr3, else ~/.local/state/pr3.
    #[arg(long, env = "PR3_DATABASE")]
    pub database: Option<String>,
    /// The artifact folder the recipes' images are kept in, by content.
    /// Default: STATE/artifacts.
    #[arg(long, env = "PR3_ARTIFACTS")]
    pub artifacts: Option<PathBuf>,
}

/// What [`crate::serve`] runs with.
#[derive(Clone, Debug)]
pub struct Config {
    pub database: String,
    pub artifacts: PathBuf,
    pub limits: ServerLimits,
}

impl Config {
    /// Defaults for tests and embedding: the database and artifacts in `state_dir`.
    pub fn new(state_dir: &Path) -> Self {
        Self {
            database: default_database(state_dir),
            artifacts: default_artifacts(state_dir),
            limits: ServerLimits::default(),
        }
    }

    /// The config `args` describe, with defaults under `state_dir`.
    pub fn from_args(args: &TeachStoreArgs, state_dir: &Path) -> Self {
        Self {
            database: args.database.clone().unwrap_or_else(|| default_database(state_dir)),
            artifacts: args.artifacts.clone().unwrap_or_else(|| default_artifacts(state_dir)),
            limits: ServerLimits::from(&args.grpc),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn flags_default_beside_the_other_services() {
        let args = TeachStoreArgs::try_parse_from(["teach-store"]).unwrap();
        assert_eq!(args.grpc.listen.port(), 50054);
        let config = Config::from_args(&args, Path::new("/srv/pr3"));
        assert_eq!(config.database, "sqlite:/srv/pr3/registry.db");
        assert_eq!(config.artifacts, Path::new("/srv/pr3/artifacts"));
        let args = TeachStoreArgs::try_parse_from([
            "teach-store",
            "--database",
            "postgres://pr3@db/pr3",
            "--listen",
            "0.0.0.0:7",
        ])
        .unwrap();
        assert_eq!(Config::from_args(&args, Path::new("/x")).database, "postgres://pr3@db/pr3");
    }
}
