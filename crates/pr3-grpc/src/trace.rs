//! W3C trace context (`traceparent`, `tracestate`) across the cell's services, so
//! that one inspection is one trace: a client puts the current span's context on
//! its outgoing calls (`inject`), every server makes the context it receives the
//! parent of the call's span (`extract`, used by the server set-up). The spans are
//! `tracing` spans; `tracing-opentelemetry` gives them OpenTelemetry trace and span
//! ids (see `telemetry::init_tracing`).

use opentelemetry::propagation::{Extractor, Injector, TextMapPropagator};
use opentelemetry::trace::TraceContextExt;
use opentelemetry_sdk::propagation::TraceContextPropagator;
use tonic::metadata::{MetadataKey, MetadataMap, MetadataValue};
use tracing_opentelemetry::OpenTelemetrySpanExt;

struct MetadataInjector<'a>(&'a mut MetadataMap);

impl Injector for MetadataInjector<'_> {
    fn set(&mut self, key: &str, value: String) {
        if let (Ok(key), Ok(value)) = (MetadataKey::from_bytes(key.as_bytes()), MetadataValue::try_from(&value)) {
            self.0.insert(key, value);
        }
    }
}

struct HeaderExtractor<'a>(&'a http::HeaderMap);

impl Extractor for HeaderExtractor<'_> {
    fn get(&self, key: &str) -> Option<&str> {
        self.0.get(key).and_then(|v| v.to_str().ok())
    }

    fn keys(&self) -> Vec<&str> {
        self.0.keys().map(|k| k.as_str()).collect()
    }
}

/// Puts the current span's trace context on an outgoing request's metadata.
pub fn inject(metadata: &mut MetadataMap) {
    let context = tracing::Span::current().context();
    TraceContextPropagator::new().inject_context(&context, &mut MetadataInjector(metadata));
}

/// Makes the trace context of `headers` (if any) the parent of `span`.
pub fn extract(headers: &http::HeaderMap, span: &tracing::Span) {
    let parent = TraceContextPropagator::new().extract(&HeaderExtractor(headers));
    if parent.span().span_context().is_valid() {
        let _ = span.set_parent(parent);
    }
}

/// The current span's trace id (32 hex digits), if it has one.
pub fn current_trace_id() -> Option<String> {
    let context = tracing::Span::current().context();
    let span = context.span();
    let span_context = span.span_context();
    span_context.is_valid().then(|| span_context.trace_id().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use opentelemetry::trace::TracerProvider as _;
    use tracing_subscriber::layer::SubscriberExt;

    fn subscriber() -> impl tracing::Subscriber + Send + Sync {
        let tracer = opentelemetry_sdk::trace::SdkTracerProvider::builder().build().tracer("test");
        tracing_subscriber::registry().with(tracing_opentelemetry::layer().with_tracer(tracer))
    }

    #[test]
    fn a_server_span_joins_the_trace_its_caller_sent() {
        tracing::subscriber::with_default(subscriber(), || {
            let client = tracing::info_span!("client");
            let (sent, caller_trace) = client.in_scope(|| {
                let mut metadata = MetadataMap::new();
                inject(&mut metadata);
                (metadata, current_trace_id().expect("the client's span has a trace"))
            });
            let traceparent = sent.get("traceparent").expect("traceparent sent").to_str().unwrap().to_owned();
            // version-traceid-spanid-flags, the trace id the caller's.
            let parts: Vec<&str> = traceparent.split('-').collect();
            assert_eq!((parts.len(), parts[0], parts[1]), (4, "00", caller_trace.as_str()), "{traceparent}");

            let headers = sent.into_headers();
            let server = tracing::info_span!("grpc");
            extract(&headers, &server);
            assert_eq!(server.in_scope(current_trace_id), Some(caller_trace.clone()));

            // Without a traceparent the server's span starts a trace of its own.
            let alone = tracing::info_span!("grpc");
            extract(&http::HeaderMap::new(), &alone);
            let own = alone.in_scope(current_trace_id).expect("a trace of its own");
            assert_ne!(own, caller_trace);
        });
    }
}
