//! Logging set-up for the service binaries (libraries only emit `tracing` events).

use tracing_subscriber::EnvFilter;

/// Installs a human-readable log on stderr filtered by `filter` (an `EnvFilter`
/// directive such as `info` or `pose_service=debug,info`); `RUST_LOG`, when set,
/// wins. Returns an error naming the directive when it does not parse.
pub fn init_tracing(filter: &str) -> Result<(), String> {
    let filter = match std::env::var("RUST_LOG") {
        Ok(from_env) if !from_env.is_empty() => {
            EnvFilter::try_new(&from_env).map_err(|e| format!("RUST_LOG {from_env:?} is not a log filter: {e}"))?
        }
        _ => EnvFilter::try_new(filter).map_err(|e| format!("log filter {filter:?} does not parse: {e}"))?,
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init()
        .map_err(|e| format!("logging was already set up: {e}"))
}
