//! Run reports: per-step summaries (offered rate, throughput, outcome codes, latency
//! percentiles from the HdrHistogram) written as JSON, as a Markdown table and as a PNG plot
//! of latency against offered rate.

use crate::LoadError;
use crate::schedule::{Limits, StepResult};
use crate::server_metrics::{ServerStep, Stage};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Latency percentiles of successful requests, milliseconds from the intended send time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 95th percentile.
    pub p95: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

/// One step of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepSummary {
    /// Offered arrival rate, requests per second.
    pub offered_rps: f64,
    /// Requests scheduled.
    pub scheduled: u64,
    /// Successful (2xx) answers.
    pub ok: u64,
    /// Successful answers per second of the step's wall time.
    pub throughput_rps: f64,
    /// Outcome counts by code.
    pub codes: BTreeMap<String, u64>,
    /// Latency of successes; `None` when there were none.
    pub latency_ms: Option<Percentiles>,
    /// Largest lag of the generator behind its schedule, milliseconds.
    pub max_send_lag_ms: f64,
    /// Wall time of the step, seconds.
    pub elapsed_s: f64,
    /// Batch sizes and memory from the server's metrics, when they were scraped.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub server: Option<ServerStep>,
}

impl From<&StepResult> for StepSummary {
    fn from(r: &StepResult) -> Self {
        let h = &r.latency_us;
        let latency_ms = (r.ok() > 0).then(|| Percentiles {
            p50: r.latency_ms(0.50),
            p90: r.latency_ms(0.90),
            p95: r.latency_ms(0.95),
            p99: r.latency_ms(0.99),
            p999: r.latency_ms(0.999),
            max: h.max() as f64 / 1000.0,
            mean: h.mean() / 1000.0,
        });
        Self {
            offered_rps: r.rate,
            scheduled: r.scheduled,
            ok: r.ok(),
            throughput_rps: r.throughput(),
            codes: r.codes.clone(),
            latency_ms,
            max_send_lag_ms: r.max_send_lag.as_secs_f64() * 1000.0,
            elapsed_s: r.elapsed.as_secs_f64(),
            server: r.server.clone(),
        }
    }
}

/// Bounds the run used, in report units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LimitsSummary {
    /// Scheduling time per step, seconds.
    pub duration_s: f64,
    /// Request cap per step.
    pub max_requests: u64,
    /// Per-request deadline from the intended send time, milliseconds.
    pub timeout_ms: u64,
    /// In-flight cap.
    pub max_inflight: usize,
}

impl From<Limits> for LimitsSummary {
    fn from(l: Limits) -> Self {
        Self {
            duration_s: l.duration.as_secs_f64(),
            max_requests: l.max_requests,
            timeout_ms: u64::try_from(l.timeout.as_millis()).unwrap_or(u64::MAX),
            max_inflight: l.max_inflight,
        }
    }
}

/// A whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Protocol and endpoint, e.g. `rest http://127.0.0.1:8080/v1/complete`.
    pub target: String,
    /// Content type of the request body.
    pub content_type: String,
    /// Size of the request body, bytes.
    pub body_bytes: usize,
    /// Bounds of every step.
    pub limits: LimitsSummary,
    /// Steps in the order run.
    pub steps: Vec<StepSummary>,
}

/// File names a report is written under.
pub const FILES: [&str; 3] = ["loadtest.json", "loadtest.md", "latency-vs-rate.png"];

impl Report {
    /// The steps as a Markdown table, preceded by the run's parameters; with the server's
    /// metrics, a second table of the batches it formed, its stage times, CPU and memory.
    pub fn markdown(&self) -> String {
        let l = &self.limits;
        let mut s = format!(
            "Target `{}`, body {} bytes (`{}`); per step {} s or {} requests, timeout {} ms, \
             at most {} in flight. Latency in ms from the intended send time (open loop), \
             successful requests only.\n\n\
             | offered req/s | scheduled | ok | throughput req/s | p50 | p95 | p99 | p99.9 | max | send lag ms | codes |\n\
             |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n",
            self.target,
            self.body_bytes,
            self.content_type,
            l.duration_s,
            l.max_requests,
            l.timeout_ms,
            l.max_inflight
        );
        for st in &self.steps {
            let lat = st.latency_ms.map_or_else(
                || "– | – | – | – | –".to_string(),
                |p| {
                    format!(
                        "{:.1} | {:.1} | {:.1} | {:.1} | {:.1}",
                        p.p50, p.p95, p.p99, p.p999, p.max
                    )
                },
            );
            let codes: Vec<String> = st.codes.iter().map(|(c, n)| format!("{c}: {n}")).collect();
            s += &format!(
                "| {} | {} | {} | {:.1} | {lat} | {:.1} | {} |\n",
                st.offered_rps,
                st.scheduled,
                st.ok,
                st.throughput_rps,
                st.max_send_lag_ms,
                codes.join(", ")
            );
        }
        if self.steps.iter().any(|st| st.server.is_some()) {
            s += "\nServer side (its /metrics before and after each step):\n\n\
                  | offered req/s | inference calls | mean batch | batch sizes | mean queue ms | mean inference ms | CPU ms per answer | RSS MiB at end |\n\
                  |---:|---:|---:|---|---:|---:|---:|---:|\n";
            for st in &self.steps {
                let Some(server) = &st.server else { continue };
                let num = |v: Option<f64>, digits: usize| {
                    v.map_or_else(|| "–".to_string(), |v| format!("{v:.digits$}"))
                };
                // Server CPU over the step's successful answers (refusals cost CPU too).
                let cpu_per_answer = server
                    .cpu_s
                    .filter(|_| st.ok > 0)
                    .map(|cpu| 1e3 * cpu / st.ok as f64);
                s += &format!(
                    "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
                    st.offered_rps,
                    server.batches,
                    num(server.mean_batch_size, 2),
                    server.distribution(),
                    num(server.mean_ms(Stage::Queue), 1),
                    num(server.mean_ms(Stage::Inference), 1),
                    num(cpu_per_answer, 1),
                    num(server.rss_mib, 0)
                );
            }
        }
        s
    }

    /// Writes [`FILES`] into `dir` (created if missing) and returns their paths.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>, LoadError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| LoadError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let paths: Vec<PathBuf> = FILES.iter().map(|f| dir.join(f)).collect();
        let json = serde_json::to_vec_pretty(self)?;
        std::fs::write(&paths[0], json).map_err(io(&paths[0]))?;
        std::fs::write(&paths[1], self.markdown()).map_err(io(&paths[1]))?;
        crate::plot::latency_vs_rate(&self.steps, &self.target).write_png(&paths[2])?;
        Ok(paths)
    }
}
