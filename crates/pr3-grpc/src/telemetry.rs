//! Logging and tracing set-up for the service binaries (libraries only emit
//! `tracing` events and spans).

use opentelemetry::trace::TracerProvider as _;
use opentelemetry_sdk::trace::SdkTracerProvider;
use tracing_subscriber::filter::LevelFilter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

/// Installs a human-readable log on stderr filtered by `filter` (an `EnvFilter`
/// directive such as `info` or `pose_service=debug,info`); `RUST_LOG`, when set,
/// wins. Returns an error naming the directive when it does not parse.
///
/// Beside the log, every span at INFO or above gets OpenTelemetry trace and span
/// ids (`tracing-opentelemetry` over the SDK's tracer), whatever the log shows, so
/// that the W3C trace context a service passes on (`crate::trace`) is never lost
/// to a quiet log filter. The spans are not exported (no collector is configured).
pub fn init_tracing(filter: &str) -> Result<(), String> {
    let filter = match std::env::var("RUST_LOG") {
        Ok(from_env) if !from_env.is_empty() => {
            EnvFilter::try_new(&from_env).map_err(|e| format!("RUST_LOG {from_env:?} is not a log filter: {e}"))?
        }
        _ => EnvFilter::try_new(filter).map_err(|e| format!("log filter {filter:?} does not parse: {e}"))?,
    };
    let provider = SdkTracerProvider::builder().build();
    let tracer = provider.tracer("pr3");
    opentelemetry::global::set_tracer_provider(provider);
    // Colours for a terminal only: a log file or a collector gets plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::registry()
        .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_ansi(ansi).with_filter(filter))
        .with(tracing_opentelemetry::layer().with_tracer(tracer).with_filter(LevelFilter::INFO))
        .try_init()
        .map_err(|e| format!("logging was already set up: {e}"))
}
