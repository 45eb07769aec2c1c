//! Our accept loop, instead of `axum::serve`: one per listener (REST, gRPC, metrics), with the
//! limits a service on a plant network needs against slow or abandoned clients
//! (docs/operations.md "Connections", D-serve-13).
//!
//! - hyper-util's auto builder (HTTP/1.1 and HTTP/2 prior knowledge) **with a timer**, so
//!   hyper's header-read timeout fires: it covers a new connection's first bytes, every request
//!   head, and an idle HTTP/1 keep-alive connection (the clock restarts after each response).
//! - Per connection, our own idle timer (no request in flight for `idle_timeout`: hyper has
//!   none for HTTP/2), an optional maximum age, and the service's drain; each starts a graceful
//!   close (GOAWAY on HTTP/2, `Connection: close` on HTTP/1) that is cut after `drain_grace`.
//! - A cap on open connections: over it a connection is accepted and reset at once (the client
//!   sees "connection reset"), so a flood cannot exhaust the process's file descriptors.
//! - A body-read limit per request: REST bodies must arrive whole within a deadline (else 408),
//!   gRPC request streams may pause between messages at most an idle time (else
//!   DEADLINE_EXCEEDED for that call).

use std::convert::Infallible;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, ready};
use std::time::Duration;

use axum::Router;
use axum::body::{Body, Bytes};
use axum::http::{HeaderValue, Request, Response, Version, header};
use http_body::{Frame, SizeHint};
use hyper::body::Incoming;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use prometheus::{IntCounterVec, IntGauge, IntGaugeVec};
use thiserror::Error;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, watch};
use tokio::task::JoinSet;
use tokio::time::{Instant, Sleep, sleep_until};
use tower::ServiceExt;

use super::config::ServeConfig;
use super::grpc::metered::MeteredMessages;
use super::memory::{MemoryBudget, Reservation};
use super::protocol::Protocol;
use super::telemetry::Metrics;
use super::tls::{HANDSHAKE_RECORD, Tls};

/// How long a request body may take to arrive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BodyTimeout {
    /// No limit.
    None,
    /// The whole body within this time of the request head (REST).
    Total(Duration),
    /// At most this long between two frames (gRPC request streams).
    Idle(Duration),
}

/// The connection settings of one listener.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ConnectionPolicy {
    /// The listener's name: the `listener` label of the connection metrics.
    pub name: &'static str,
    /// hyper's header-read timeout (also the HTTP/1 keep-alive idle time); `None`: none.
    pub header_read_timeout: Option<Duration>,
    /// No request in flight for this long closes the connection gracefully.
    pub idle_timeout: Option<Duration>,
    /// A connection older than this is closed gracefully (±10 %, so clients do not reconnect
    /// together).
    pub max_age: Option<Duration>,
    /// How long a graceful close started by the idle timer, the age or the drain may take
    /// before the connection is cut.
    pub drain_grace: Duration,
    /// The body-read limit.
    pub body: BodyTimeout,
    /// Largest request head: HTTP/2's `max_header_list_size`, HTTP/1's read buffer (≥ 8 KiB).
    pub max_header_bytes: u32,
    /// HTTP/2 `max_concurrent_streams`.
    pub max_concurrent_streams: u32,
    /// HTTP/2 streams reset by the client before we accepted them (the rapid-reset guard).
    pub max_pending_accept_reset_streams: usize,
    /// HTTP/2 streams we may reset for the client's protocol errors before closing.
    pub max_local_error_reset_streams: usize,
    /// HTTP/2 keep-alive ping interval; `None`: no pings.
    pub keepalive_interval: Option<Duration>,
    /// How long a keep-alive ping may wait for its answer.
    pub keepalive_timeout: Duration,
    /// gRPC framing: request bodies are length-prefixed messages of at most this many bytes,
    /// each charged to the memory budget from its prefix. `None`: REST bodies, charged by
    /// the handlers that read them.
    pub grpc_max_message: Option<usize>,
}

/// The largest gRPC message tonic decodes: the body limit plus room for the envelope.
pub(crate) fn grpc_max_message(max_body_bytes: usize) -> usize {
    max_body_bytes.saturating_add(64 * 1024)
}

/// A duration in ms from the configuration, 0 meaning none.
fn millis(ms: u64) -> Option<Duration> {
    (ms > 0).then(|| Duration::from_millis(ms))
}

impl ConnectionPolicy {
    /// The REST listener's policy: bodies within `body_read_timeout_ms` in total.
    pub(crate) fn rest(c: &ServeConfig) -> Self {
        let body = millis(c.body_read_timeout_ms).map_or(BodyTimeout::None, BodyTimeout::Total);
        Self::from_config("http", c, body)
    }

    /// The gRPC listener's policy: request streams may pause `grpc_body_idle_timeout_ms`.
    pub(crate) fn grpc(c: &ServeConfig) -> Self {
        let body = millis(c.grpc_body_idle_timeout_ms).map_or(BodyTimeout::None, BodyTimeout::Idle);
        Self {
            grpc_max_message: Some(grpc_max_message(c.max_body_bytes)),
            ..Self::from_config("grpc", c, body)
        }
    }

    /// The metrics listener's policy: the REST one under its own name.
    pub(crate) fn metrics(c: &ServeConfig) -> Self {
        Self {
            name: "metrics",
            ..Self::rest(c)
        }
    }

    fn from_config(name: &'static str, c: &ServeConfig, body: BodyTimeout) -> Self {
        Self {
            name,
            header_read_timeout: millis(c.header_read_timeout_ms),
            idle_timeout: millis(c.idle_timeout_ms),
            max_age: (c.max_connection_age_s > 0.0)
                .then(|| Duration::from_secs_f64(c.max_connection_age_s)),
            drain_grace: Duration::from_secs_f64(c.connection_drain_grace_s),
            body,
            max_header_bytes: c.max_header_bytes,
            max_concurrent_streams: c.http2_max_concurrent_streams,
            max_pending_accept_reset_streams: c.http2_max_pending_accept_reset_streams,
            max_local_error_reset_streams: c.http2_max_local_error_reset_streams,
            keepalive_interval: millis(c.http2_keepalive_interval_ms),
            keepalive_timeout: Duration::from_millis(c.http2_keepalive_timeout_ms),
            grpc_max_message: None,
        }
    }

    /// hyper-util's connection builder for this policy, with a timer on both protocols.
    fn builder(&self) -> auto::Builder<TokioExecutor> {
        let mut b = auto::Builder::new(TokioExecutor::new());
        b.http1()
            .timer(TokioTimer::new())
            .header_read_timeout(self.header_read_timeout)
            .max_buf_size((self.max_header_bytes as usize).max(8192));
        b.http2()
            .timer(TokioTimer::new())
            .max_concurrent_streams(self.max_concurrent_streams)
            .max_pending_accept_reset_streams(self.max_pending_accept_reset_streams)
            .max_local_error_reset_streams(self.max_local_error_reset_streams)
            .max_header_list_size(self.max_header_bytes)
            .keep_alive_interval(self.keepalive_interval)
            .keep_alive_timeout(self.keepalive_timeout);
        b
    }
}

/// The connection metrics, by `listener` (docs/operations.md lists them).
#[derive(Clone)]
pub(crate) struct ConnectionMetrics {
    /// Open connections.
    pub open: IntGaugeVec,
    /// Connections reset at once because the cap was reached.
    pub refused: IntCounterVec,
    /// Connections closed, by `reason` ([`Close::label`]).
    pub closed: IntCounterVec,
}

impl From<&Metrics> for ConnectionMetrics {
    fn from(m: &Metrics) -> Self {
        Self {
            open: m.connections_open.clone(),
            refused: m.connections_refused.clone(),
            closed: m.connection_closes.clone(),
        }
    }
}

/// Every `reason` of `aranet_connection_closes_total`: how connections ended ([`Close`]) and
/// why we started graceful closes ([`Drain`]). Each is exported from the start, at 0.
pub(crate) const CLOSE_REASONS: [&str; 9] = [
    "closed",
    "error",
    "header_timeout",
    "drain_timeout",
    "plaintext",
    "tls_handshake",
    "idle",
    "max_age",
    "shutdown",
];

/// Why a connection ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Close {
    /// The client closed it, or our graceful close completed.
    Closed,
    /// A protocol or I/O error.
    Error,
    /// No request head within the header-read timeout.
    HeaderTimeout,
    /// A graceful close did not complete within the drain grace.
    DrainTimeout,
    /// Bytes that are not a TLS handshake on a TLS listener: closed unanswered.
    Plaintext,
    /// The TLS handshake failed (a refused client certificate, say) or timed out.
    TlsHandshake,
}

impl Close {
    fn label(self) -> &'static str {
        match self {
            Close::Closed => "closed",
            Close::Error => "error",
            Close::HeaderTimeout => "header_timeout",
            Close::DrainTimeout => "drain_timeout",
            Close::Plaintext => "plaintext",
            Close::TlsHandshake => "tls_handshake",
        }
    }
}

/// Why we started to close a connection gracefully.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Drain {
    Idle,
    MaxAge,
    Shutdown,
}

impl Drain {
    fn label(self) -> &'static str {
        match self {
            Drain::Idle => "idle",
            Drain::MaxAge => "max_age",
            Drain::Shutdown => "shutdown",
        }
    }
}

/// What a listener's connections share beside their policy: the memory budget their requests
/// are charged to and, on a TLS listener, its certificates.
#[derive(Clone, Default)]
pub(crate) struct Resources {
    /// The memory budget (none: requests are not charged).
    pub memory: Option<Arc<MemoryBudget>>,
    /// TLS (none: plain TCP).
    pub tls: Option<Arc<Tls>>,
}

/// A listener's shared state: its policy, builder, metrics, memory budget and TLS.
struct Setup {
    policy: ConnectionPolicy,
    builder: auto::Builder<TokioExecutor>,
    metrics: ConnectionMetrics,
    resources: Resources,
}

/// Serves `app` on `listener` until `stop` turns true, then closes every connection gracefully
/// (each within its `drain_grace`) and returns once all are gone. `cap` bounds the open
/// connections (shared between listeners when the same semaphore is passed); with a memory
/// budget, every request gets a [`Reservation`] of it in its extensions, held until its answer
/// is sent; with TLS, every connection is a TLS one.
pub(crate) async fn serve(
    listener: TcpListener,
    app: Router,
    policy: ConnectionPolicy,
    cap: Option<Arc<Semaphore>>,
    metrics: ConnectionMetrics,
    resources: Resources,
    mut stop: watch::Receiver<bool>,
) {
    let setup = Arc::new(Setup {
        builder: policy.builder(),
        policy,
        metrics,
        resources,
    });
    let name = setup.policy.name;
    setup.metrics.open.with_label_values(&[name]);
    setup.metrics.refused.with_label_values(&[name]);
    for reason in CLOSE_REASONS {
        setup.metrics.closed.with_label_values(&[name, reason]);
    }
    let mut connections = JoinSet::new();
    loop {
        let tcp = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((tcp, _)) => tcp,
                Err(e) => {
                    accept_failed(name, e).await;
                    continue;
                }
            },
            () = stopped(&mut stop) => break,
            Some(_) = connections.join_next(), if !connections.is_empty() => continue,
        };
        let permit = match &cap {
            None => None,
            Some(cap) => match Arc::clone(cap).try_acquire_owned() {
                Ok(permit) => Some(permit),
                Err(_) => {
                    setup.metrics.refused.with_label_values(&[name]).inc();
                    // Reset rather than FIN: the client learns at once, not after a timeout.
                    let _ = tcp.set_zero_linger();
                    continue;
                }
            },
        };
        let _ = tcp.set_nodelay(true);
        connections.spawn(connection(
            tcp,
            app.clone(),
            Arc::clone(&setup),
            stop.clone(),
            permit,
        ));
    }
    drop(listener);
    while connections.join_next().await.is_some() {}
}

/// After a failed `accept`: nothing for a connection the client already gave up; otherwise
/// (out of file descriptors, say) log and wait a second rather than spin.
async fn accept_failed(listener: &str, e: std::io::Error) {
    use std::io::ErrorKind::{ConnectionAborted, ConnectionRefused, ConnectionReset};
    if matches!(
        e.kind(),
        ConnectionRefused | ConnectionAborted | ConnectionReset
    ) {
        return;
    }
    tracing::error!(listener, error = %e, "accept failed");
    tokio::time::sleep(Duration::from_secs(1)).await;
}

/// Resolves once `stop` turns true (or its sender is gone).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}

/// Sleeps until `at`, forever when `None`.
async fn until(at: Option<Instant>) {
    match at {
        Some(at) => sleep_until(at).await,
        None => std::future::pending().await,
    }
}

/// `d` shortened or lengthened by up to 10 %, at random.
fn jittered(d: Duration) -> Duration {
    d.mul_f64(rand::random_range(0.9..=1.1))
}

/// Serves one connection until it ends: on a TLS listener after the handshake, which must
/// come within the header-read timeout (bytes that do not start one are left unanswered).
async fn connection(
    tcp: TcpStream,
    app: Router,
    setup: Arc<Setup>,
    mut stop: watch::Receiver<bool>,
    _permit: Option<OwnedSemaphorePermit>,
) {
    let name = setup.policy.name;
    let _open = OpenConnection::count(setup.metrics.open.with_label_values(&[name]));
    let Some(tls) = setup.resources.tls.clone() else {
        return drive(tcp, app, &setup, stop).await;
    };
    let handshake = async {
        let mut first = [0u8; 1];
        match tcp.peek(&mut first).await {
            Ok(1) if first[0] == HANDSHAKE_RECORD => {}
            _ => return Err(Close::Plaintext),
        }
        tls.acceptor().accept(tcp).await.map_err(|e| {
            tracing::debug!(listener = name, error = %e, "TLS handshake failed");
            Close::TlsHandshake
        })
    };
    let limit = setup.policy.header_read_timeout.unwrap_or(Duration::MAX);
    let outcome = tokio::select! {
        done = tokio::time::timeout(limit, handshake) => done.unwrap_or(Err(Close::TlsHandshake)),
        () = stopped(&mut stop) => return,
    };
    match outcome {
        Ok(stream) => drive(stream, app, &setup, stop).await,
        Err(close) => setup
            .metrics
            .closed
            .with_label_values(&[name, close.label()])
            .inc(),
    }
}

/// Serves one connection's HTTP until it ends, closing it gracefully on idle, age or drain.
async fn drive<I>(io: I, app: Router, setup: &Setup, mut stop: watch::Receiver<bool>)
where
    I: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    let name = setup.policy.name;
    let activity = Arc::new(Activity::new());
    let service = ConnectionService {
        app,
        activity: Arc::clone(&activity),
        body: setup.policy.body,
        memory: setup.resources.memory.clone(),
        grpc_max_message: setup.policy.grpc_max_message,
    };
    let conn = setup.builder.serve_connection(
        TokioIo::new(io),
        hyper::service::service_fn(move |r| service.call(r)),
    );
    let mut conn = std::pin::pin!(conn);
    let age = setup.policy.max_age.map(|a| Instant::now() + jittered(a));
    let mut cut: Option<Instant> = None;
    let close = loop {
        let drain = tokio::select! {
            result = conn.as_mut() => break match result {
                Ok(()) => Close::Closed,
                Err(e) if is_header_timeout(e.as_ref()) => Close::HeaderTimeout,
                Err(_) => Close::Error,
            },
            () = until(cut) => break Close::DrainTimeout,
            () = stopped(&mut stop), if cut.is_none() => Drain::Shutdown,
            () = until(age), if cut.is_none() => Drain::MaxAge,
            () = activity.idle_for(setup.policy.idle_timeout), if cut.is_none() => Drain::Idle,
        };
        setup
            .metrics
            .closed
            .with_label_values(&[name, drain.label()])
            .inc();
        activity.draining.store(true, Ordering::Release);
        conn.as_mut().graceful_shutdown();
        cut = Some(Instant::now() + setup.policy.drain_grace);
    };
    if close != Close::Closed || cut.is_none() {
        setup
            .metrics
            .closed
            .with_label_values(&[name, close.label()])
            .inc();
    }
}

/// Counts a connection in `aranet_connections_open` while it lives (also when its task is
/// aborted at the end of the shutdown grace).
struct OpenConnection(IntGauge);

impl OpenConnection {
    fn count(gauge: IntGauge) -> Self {
        gauge.inc();
        Self(gauge)
    }
}

impl Drop for OpenConnection {
    fn drop(&mut self) {
        self.0.dec();
    }
}

/// Whether a connection's error is hyper's header-read timeout.
fn is_header_timeout(e: &(dyn std::error::Error + 'static)) -> bool {
    find_source::<hyper::Error>(e).is_some_and(hyper::Error::is_timeout)
}

/// The first error of type `T` in `e`'s source chain, `e` included.
pub(crate) fn find_source<'a, T: std::error::Error + 'static>(
    e: &'a (dyn std::error::Error + 'static),
) -> Option<&'a T> {
    std::iter::successors(Some(e), |e| e.source()).find_map(|e| e.downcast_ref::<T>())
}

/// Requests in flight on one connection, and since when it has been idle.
struct Activity {
    active: AtomicUsize,
    idle_since: Mutex<Instant>,
    /// Set once a graceful close started: HTTP/1 answers then say `Connection: close`.
    draining: AtomicBool,
}

impl Activity {
    fn new() -> Self {
        Self {
            active: AtomicUsize::new(0),
            idle_since: Mutex::new(Instant::now()),
            draining: AtomicBool::new(false),
        }
    }

    /// Counts a request as in flight until the guard drops (with its response body).
    fn begin(self: &Arc<Self>) -> ActiveGuard {
        self.active.fetch_add(1, Ordering::AcqRel);
        ActiveGuard(Arc::clone(self))
    }

    fn idle_since(&self) -> Instant {
        *self.idle_since.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Resolves once no request has been in flight for `d` (never when `None`).
    async fn idle_for(&self, d: Option<Duration>) {
        let Some(d) = d else {
            return std::future::pending().await;
        };
        loop {
            let at = if self.active.load(Ordering::Acquire) == 0 {
                self.idle_since() + d
            } else {
                Instant::now() + d
            };
            if Instant::now() >= at && self.active.load(Ordering::Acquire) == 0 {
                return;
            }
            sleep_until(at).await;
        }
    }
}

/// A request in flight; dropping it makes the connection idle when it was the last.
struct ActiveGuard(Arc<Activity>);

impl Drop for ActiveGuard {
    fn drop(&mut self) {
        if self.0.active.fetch_sub(1, Ordering::AcqRel) == 1 {
            *self.0.idle_since.lock().unwrap_or_else(|e| e.into_inner()) = Instant::now();
        }
    }
}

/// The per-request service of one connection: the body limit, activity tracking, the memory
/// reservation and the router.
#[derive(Clone)]
struct ConnectionService {
    app: Router,
    activity: Arc<Activity>,
    body: BodyTimeout,
    memory: Option<Arc<MemoryBudget>>,
    grpc_max_message: Option<usize>,
}

impl ConnectionService {
    fn call(
        &self,
        req: Request<Incoming>,
    ) -> impl Future<Output = Result<Response<Body>, Infallible>> + Send + use<> {
        let guard = self.activity.begin();
        let http1 = req.version() <= Version::HTTP_11;
        let protocol = if self.grpc_max_message.is_some() {
            Protocol::Grpc
        } else {
            Protocol::Rest
        };
        let reservation = self.memory.as_ref().map(|m| Arc::new(m.reserve(protocol)));
        let mut req = req.map(|b| {
            let timed = TimedBody::new(b, self.body);
            match (&reservation, self.grpc_max_message) {
                (Some(r), Some(max)) => Body::new(MeteredMessages::new(timed, Arc::clone(r), max)),
                _ => Body::new(timed),
            }
        });
        if let Some(r) = &reservation {
            req.extensions_mut().insert(Arc::clone(r));
        }
        let app = self.app.clone();
        let activity = Arc::clone(&self.activity);
        async move {
            let mut response = app.oneshot(req).await?;
            if http1 && activity.draining.load(Ordering::Acquire) {
                // hyper stops keep-alive on a graceful close but does not tell the client.
                response
                    .headers_mut()
                    .insert(header::CONNECTION, HeaderValue::from_static("close"));
            }
            Ok(response.map(|b| {
                Body::new(Guarded {
                    inner: b,
                    _guard: guard,
                    _reservation: reservation,
                })
            }))
        }
    }
}

/// A response body that keeps its request counted as in flight, and its memory reserved,
/// until it is sent or dropped.
struct Guarded {
    inner: Body,
    _guard: ActiveGuard,
    _reservation: Option<Arc<Reservation>>,
}

impl http_body::Body for Guarded {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// A request body that did not arrive within the REST body deadline.
#[derive(Debug, Error)]
#[error("the request body did not arrive within {0} ms")]
pub(crate) struct BodyTimedOut(pub u64);

/// A request body under a [`BodyTimeout`].
struct TimedBody<B> {
    inner: B,
    limit: BodyTimeout,
    /// The running deadline, armed at the head (total) or at the first poll (idle).
    sleep: Option<Pin<Box<Sleep>>>,
}

impl<B> TimedBody<B> {
    fn new(inner: B, limit: BodyTimeout) -> Self {
        let sleep = match limit {
            BodyTimeout::Total(d) => Some(Box::pin(tokio::time::sleep(d))),
            BodyTimeout::None | BodyTimeout::Idle(_) => None,
        };
        Self {
            inner,
            limit,
            sleep,
        }
    }

    /// The error a timed-out body ends with: a gRPC status the call reports, or
    /// [`BodyTimedOut`], which REST answers with 408.
    fn timed_out(&self) -> axum::BoxError {
        match self.limit {
            BodyTimeout::Idle(d) => Box::new(tonic::Status::deadline_exceeded(format!(
                "no request data for {} ms",
                d.as_millis()
            ))),
            BodyTimeout::Total(d) => Box::new(BodyTimedOut(d.as_millis() as u64)),
            // No sleep is armed without a limit.
            BodyTimeout::None => Box::new(BodyTimedOut(0)),
        }
    }
}

impl<B> http_body::Body for TimedBody<B>
where
    B: http_body::Body<Data = Bytes> + Unpin,
    B::Error: Into<axum::BoxError>,
{
    type Data = Bytes;
    type Error = axum::BoxError;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::BoxError>>> {
        let this = &mut *self;
        // A deadline, once passed, holds even when the next bytes are already here.
        if matches!(this.limit, BodyTimeout::Total(_))
            && this
                .sleep
                .as_ref()
                .is_some_and(|s| Instant::now() >= s.deadline())
        {
            return Poll::Ready(Some(Err(this.timed_out())));
        }
        if let Poll::Ready(frame) = Pin::new(&mut this.inner).poll_frame(cx) {
            if let (BodyTimeout::Idle(d), Some(sleep)) = (this.limit, this.sleep.as_mut()) {
                sleep.as_mut().reset(Instant::now() + d);
            }
            return Poll::Ready(frame.map(|f| f.map_err(Into::into)));
        }
        if this.sleep.is_none()
            && let BodyTimeout::Idle(d) = this.limit
        {
            this.sleep = Some(Box::pin(tokio::time::sleep(d)));
        }
        match this.sleep.as_mut() {
            Some(sleep) => {
                ready!(sleep.as_mut().poll(cx));
                Poll::Ready(Some(Err(this.timed_out())))
            }
            None => Poll::Pending,
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use http_body::Body as _;

    const D: Duration = Duration::from_millis(150);

    /// Whether `f` finishes within `within`.
    async fn done_within(f: impl Future, within: Duration) -> bool {
        tokio::time::timeout(within, f).await.is_ok()
    }

    #[tokio::test]
    async fn a_connection_is_idle_only_after_its_last_request_ends() {
        let activity = Arc::new(Activity::new());
        let guard = activity.begin();
        // Busy: not idle, however long.
        assert!(!done_within(activity.idle_for(Some(D)), 3 * D).await);
        let second = activity.begin();
        drop(guard);
        assert!(!done_within(activity.idle_for(Some(D)), 2 * D).await);
        drop(second);
        // Idle from the last drop: not at once, but within the idle time (plus slack).
        let started = Instant::now();
        assert!(done_within(activity.idle_for(Some(D)), 4 * D).await);
        assert!(started.elapsed() >= D - Duration::from_millis(5));
        // No idle timeout: never.
        assert!(!done_within(activity.idle_for(None), 2 * D).await);
    }

    /// A body fed by hand through a channel.
    fn channel_body() -> (
        tokio::sync::mpsc::Sender<Result<Bytes, std::io::Error>>,
        Body,
    ) {
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        (
            tx,
            Body::from_stream(tokio_stream::wrappers::ReceiverStream::new(rx)),
        )
    }

    async fn next_frame(
        body: &mut TimedBody<Body>,
    ) -> Option<Result<Frame<Bytes>, axum::BoxError>> {
        std::future::poll_fn(|cx| Pin::new(&mut *body).poll_frame(cx)).await
    }

    #[tokio::test]
    async fn a_total_deadline_cuts_a_body_that_keeps_trickling() {
        let (tx, inner) = channel_body();
        let mut body = TimedBody::new(inner, BodyTimeout::Total(3 * D));
        let started = Instant::now();
        let error = loop {
            // A frame every third of D: an idle timer would never fire.
            let _ = tx.try_send(Ok(Bytes::from_static(b"x")));
            match tokio::time::timeout(D / 3, next_frame(&mut body)).await {
                Ok(Some(Ok(_))) | Err(_) => tokio::time::sleep(D / 3).await,
                Ok(Some(Err(e))) => break e,
                Ok(None) => panic!("the body ended"),
            }
        };
        assert!(started.elapsed() >= 3 * D - Duration::from_millis(5));
        let timed_out = error.downcast_ref::<BodyTimedOut>().expect("BodyTimedOut");
        assert_eq!(timed_out.0, (3 * D).as_millis() as u64);
    }

    #[tokio::test]
    async fn an_idle_timeout_passes_a_steady_stream_and_cuts_a_stalled_one() {
        let (tx, inner) = channel_body();
        let mut body = TimedBody::new(inner, BodyTimeout::Idle(D));
        for _ in 0..6 {
            tokio::time::sleep(D / 3).await;
            tx.send(Ok(Bytes::from_static(b"x"))).await.unwrap();
            let frame = next_frame(&mut body).await.unwrap().unwrap();
            assert_eq!(frame.into_data().unwrap(), "x");
        }
        // Six frames over 2 D went through; now the sender stalls.
        let error = next_frame(&mut body).await.unwrap().unwrap_err();
        let status = error
            .downcast_ref::<tonic::Status>()
            .expect("a gRPC status");
        assert_eq!(status.code(), tonic::Code::DeadlineExceeded);
        drop(tx);
    }

    #[tokio::test]
    async fn without_a_limit_the_body_ends_when_its_sender_does() {
        let (tx, inner) = channel_body();
        let mut body = TimedBody::new(inner, BodyTimeout::None);
        tx.send(Ok(Bytes::from_static(b"ab"))).await.unwrap();
        drop(tx);
        assert!(next_frame(&mut body).await.unwrap().is_ok());
        assert!(next_frame(&mut body).await.is_none());
        assert!(body.is_end_stream() || body.size_hint().upper().is_none());
    }

    #[test]
    fn every_close_and_drain_reason_is_exported() {
        let closes = [
            Close::Closed,
            Close::Error,
            Close::HeaderTimeout,
            Close::DrainTimeout,
            Close::Plaintext,
            Close::TlsHandshake,
        ];
        let drains = [Drain::Idle, Drain::MaxAge, Drain::Shutdown];
        let labels: Vec<&str> = closes
            .iter()
            .map(|c| c.label())
            .chain(drains.iter().map(|d| d.label()))
            .collect();
        assert_eq!(labels, CLOSE_REASONS);
    }

    #[test]
    fn jitter_stays_within_ten_percent() {
        for _ in 0..100 {
            let d = jittered(Duration::from_secs(100));
            assert!((90.0..=110.0).contains(&d.as_secs_f64()), "{d:?}");
        }
    }
}
