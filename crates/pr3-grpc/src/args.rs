//! The command-line block every service binary flattens into its own flags.

use std::net::SocketAddr;
use std::time::Duration;

/// Where a service listens and the limits every call is held to.
#[derive(Clone, Debug, clap::Args)]
pub struct GrpcServerArgs {
    /// Address to serve gRPC on, HOST:PORT (port 0: any free port, printed at start).
    #[arg(long, env = "PR3_LISTEN", default_value = "127.0.0.1:50052")]
    pub listen: SocketAddr,
    /// Longest a call may take when the caller sets no shorter deadline (for
    /// example `30s`, `500ms`); a call past it is answered DEADLINE_EXCEEDED.
    #[arg(long, env = "PR3_REQUEST_TIMEOUT", default_value = "30s", value_parser = humantime::parse_duration)]
    pub request_timeout: Duration,
    /// Most calls in progress at once over all connections; a call beyond them is
    /// answered RESOURCE_EXHAUSTED at once rather than queued (load shedding).
    #[arg(long, env = "PR3_MAX_CONCURRENT_REQUESTS", default_value_t = 256)]
    pub max_concurrent_requests: usize,
    /// What to log, as a tracing filter (`info`, `debug`, `pose_service=debug,info`);
    /// RUST_LOG wins when set.
    #[arg(long, env = "PR3_LOG", default_value = "info")]
    pub log_filter: String,
}

/// The limits [`crate::GrpcServer::serve`] applies to every call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServerLimits {
    /// See [`GrpcServerArgs::request_timeout`].
    pub request_timeout: Duration,
    /// See [`GrpcServerArgs::max_concurrent_requests`].
    pub max_concurrent_requests: usize,
}

impl Default for ServerLimits {
    fn default() -> Self {
        Self { request_timeout: Duration::from_secs(30), max_concurrent_requests: 256 }
    }
}

impl From<&GrpcServerArgs> for ServerLimits {
    fn from(args: &GrpcServerArgs) -> Self {
        Self { request_timeout: args.request_timeout, max_concurrent_requests: args.max_concurrent_requests }
    }
}
