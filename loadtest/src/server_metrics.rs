//! The server's side of a step: its Prometheus `/metrics` scraped before and after, giving the
//! batch sizes the batcher formed during the step (`aranet_batch_size`, summed over models), the
//! mean time of each request stage (the `aranet_*_duration_seconds` histograms' sums and
//! counts), the CPU the process spent (`process_cpu_seconds_total`) and its resident memory
//! (`process_resident_memory_bytes`) at the step's end; the last two come from the server's
//! process collector, which reads /proc.
//!
//! Only those series are read, so the text format is parsed here in a few lines rather than
//! with a general exposition parser: a sample line is `NAME{LABELS} VALUE [TIMESTAMP]`, and of
//! the labels only `le` matters.

use crate::LoadError;
use crate::endpoint::Endpoint;
use bytes::Bytes;
use http_body_util::{BodyExt, Empty};
use hyper::header::{HOST, HeaderValue};
use hyper::{Request, Uri};
use hyper_util::client::legacy::Client;
use hyper_util::client::legacy::connect::HttpConnector;
use hyper_util::rt::TokioExecutor;
use serde::Serialize;

/// The batch-size histogram's name in the service's exposition.
const BATCH_SIZE: &str = "aranet_batch_size";
/// The process collector's resident-memory gauge.
const RSS: &str = "process_resident_memory_bytes";
/// The process collector's CPU counter (user + system seconds).
const CPU: &str = "process_cpu_seconds_total";
/// The stage histograms, in [`Stage`] order.
const STAGES: [&str; 4] = [
    "aranet_queue_duration_seconds",
    "aranet_preprocess_duration_seconds",
    "aranet_inference_duration_seconds",
    "aranet_postprocess_duration_seconds",
];

/// A request stage the server times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Waiting in the batch queue.
    Queue,
    /// Parsing, validation, normalisation and sampling.
    Preprocess,
    /// The batch's inference call.
    Inference,
    /// Denormalisation, union and quality signals.
    Postprocess,
}

/// A histogram's running `_sum` and `_count`, summed over its label sets.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Totals {
    /// Sum of the observations.
    pub sum: f64,
    /// Number of observations.
    pub count: f64,
}

/// What one scrape of the metrics said.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServerSample {
    /// Cumulative batch-size buckets `(le, count)`, ascending `le`, summed over models.
    pub batch_buckets: Vec<(f64, f64)>,
    /// Inference calls so far (the histogram's `_count`).
    pub batches: f64,
    /// Requests those calls held (the histogram's `_sum`).
    pub batched_requests: f64,
    /// Resident memory of the server process, bytes, if exported.
    pub rss_bytes: Option<f64>,
    /// CPU seconds of the server process so far, if exported.
    pub cpu_seconds: Option<f64>,
    /// Seconds per stage so far, indexed by [`Stage`].
    pub stages: [Totals; 4],
}

impl ServerSample {
    /// Parses the Prometheus text exposition format.
    pub fn parse(text: &str) -> Self {
        let mut sample = Self::default();
        for line in text.lines().map(str::trim) {
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let (series, rest) = match line.find('}') {
                Some(end) => line.split_at(end + 1),
                None => line.split_at(line.find(char::is_whitespace).unwrap_or(line.len())),
            };
            let Some(Ok(value)) = rest.split_whitespace().next().map(str::parse::<f64>) else {
                continue;
            };
            let name = &series[..series.find('{').unwrap_or(series.len())];
            match name.strip_prefix(BATCH_SIZE) {
                Some("_bucket") => {
                    if let Some(le) = label(series, "le").and_then(|v| v.parse::<f64>().ok()) {
                        add_bucket(&mut sample.batch_buckets, le, value);
                    }
                }
                Some("_count") => sample.batches += value,
                Some("_sum") => sample.batched_requests += value,
                _ if name == RSS => sample.rss_bytes = Some(value),
                _ if name == CPU => sample.cpu_seconds = Some(value),
                _ => {
                    let stage = STAGES
                        .iter()
                        .zip(&mut sample.stages)
                        .find_map(|(s, t)| name.strip_prefix(s).map(|suffix| (suffix, t)));
                    match stage {
                        Some(("_sum", t)) => t.sum += value,
                        Some(("_count", t)) => t.count += value,
                        _ => {}
                    }
                }
            }
        }
        sample
    }
}

/// The value of label `key` in `name{k="v",…}`, if present.
fn label<'a>(series: &'a str, key: &str) -> Option<&'a str> {
    let labels = series.split_once('{')?.1;
    labels.split(',').find_map(|pair| {
        let (k, v) = pair.split_once('=')?;
        (k.trim() == key).then(|| v.trim().trim_end_matches('}').trim_matches('"'))
    })
}

fn add_bucket(buckets: &mut Vec<(f64, f64)>, le: f64, count: f64) {
    match buckets.iter_mut().find(|(b, _)| *b == le) {
        Some((_, c)) => *c += count,
        None => {
            buckets.push((le, count));
            buckets.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
    }
}

/// Batches formed during one step, one bucket of the server's histogram.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BatchBucket {
    /// Smallest batch size in the bucket.
    pub from: f64,
    /// Largest batch size in the bucket (`None`: unbounded).
    pub to: Option<f64>,
    /// Inference calls whose batch size fell in it.
    pub batches: u64,
}

/// The server's side of one step: the difference of two samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ServerStep {
    /// Inference calls during the step.
    pub batches: u64,
    /// Requests per inference call, on average.
    pub mean_batch_size: Option<f64>,
    /// Non-empty buckets of the batch-size distribution.
    pub batch_sizes: Vec<BatchBucket>,
    /// Resident memory of the server at the step's end, MiB.
    pub rss_mib: Option<f64>,
    /// CPU seconds the server spent during the step.
    pub cpu_s: Option<f64>,
    /// Mean milliseconds per stage during the step (queue, preprocess, inference,
    /// postprocess; `None` where the stage saw no observation).
    pub mean_stage_ms: [Option<f64>; 4],
}

impl ServerStep {
    /// What happened between `before` and `after` (batch sizes are whole numbers, so the
    /// bucket above `le = a` starts at `⌊a⌋ + 1`).
    pub fn between(before: &ServerSample, after: &ServerSample) -> Self {
        let count_at = |s: &ServerSample, le: f64| {
            s.batch_buckets
                .iter()
                .find(|(b, _)| *b == le)
                .map_or(0.0, |(_, c)| *c)
        };
        let mut batch_sizes = Vec::new();
        let (mut below, mut from) = (0.0, 1.0);
        for &(le, cumulative) in &after.batch_buckets {
            let cumulative = cumulative - count_at(before, le);
            let batches = (cumulative - below).max(0.0).round() as u64;
            if batches > 0 {
                batch_sizes.push(BatchBucket {
                    from,
                    to: le.is_finite().then_some(le),
                    batches,
                });
            }
            below = cumulative;
            from = le.floor() + 1.0;
        }
        let batches = (after.batches - before.batches).max(0.0);
        let requests = after.batched_requests - before.batched_requests;
        Self {
            batches: batches.round() as u64,
            mean_batch_size: (batches > 0.0).then(|| requests / batches),
            batch_sizes,
            rss_mib: after.rss_bytes.map(|b| b / (1024.0 * 1024.0)),
            cpu_s: after
                .cpu_seconds
                .zip(before.cpu_seconds)
                .map(|(a, b)| a - b),
            mean_stage_ms: std::array::from_fn(|i| {
                let (a, b) = (after.stages[i], before.stages[i]);
                let count = a.count - b.count;
                (count > 0.0).then(|| 1e3 * (a.sum - b.sum) / count)
            }),
        }
    }

    /// Mean milliseconds of one stage during the step.
    pub fn mean_ms(&self, stage: Stage) -> Option<f64> {
        self.mean_stage_ms[stage as usize]
    }

    /// The distribution as `1: 40 %, 2: 35 %, 3–4: 25 %`.
    pub fn distribution(&self) -> String {
        let total: u64 = self.batch_sizes.iter().map(|b| b.batches).sum();
        let parts: Vec<String> = self
            .batch_sizes
            .iter()
            .map(|b| {
                let range = match b.to {
                    Some(to) if to == b.from => format!("{to}"),
                    Some(to) => format!("{}–{to}", b.from),
                    None => format!("> {}", b.from - 1.0),
                };
                format!(
                    "{range}: {:.0} %",
                    100.0 * b.batches as f64 / total.max(1) as f64
                )
            })
            .collect();
        parts.join(", ")
    }
}

/// Scrapes a loopback metrics endpoint.
#[derive(Debug, Clone)]
pub struct MetricsProbe {
    client: Client<HttpConnector, Empty<Bytes>>,
    uri: Uri,
    host: HeaderValue,
}

impl MetricsProbe {
    /// A probe of `url` (e.g. `http://127.0.0.1:8080/metrics`), which must be loopback.
    pub fn new(url: &str) -> Result<Self, LoadError> {
        let bad = |reason: String| LoadError::BadTarget {
            url: url.to_string(),
            reason,
        };
        let uri: Uri = url.parse().map_err(|e| bad(format!("{e}")))?;
        if uri.scheme_str() != Some("http") {
            return Err(bad("only http:// metrics URLs are supported".into()));
        }
        let authority = uri.authority().ok_or_else(|| bad("no host".into()))?;
        let endpoint = Endpoint::parse(&format!("http://{authority}"))?;
        let path = match uri.path_and_query().map(|p| p.as_str()) {
            None | Some("/") => "/metrics",
            Some(p) => p,
        };
        Ok(Self {
            client: Client::builder(TokioExecutor::new()).build(HttpConnector::new()),
            uri: format!("http://{}{path}", endpoint.addr)
                .parse()
                .map_err(|e| bad(format!("bad path: {e}")))?,
            host: HeaderValue::from_str(&endpoint.authority).map_err(|e| bad(e.to_string()))?,
        })
    }

    /// One scrape.
    pub async fn sample(&self) -> Result<ServerSample, LoadError> {
        let failed = |reason: String| LoadError::Metrics {
            url: self.uri.to_string(),
            reason,
        };
        let mut request = Request::new(Empty::new());
        *request.uri_mut() = self.uri.clone();
        request.headers_mut().insert(HOST, self.host.clone());
        let response = self
            .client
            .request(request)
            .await
            .map_err(|e| failed(e.to_string()))?;
        if !response.status().is_success() {
            return Err(failed(format!("status {}", response.status())));
        }
        let body = response
            .into_body()
            .collect()
            .await
            .map_err(|e| failed(e.to_string()))?
            .to_bytes();
        let text = std::str::from_utf8(&body).map_err(|e| failed(e.to_string()))?;
        Ok(ServerSample::parse(text))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BEFORE: &str = "\
# HELP aranet_batch_size Requests per inference call.
# TYPE aranet_batch_size histogram
aranet_batch_size_bucket{model=\"a\",le=\"1\"} 2
aranet_batch_size_bucket{model=\"a\",le=\"2\"} 2
aranet_batch_size_bucket{model=\"a\",le=\"4\"} 2
aranet_batch_size_bucket{model=\"a\",le=\"+Inf\"} 2
aranet_batch_size_sum{model=\"a\"} 2
aranet_batch_size_count{model=\"a\"} 2
process_resident_memory_bytes 1.048576e6
process_cpu_seconds_total 10.5
aranet_inference_duration_seconds_sum{model=\"a\"} 0.5
aranet_inference_duration_seconds_count{model=\"a\"} 2
";

    #[test]
    fn a_step_is_the_difference_of_two_scrapes_summed_over_models() {
        // Since BEFORE: model a ran sizes 1, 2, 3, 4 and model b ran 2, 2 and 9.
        let after = "\
aranet_batch_size_bucket{model=\"a\",le=\"1\"} 3
aranet_batch_size_bucket{model=\"a\",le=\"2\"} 4
aranet_batch_size_bucket{model=\"a\",le=\"4\"} 6
aranet_batch_size_bucket{model=\"a\",le=\"+Inf\"} 6
aranet_batch_size_sum{model=\"a\"} 12
aranet_batch_size_count{model=\"a\"} 6
aranet_batch_size_bucket{le=\"1\",model=\"b\"} 0
aranet_batch_size_bucket{le=\"2\",model=\"b\"} 2
aranet_batch_size_bucket{le=\"4\",model=\"b\"} 2
aranet_batch_size_bucket{le=\"+Inf\",model=\"b\"} 3
aranet_batch_size_sum{model=\"b\"} 13 1700000000000
aranet_batch_size_count{model=\"b\"} 3
aranet_requests_total{model=\"a\",code=\"200\"} 99
process_resident_memory_bytes 3145728
process_cpu_seconds_total 12.75
aranet_inference_duration_seconds_bucket{model=\"a\",le=\"0.1\"} 5
aranet_inference_duration_seconds_sum{model=\"a\"} 0.75
aranet_inference_duration_seconds_count{model=\"a\"} 6
aranet_inference_duration_seconds_sum{model=\"b\"} 0.15
aranet_inference_duration_seconds_count{model=\"b\"} 3
aranet_queue_duration_seconds_sum{model=\"a\"} 0.04
aranet_queue_duration_seconds_count{model=\"a\"} 4
";
        let step = ServerStep::between(&ServerSample::parse(BEFORE), &ServerSample::parse(after));
        assert_eq!(step.batches, 7);
        assert!((step.mean_batch_size.unwrap() - 23.0 / 7.0).abs() < 1e-12);
        let buckets: Vec<(f64, Option<f64>, u64)> = step
            .batch_sizes
            .iter()
            .map(|b| (b.from, b.to, b.batches))
            .collect();
        assert_eq!(
            buckets,
            [
                (1.0, Some(1.0), 1),
                (2.0, Some(2.0), 3),
                (3.0, Some(4.0), 2),
                (5.0, None, 1)
            ]
        );
        assert_eq!(step.rss_mib, Some(3.0));
        assert!((step.cpu_s.unwrap() - 2.25).abs() < 1e-12);
        // Inference: (0.75 + 0.15 − 0.5) s over (6 + 3 − 2) calls; the queue has no BEFORE.
        assert!((step.mean_ms(Stage::Inference).unwrap() - 400.0 / 7.0).abs() < 1e-9);
        assert!((step.mean_ms(Stage::Queue).unwrap() - 10.0).abs() < 1e-9);
        assert_eq!(step.mean_ms(Stage::Preprocess), None);
        assert_eq!(
            step.distribution(),
            "1: 14 %, 2: 43 %, 3–4: 29 %, > 4: 14 %"
        );
    }

    #[test]
    fn a_server_without_the_series_gives_an_empty_step() {
        let none = ServerSample::parse("garbage line\nfoo{bar=\"1\"} notanumber\n\n");
        let step = ServerStep::between(&none, &none);
        assert_eq!(step.batches, 0);
        assert_eq!(step.mean_batch_size, None);
        assert!(step.batch_sizes.is_empty());
        assert_eq!(step.rss_mib, None);
        assert_eq!(step.cpu_s, None);
        assert_eq!(step.mean_stage_ms, [None; 4]);
        assert_eq!(ServerSample::parse(BEFORE).rss_bytes, Some(1_048_576.0));
    }
}
