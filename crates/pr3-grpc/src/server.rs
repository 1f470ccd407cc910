//! The server every PR3 service runs: its own gRPC services plus health and
//! reflection, behind the shared layers, until a shutdown signal, then draining.

use crate::deadline::DeadlineLayer;
use crate::ServerLimits;
use std::future::Future;
use tokio::net::TcpListener;
use tonic::service::Routes;
use tonic::transport::server::TcpIncoming;
use tonic_health::server::HealthReporter;
use tonic_health::ServingStatus;
use tower::limit::GlobalConcurrencyLimitLayer;
use tower::load_shed::LoadShedLayer;

/// The largest request or response message, either way: a full-resolution PNG
/// with room to spare (gRPC's default of 4 MiB is too small for camera images).
pub const MAX_MESSAGE_BYTES: usize = 32 * 1024 * 1024;

/// What every server serves besides its own services.
const SHARED_SERVICES: [&str; 3] =
    ["grpc.health.v1.Health", "grpc.reflection.v1.ServerReflection", "grpc.reflection.v1alpha.ServerReflection"];

/// Why a server could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("cannot build the reflection service from the descriptor set: {0}")]
    Reflection(String),
    #[error("gRPC server failed: {0}")]
    Transport(#[from] tonic::transport::Error),
}

/// Health and readiness for a set of named gRPC services; see [`GrpcServer::serve`].
pub struct GrpcServer {
    health: HealthReporter,
    // Health's own route (its server type is opaque, so it is kept routed).
    routes: Routes,
    names: Vec<&'static str>,
}

/// The handle a service uses to say it is ready (models loaded and warmed up,
/// database migrated) or not.
#[derive(Clone)]
pub struct Readiness {
    health: HealthReporter,
    names: Vec<&'static str>,
}

impl Readiness {
    /// Reports every service of the server, and the server as a whole (""), as
    /// `status`.
    pub async fn set(&self, status: ServingStatus) {
        for name in self.names.iter().copied().chain([""]) {
            self.health.set_service_status(name, status).await;
        }
    }

    /// SERVING.
    pub async fn ready(&self) {
        self.set(ServingStatus::Serving).await
    }

    /// NOT_SERVING.
    pub async fn not_ready(&self) {
        self.set(ServingStatus::NotServing).await
    }
}

impl GrpcServer {
    /// A server for the services named `names` (their `NamedService::NAME`), all
    /// reported NOT_SERVING until [`Readiness::ready`].
    pub async fn new(names: &[&'static str]) -> Self {
        let (health, health_service) = tonic_health::server::health_reporter();
        let server = Self { health, routes: Routes::new(health_service), names: names.to_vec() };
        server.readiness().not_ready().await;
        server
    }

    /// The readiness handle (cheap to clone; hand it to whatever loads the service).
    pub fn readiness(&self) -> Readiness {
        Readiness { health: self.health.clone(), names: self.names.clone() }
    }

    /// Serves the service's own gRPC services (`add_services` adds them to the
    /// routes), health and reflection v1 and v1alpha on `listener` until `shutdown`
    /// resolves; then reports
    /// NOT_SERVING, stops accepting and lets calls in progress finish.
    ///
    /// Every call runs in its own tracing span (`grpc` with the method's path and
    /// the trace id; a child of the caller's span when it sent a `traceparent`),
    /// under a deadline ([`crate::Deadline`]), and counts against
    /// `limits.max_concurrent_requests` over all connections; beyond it a call is
    /// answered RESOURCE_EXHAUSTED at once (load shedding, not queueing: a queue
    /// the caller cannot see only turns into timeouts).
    pub async fn serve(
        self,
        add_services: impl FnOnce(Routes) -> Routes,
        listener: TcpListener,
        limits: ServerLimits,
        shutdown: impl Future<Output = ()>,
    ) -> Result<(), ServeError> {
        // The descriptor set describes every PR3 service; a server advertises only
        // the ones it serves (a listed service that answers UNIMPLEMENTED misleads).
        let advertised: Vec<&str> = self.names.iter().copied().chain(SHARED_SERVICES).collect();
        let reflection = || {
            advertised.iter().fold(
                tonic_reflection::server::Builder::configure()
                    .register_encoded_file_descriptor_set(pr3_proto::v1::FILE_DESCRIPTOR_SET)
                    .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET),
                |builder, name| builder.with_service_name(*name),
            )
        };
        let reflection_error = |e: tonic_reflection::server::Error| ServeError::Reflection(e.to_string());
        // Both versions: grpcurl 1.8 and Python's grpcio-reflection ask v1alpha only.
        let reflection_v1alpha = reflection().build_v1alpha().map_err(reflection_error)?;
        let reflection_v1 = reflection().build_v1().map_err(reflection_error)?;
        let readiness = self.readiness();
        let routes = add_services(self.routes).add_service(reflection_v1).add_service(reflection_v1alpha);

        let drain = async move {
            shutdown.await;
            readiness.not_ready().await;
        };
        // No Nagle: a small reply would otherwise wait for the client's delayed ACK (40 ms).
        let incoming = TcpIncoming::from(listener).with_nodelay(Some(true));
        tonic::transport::Server::builder()
            .trace_fn(|request| {
                // The caller's W3C trace context, if it sent one, is the call's parent.
                let span =
                    tracing::info_span!("grpc", method = %request.uri().path(), trace_id = tracing::field::Empty);
                crate::trace::extract(request.headers(), &span);
                if let Some(id) = span.in_scope(crate::trace::current_trace_id) {
                    span.record("trace_id", tracing::field::display(id));
                }
                span
            })
            .layer(LoadShedLayer::new())
            .layer(GlobalConcurrencyLimitLayer::new(limits.max_concurrent_requests))
            .layer(DeadlineLayer::new(limits.request_timeout))
            .add_routes(routes)
            .serve_with_incoming_shutdown(incoming, drain)
            .await?;
        Ok(())
    }
}
