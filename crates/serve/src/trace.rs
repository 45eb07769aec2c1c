//! Logs and distributed traces (D-serve-18): the global `tracing` subscriber (pretty or JSON
//! log lines, filtered by `RUST_LOG`) and, with `otlp_endpoint`, an OpenTelemetry layer that
//! exports spans over OTLP/gRPC. W3C trace context (`traceparent`, `tracestate`) is read on
//! both listeners by one middleware and echoed on the answer.
//!
//! Spans: `request` per call (parent: the caller's `traceparent`), with children `queue`,
//! `preprocess`, `inference` and `postprocess` opened by the service and the batcher; each
//! batched forward is a root span `forward` linked to the request of every job it served.

use std::time::Duration;

use axum::extract::Request;
use axum::middleware::Next;
use axum::response::Response;
use opentelemetry::propagation::TextMapPropagator;
use opentelemetry::trace::{TraceContextExt, TracerProvider};
use opentelemetry_http::{HeaderExtractor, HeaderInjector};
use opentelemetry_otlp::WithExportConfig;
use opentelemetry_sdk::propagation::TraceContextPropagator;
use opentelemetry_sdk::trace::{Sampler, SdkTracerProvider};
use tracing::Instrument;
use tracing_opentelemetry::OpenTelemetrySpanExt;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

use super::config::LogFormat;

/// The W3C trace context header.
pub const TRACEPARENT: &str = "traceparent";

/// Where traces go.
#[derive(Debug, Clone)]
pub struct Otlp {
    /// The collector's OTLP/gRPC endpoint.
    pub endpoint: String,
    /// Share of new (root) traces kept.
    pub sample_ratio: f64,
}

/// Why tracing could not start.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The OTLP exporter could not be built (a malformed endpoint).
    #[error("OTLP exporter for {endpoint}: {source}")]
    Exporter {
        /// The endpoint asked for.
        endpoint: String,
        /// What the exporter said.
        source: opentelemetry_otlp::ExporterBuildError,
    },
}

/// Keeps the trace exporter alive; [`Tracing::shutdown`] flushes the spans not yet sent.
#[must_use = "dropping it without shutdown loses the last spans"]
pub struct Tracing {
    provider: Option<SdkTracerProvider>,
}

impl Tracing {
    /// Exports the spans still buffered and stops the exporter (waits 5 s at most).
    pub fn shutdown(self) {
        if let Some(provider) = self.provider
            && let Err(error) = provider.shutdown_with_timeout(Duration::from_secs(5))
        {
            tracing::warn!(%error, "trace exporter did not flush");
        }
    }
}

/// Installs the global subscriber: log lines in `format` on stderr (`RUST_LOG`, `info` by
/// default) and, with `otlp`, spans at `info` and above to the collector whatever `RUST_LOG`
/// says. Must run inside a Tokio runtime when `otlp` is set (the gRPC exporter's channel lives
/// there). A second install in one process (tests) keeps the first.
pub fn init(format: LogFormat, otlp: Option<&Otlp>) -> Result<Tracing, TraceError> {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt::layer().with_writer(std::io::stderr);
    let logs = match format {
        LogFormat::Json => logs.json().with_filter(filter).boxed(),
        LogFormat::Pretty => logs.with_filter(filter).boxed(),
    };
    let provider = otlp.map(provider).transpose()?;
    let spans = provider.as_ref().map(|p| {
        tracing_opentelemetry::layer()
            .with_tracer(p.tracer("aranet"))
            .with_filter(tracing_subscriber::filter::LevelFilter::INFO)
    });
    let _ = tracing_subscriber::registry()
        .with(logs)
        .with(spans)
        .try_init();
    Ok(Tracing { provider })
}

/// The tracer provider exporting to `otlp` in batches (`OTEL_BSP_*` tune them), as service
/// `aranet` (`OTEL_RESOURCE_ATTRIBUTES` adds attributes).
fn provider(otlp: &Otlp) -> Result<SdkTracerProvider, TraceError> {
    let exporter = opentelemetry_otlp::SpanExporter::builder()
        .with_tonic()
        .with_endpoint(otlp.endpoint.clone())
        .build()
        .map_err(|source| TraceError::Exporter {
            endpoint: otlp.endpoint.clone(),
            source,
        })?;
    let sampler = Sampler::ParentBased(Box::new(Sampler::TraceIdRatioBased(otlp.sample_ratio)));
    Ok(SdkTracerProvider::builder()
        .with_batch_exporter(exporter)
        .with_sampler(sampler)
        .with_resource(
            opentelemetry_sdk::Resource::builder()
                .with_service_name("aranet")
                .build(),
        )
        .build())
}

/// Middleware of both listeners: runs the call in a `request` span whose parent is the
/// caller's `traceparent`, and answers with `traceparent` naming that span (the caller's own,
/// unchanged, when no traces are exported).
pub async fn traced(req: Request, next: Next) -> Response {
    let caller = TraceContextPropagator::new().extract(&HeaderExtractor(req.headers()));
    let incoming = req.headers().get(TRACEPARENT).cloned();
    let span = tracing::info_span!(
        "request",
        otel.kind = "server",
        http.request.method = %req.method(),
        url.path = %req.uri().path(),
        request_id = tracing::field::Empty,
    );
    // Only before the span starts; fails (and need not succeed) without the OpenTelemetry layer.
    let _ = span.set_parent(caller);
    let mut response = next.run(req).instrument(span.clone()).await;
    let context = span.context();
    if context.span().span_context().is_valid() {
        TraceContextPropagator::new()
            .inject_context(&context, &mut HeaderInjector(response.headers_mut()));
    } else if let Some(traceparent) = incoming {
        response.headers_mut().insert(TRACEPARENT, traceparent);
    }
    response
}

/// Links `span` (a batched forward) to the span of a request it serves.
pub fn link_to(span: &tracing::Span, request: &tracing::Span) {
    span.add_link(request.context().span().span_context().clone());
}
