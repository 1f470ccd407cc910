//! Deadlines as a tower layer: every call gets one, the caller's `grpc-timeout`
//! capped by the server's limit; past it the call is answered DEADLINE_EXCEEDED and
//! its handler future dropped. Handlers find the [`Deadline`] in the request's
//! extensions and pass it to work they queue, so that a queue drops what nobody
//! waits for any more.
//!
//! tonic's own timeout answers CANCELLED, which tells a client it gave up itself;
//! this layer sits inside it and fires a little earlier, so callers see the code the
//! gRPC spec gives an expired deadline.

use pin_project_lite::pin_project;
use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::time::{Instant, Sleep};
use tonic::Status;

/// How much earlier than the caller's own deadline this layer answers, so that its
/// DEADLINE_EXCEEDED is sent before tonic's outer timeout (the same deadline)
/// answers CANCELLED.
const ANSWER_MARGIN: Duration = Duration::from_millis(2);

/// The instant by which a call must be answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Deadline(pub Instant);

impl Deadline {
    /// The deadline of a tonic request, if it passed through [`DeadlineLayer`].
    pub fn of<T>(request: &tonic::Request<T>) -> Option<Self> {
        request.extensions().get::<Self>().copied()
    }

    /// Whether it has passed.
    pub fn passed(&self) -> bool {
        Instant::now() >= self.0
    }
}

/// Layer that enforces [`Deadline`]s; `server_timeout` caps every call.
#[derive(Clone, Copy, Debug)]
pub struct DeadlineLayer {
    server_timeout: Duration,
}

impl DeadlineLayer {
    pub fn new(server_timeout: Duration) -> Self {
        Self { server_timeout }
    }
}

impl<S> tower::Layer<S> for DeadlineLayer {
    type Service = DeadlineService<S>;
    fn layer(&self, inner: S) -> Self::Service {
        DeadlineService { inner, server_timeout: self.server_timeout }
    }
}

/// See [`DeadlineLayer`].
#[derive(Clone, Debug)]
pub struct DeadlineService<S> {
    inner: S,
    server_timeout: Duration,
}

impl<S, ReqBody, ResBody> tower::Service<http::Request<ReqBody>> for DeadlineService<S>
where
    S: tower::Service<http::Request<ReqBody>, Response = http::Response<ResBody>>,
    ResBody: Default,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = DeadlineFuture<S::Future>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut request: http::Request<ReqBody>) -> Self::Future {
        let asked = request.headers().get("grpc-timeout").and_then(|v| parse_grpc_timeout(v.to_str().ok()?));
        let timeout = asked.map_or(self.server_timeout, |t| t.min(self.server_timeout));
        let deadline = Instant::now() + timeout.saturating_sub(ANSWER_MARGIN);
        request.extensions_mut().insert(Deadline(deadline));
        DeadlineFuture {
            inner: self.inner.call(request),
            sleep: tokio::time::sleep_until(deadline),
            timeout,
            asked: asked.is_some(),
        }
    }
}

pin_project! {
    /// See [`DeadlineLayer`].
    pub struct DeadlineFuture<F> {
        #[pin]
        inner: F,
        #[pin]
        sleep: Sleep,
        timeout: Duration,
        asked: bool,
    }
}

impl<F, ResBody, E> Future for DeadlineFuture<F>
where
    F: Future<Output = Result<http::Response<ResBody>, E>>,
    ResBody: Default,
{
    type Output = Result<http::Response<ResBody>, E>;

    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let this = self.project();
        if let Poll::Ready(out) = this.inner.poll(cx) {
            return Poll::Ready(out);
        }
        match this.sleep.poll(cx) {
            Poll::Ready(()) => {
                let whose = if *this.asked { "the caller's deadline" } else { "the server's request timeout" };
                let status = Status::deadline_exceeded(format!("{whose} of {:?} passed", this.timeout));
                Poll::Ready(Ok(status.into_http()))
            }
            Poll::Pending => Poll::Pending,
        }
    }
}

/// Parses a `grpc-timeout` header value: at most 8 digits and a unit, H M S m u n
/// (the gRPC over HTTP/2 spec).
pub fn parse_grpc_timeout(value: &str) -> Option<Duration> {
    let (digits, unit) = value.split_at(value.len().checked_sub(1)?);
    if digits.is_empty() || digits.len() > 8 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n * 3600),
        "M" => Duration::from_secs(n * 60),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeouts_parse_by_the_spec() {
        assert_eq!(parse_grpc_timeout("250m"), Some(Duration::from_millis(250)));
        assert_eq!(parse_grpc_timeout("3S"), Some(Duration::from_secs(3)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("99999999n"), Some(Duration::from_nanos(99_999_999)));
        assert_eq!(parse_grpc_timeout("123456789S"), None, "nine digits");
        assert_eq!(parse_grpc_timeout("5x"), None);
        assert_eq!(parse_grpc_timeout("S"), None);
        assert_eq!(parse_grpc_timeout(""), None);
    }
}
