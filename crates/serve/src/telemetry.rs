//! Telemetry: the Prometheus metrics of the service in one registry (docs/operations.md lists
//! them). Logs and traces: `trace`.

use prometheus::{
    Encoder, HistogramOpts, HistogramVec, IntCounterVec, IntGauge, IntGaugeVec, Opts, Registry,
    TextEncoder,
};

use aranet_core::pipeline::Quality;

/// Latency buckets in seconds, 1 ms to 30 s.
const LATENCY_BUCKETS: &[f64] = &[
    0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];
/// Batch-size buckets.
const BATCH_BUCKETS: &[f64] = &[1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 32.0, 64.0];
/// Buckets of the distance-like quality signals (normalised units).
const DISTANCE_BUCKETS: &[f64] = &[1e-4, 3e-4, 1e-3, 3e-3, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0];
/// Buckets of the ratio-like quality signals.
const RATIO_BUCKETS: &[f64] = &[0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 2.0];

/// The labels of every per-model metric: a model's versions are counted apart (a canary beside
/// the version it may replace).
const MODEL_LABELS: &[&str] = &["model", "version"];

/// Every metric the service exports.
#[derive(Clone)]
pub struct Metrics {
    registry: Registry,
    /// Requests answered, by model, protocol and outcome code (`ok` or an error code).
    pub requests: IntCounterVec,
    /// End-to-end request latency, by model and protocol.
    pub request_duration: HistogramVec,
    /// Time from enqueue to the start of the batch's inference, by model.
    pub queue_duration: HistogramVec,
    /// Duration of one batched inference call, by model.
    pub inference_duration: HistogramVec,
    /// Pre-processing time per request, by model.
    pub preprocess_duration: HistogramVec,
    /// Post-processing time per request, by model.
    pub postprocess_duration: HistogramVec,
    /// Requests per inference call, by model.
    pub batch_size: HistogramVec,
    /// Requests waiting in each model's queue.
    pub queue_depth: IntGaugeVec,
    /// Capacity of each model's queue (`max_queue`), so alerts need no hard-coded threshold.
    pub queue_capacity: IntGaugeVec,
    /// 1 while ready (models loaded, not draining), else 0.
    pub ready: IntGauge,
    /// Requests being handled.
    pub inflight: IntGauge,
    /// Points received (`in`) and returned (`out`).
    pub points: IntCounterVec,
    /// Reference-free quality signals, one histogram each, by model.
    pub quality: [HistogramVec; QUALITY.len()],
    /// 1 for each loaded model and version.
    pub model_info: IntGaugeVec,
    /// Open connections, by listener.
    pub connections_open: IntGaugeVec,
    /// Connections reset at once at the connection cap, by listener.
    pub connections_refused: IntCounterVec,
    /// Connections closed (and graceful closes started), by listener and reason.
    pub connection_closes: IntCounterVec,
    /// The memory budget in bytes (0: none).
    pub memory_budget: IntGauge,
    /// Bytes of the memory budget reserved by requests now.
    pub memory_reserved: IntGauge,
    /// Requests refused for memory, by protocol and reason (`full`, `too_large`).
    pub memory_refusals: IntCounterVec,
    /// TLS certificate reloads that installed a new set (`ok`) or failed (`error`).
    pub tls_reloads: IntCounterVec,
}

/// Names of the quality histograms, in the order of [`Metrics::quality`].
const QUALITY: [(&str, &str, &[f64]); 7] = [
    (
        "aranet_quality_seam_gap",
        "Seam gap of completions (normalised units).",
        DISTANCE_BUCKETS,
    ),
    (
        "aranet_quality_density_cv",
        "Density coefficient of variation of completions.",
        RATIO_BUCKETS,
    ),
    (
        "aranet_quality_missing_ratio_estimate",
        "Estimated missing fraction of the scans.",
        RATIO_BUCKETS,
    ),
    (
        "aranet_quality_coarse_fine_consistency",
        "Chamfer L2 between coarse and fine decoder levels.",
        DISTANCE_BUCKETS,
    ),
    (
        "aranet_quality_plausibility",
        "Discriminator plausibility of completions.",
        RATIO_BUCKETS,
    ),
    (
        "aranet_quality_familiarity",
        "Familiarity of the scans to the model (0: unlike its training scans, 1: like them).",
        RATIO_BUCKETS,
    ),
    (
        "aranet_quality_failure_risk",
        "Probability that a completion is worse than copying the scan.",
        RATIO_BUCKETS,
    ),
];

impl Metrics {
    /// Creates and registers every metric, process metrics included.
    pub fn new() -> Result<Self, prometheus::Error> {
        let registry = Registry::new();
        let histogram = |name: &str, help: &str, labels: &[&str], buckets: &[f64]| {
            let h = HistogramVec::new(
                HistogramOpts::new(name, help).buckets(buckets.to_vec()),
                labels,
            )?;
            registry.register(Box::new(h.clone()))?;
            Ok::<_, prometheus::Error>(h)
        };
        let request_duration = histogram(
            "aranet_request_duration_seconds",
            "End-to-end request latency.",
            &["model", "version", "protocol"],
            LATENCY_BUCKETS,
        )?;
        let queue_duration = histogram(
            "aranet_queue_duration_seconds",
            "Time requests waited in the batch queue.",
            MODEL_LABELS,
            LATENCY_BUCKETS,
        )?;
        let inference_duration = histogram(
            "aranet_inference_duration_seconds",
            "Duration of one batched inference call.",
            MODEL_LABELS,
            LATENCY_BUCKETS,
        )?;
        let preprocess_duration = histogram(
            "aranet_preprocess_duration_seconds",
            "Pre-processing time per request.",
            MODEL_LABELS,
            LATENCY_BUCKETS,
        )?;
        let postprocess_duration = histogram(
            "aranet_postprocess_duration_seconds",
            "Post-processing time per request.",
            MODEL_LABELS,
            LATENCY_BUCKETS,
        )?;
        let batch_size = histogram(
            "aranet_batch_size",
            "Requests per inference call.",
            MODEL_LABELS,
            BATCH_BUCKETS,
        )?;
        let mut quality = Vec::with_capacity(QUALITY.len());
        for (name, help, buckets) in QUALITY {
            quality.push(histogram(name, help, MODEL_LABELS, buckets)?);
        }
        let quality: [HistogramVec; QUALITY.len()] = quality
            .try_into()
            .map_err(|_| prometheus::Error::Msg("quality histograms".into()))?;
        let requests = IntCounterVec::new(
            Opts::new(
                "aranet_requests_total",
                "Requests answered, by outcome code.",
            ),
            &["model", "version", "protocol", "code"],
        )?;
        let points = IntCounterVec::new(
            Opts::new("aranet_points_total", "Points received and returned."),
            &["direction"],
        )?;
        let queue_depth = IntGaugeVec::new(
            Opts::new("aranet_queue_depth", "Requests waiting in the batch queue."),
            MODEL_LABELS,
        )?;
        let queue_capacity = IntGaugeVec::new(
            Opts::new(
                "aranet_queue_capacity",
                "Capacity of the batch queue (max_queue).",
            ),
            MODEL_LABELS,
        )?;
        let ready = IntGauge::new("aranet_ready", "1 while the server is ready, else 0.")?;
        let inflight = IntGauge::new("aranet_inflight_requests", "Requests being handled.")?;
        let model_info = IntGaugeVec::new(
            Opts::new("aranet_model_info", "Loaded models (value 1)."),
            &["model", "version"],
        )?;
        let connections_open = IntGaugeVec::new(
            Opts::new("aranet_connections_open", "Open connections."),
            &["listener"],
        )?;
        let connections_refused = IntCounterVec::new(
            Opts::new(
                "aranet_connections_refused_total",
                "Connections reset at once because max_connections were open.",
            ),
            &["listener"],
        )?;
        let connection_closes = IntCounterVec::new(
            Opts::new(
                "aranet_connection_closes_total",
                "Connections closed, and graceful closes started, by reason.",
            ),
            &["listener", "reason"],
        )?;
        let memory_budget = IntGauge::new(
            "aranet_memory_budget_bytes",
            "Request memory allowed in total (0: no budget).",
        )?;
        let memory_reserved = IntGauge::new(
            "aranet_memory_reserved_bytes",
            "Request memory reserved now.",
        )?;
        let memory_refusals = IntCounterVec::new(
            Opts::new(
                "aranet_memory_refusals_total",
                "Requests refused because their memory did not fit the budget.",
            ),
            &["protocol", "reason"],
        )?;
        for protocol in ["rest", "grpc"] {
            for reason in crate::memory::REFUSAL_REASONS {
                memory_refusals.with_label_values(&[protocol, reason]);
            }
        }
        let tls_reloads = IntCounterVec::new(
            Opts::new(
                "aranet_tls_reloads_total",
                "TLS certificate reloads, by result (ok: a new set serves; error: the old one does).",
            ),
            &["result"],
        )?;
        for result in ["ok", "error"] {
            tls_reloads.with_label_values(&[result]);
        }
        registry.register(Box::new(tls_reloads.clone()))?;
        registry.register(Box::new(memory_budget.clone()))?;
        registry.register(Box::new(memory_reserved.clone()))?;
        registry.register(Box::new(memory_refusals.clone()))?;
        registry.register(Box::new(connections_open.clone()))?;
        registry.register(Box::new(connections_refused.clone()))?;
        registry.register(Box::new(connection_closes.clone()))?;
        registry.register(Box::new(requests.clone()))?;
        registry.register(Box::new(points.clone()))?;
        registry.register(Box::new(queue_depth.clone()))?;
        registry.register(Box::new(queue_capacity.clone()))?;
        registry.register(Box::new(ready.clone()))?;
        registry.register(Box::new(inflight.clone()))?;
        registry.register(Box::new(model_info.clone()))?;
        registry.register(Box::new(
            prometheus::process_collector::ProcessCollector::for_self(),
        ))?;
        Ok(Self {
            registry,
            requests,
            request_duration,
            queue_duration,
            inference_duration,
            preprocess_duration,
            postprocess_duration,
            batch_size,
            queue_depth,
            queue_capacity,
            ready,
            inflight,
            points,
            quality,
            model_info,
            connections_open,
            connections_refused,
            connection_closes,
            memory_budget,
            memory_reserved,
            memory_refusals,
            tls_reloads,
        })
    }

    /// The metrics a memory budget keeps.
    pub fn memory(&self) -> crate::memory::MemoryMetrics {
        crate::memory::MemoryMetrics {
            reserved: self.memory_reserved.clone(),
            refusals: self.memory_refusals.clone(),
        }
    }

    /// Records one answer's quality signals.
    pub fn observe_quality(&self, model: [&str; 2], quality: &Quality) {
        let signals = &quality.signals;
        let values = [
            Some(signals.seam_gap),
            Some(signals.density_cv),
            Some(signals.missing_ratio_estimate),
            Some(signals.coarse_fine_consistency),
            quality.plausibility.map(f64::from),
            quality.familiarity.map(f64::from),
            quality.failure_risk.map(f64::from),
        ];
        for (h, v) in self.quality.iter().zip(values) {
            if let Some(v) = v.filter(|v| v.is_finite()) {
                h.with_label_values(&model).observe(v);
            }
        }
    }

    /// The Prometheus text exposition of every metric.
    pub fn render(&self) -> String {
        let mut out = Vec::new();
        // Encoding into a Vec only fails on metric families the registry already refused.
        let _ = TextEncoder::new().encode(&self.registry.gather(), &mut out);
        String::from_utf8_lossy(&out).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prometheus::core::Collector;
    use prometheus::proto::MetricType;

    /// The unit a metric's name ends in, Prometheus style.
    fn unit(name: &str) -> &'static str {
        match name.rsplit('_').next() {
            Some("seconds") => "seconds",
            Some("bytes") => "bytes",
            Some("total") => "count",
            _ if name.starts_with("aranet_quality_") => "as the answer's field",
            _ => "—",
        }
    }

    /// The reference table: one row per metric family, in name order.
    fn reference(metrics: &Metrics) -> String {
        let mut collectors: Vec<&dyn Collector> = vec![
            &metrics.requests,
            &metrics.request_duration,
            &metrics.queue_duration,
            &metrics.inference_duration,
            &metrics.preprocess_duration,
            &metrics.postprocess_duration,
            &metrics.batch_size,
            &metrics.queue_depth,
            &metrics.queue_capacity,
            &metrics.ready,
            &metrics.inflight,
            &metrics.points,
            &metrics.model_info,
            &metrics.connections_open,
            &metrics.connections_refused,
            &metrics.connection_closes,
            &metrics.memory_budget,
            &metrics.memory_reserved,
            &metrics.memory_refusals,
            &metrics.tls_reloads,
        ];
        collectors.extend(metrics.quality.iter().map(|h| h as &dyn Collector));
        let mut rows: Vec<String> = collectors
            .iter()
            .map(|c| {
                let desc = c.desc()[0];
                let family = &c.collect()[0];
                let kind = match family.get_field_type() {
                    MetricType::COUNTER => "counter",
                    MetricType::GAUGE => "gauge",
                    MetricType::HISTOGRAM => "histogram",
                    MetricType::SUMMARY => "summary",
                    MetricType::UNTYPED => "untyped",
                };
                let labels = desc
                    .variable_labels
                    .iter()
                    .map(|l| format!("`{l}`"))
                    .collect::<Vec<_>>()
                    .join(", ");
                format!(
                    "| `{}` | {kind} | {} | {} | {} |",
                    desc.fq_name,
                    if labels.is_empty() { "—" } else { &labels },
                    unit(&desc.fq_name),
                    desc.help
                )
            })
            .collect();
        rows.sort();
        format!(
            "| metric | type | labels | unit | meaning |\n|---|---|---|---|---|\n{}\n",
            rows.join("\n")
        )
    }

    #[test]
    fn the_operations_guide_lists_every_metric_the_registry_holds() {
        let metrics = Metrics::new().unwrap();
        let table = reference(&metrics);
        // Every family a running server exports (the golden file of its names) has a row.
        let golden = include_str!("../../../tests/golden/observable-names.txt");
        for line in golden.lines().filter(|l| l.starts_with("# TYPE aranet_")) {
            let name = line.split_whitespace().nth(2).unwrap();
            assert!(
                table.contains(&format!("| `{name}` |")),
                "{name} has no row"
            );
        }
        crate::testing::check_generated_section(
            "docs/operations.md",
            "the metrics reference",
            &table,
        );
    }
}
