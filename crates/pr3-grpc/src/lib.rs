//! What every PR3 cell gRPC server shares, so that the four services behave alike:
//!
//! - [`GrpcServer`]: standard `grpc.health.v1` health (NOT_SERVING until the service
//!   says it is ready, and again while it drains), server reflection v1 and v1alpha
//!   built from `pr3_proto`'s descriptor set, one tracing span per call, and the
//!   cross-cutting limits as tower layers ([`ServerLimits`]);
//! - [`deadline`]: the caller's `grpc-timeout` (capped by the server's own limit)
//!   enforced with DEADLINE_EXCEEDED, and handed to handlers so that queued work
//!   whose caller has given up is dropped;
//! - [`status`]: statuses with `google.rpc` details (BadRequest field violations,
//!   ResourceInfo, PreconditionFailure), and INTERNAL with an opaque message;
//! - [`trace`]: W3C trace context passed on by clients and taken up by servers;
//! - [`shutdown_signal`] and [`init_tracing`] for the binaries.

pub mod args;
pub mod deadline;
pub mod server;
pub mod status;
mod telemetry;
pub mod time;
pub mod trace;

pub use args::{GrpcServerArgs, ServerLimits};
pub use deadline::Deadline;
pub use server::{GrpcServer, Readiness, ServeError, MAX_MESSAGE_BYTES};
pub use telemetry::init_tracing;

/// Resolves on SIGTERM (Kubernetes stopping a pod) or Ctrl-C, whichever comes
/// first: the signal to drain.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => tracing::info!("Ctrl-C: draining"),
        () = terminate => tracing::info!("SIGTERM: draining"),
    }
}
