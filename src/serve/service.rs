//! The transport-independent core: one [`Service`] holds the repository, the limits and the
//! metrics, and runs a completion from a body parser to the answer — parsing and
//! pre-processing on the blocking pool, inference in the model's batcher, post-processing on
//! the blocking pool again — so REST and gRPC handlers only translate.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tokio::sync::Semaphore;

use super::batcher::{ItemPrediction, queue_full, split};
use super::error::ServeError;
use super::pipeline::{self, Completed, InputSpec, Prepared, Quality, Sampling, SamplingReport};
use super::repository::ModelRepository;
use super::telemetry::Metrics;
use crate::cloud::{Attribute, Point, PointCloud, ScalarKind};
use crate::io::ply::{PlyEncoding, write_ply};
use crate::model::MultiScaleCloud;
use crate::model::package::{Calibration, ModelPackage};

/// Per-request options (the JSON body's `options`, or the query string of a file upload).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RequestOptions {
    /// Deadline for queue + run, in ms.
    pub timeout_ms: Option<u64>,
    /// How to reduce a large scan to the model's input.
    pub sampling: Option<Sampling>,
    /// Seed of random sampling.
    pub seed: Option<u64>,
}

/// A parsed completion request.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CompletionRequest {
    /// The scan, in the caller's units.
    pub points: Vec<Point>,
    /// A reference (CAD or ground truth), in the same units.
    pub reference: Option<Vec<Point>>,
    /// Options.
    pub options: RequestOptions,
}

/// Where a request came from and what it asked for, outside its body.
#[derive(Debug, Clone)]
pub struct Call {
    /// Model name; the default model when `None`.
    pub model: Option<String>,
    /// `rest` or `grpc` (the `protocol` label).
    pub protocol: &'static str,
    /// The request id (`x-request-id`).
    pub request_id: String,
    /// Deadline from the transport (`X-Request-Timeout-Ms`, `grpc-timeout`).
    pub timeout: Option<Duration>,
    /// When the request arrived.
    pub started: Instant,
}

/// `timing_ms` of the answer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Waiting in the batch queue.
    pub queue: f64,
    /// Parsing, validation, normalisation and sampling.
    pub preprocess: f64,
    /// The batch's inference call.
    pub inference: f64,
    /// Denormalisation, union and quality signals.
    pub postprocess: f64,
    /// Arrival to answer.
    pub total: f64,
}

/// The answer to a completion (the REST JSON body; gRPC carries the same fields).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Completion {
    /// Model name.
    pub model: String,
    /// Model version.
    pub version: String,
    /// The request id.
    pub request_id: String,
    /// Observed ∪ predicted, in the caller's units.
    pub points: Vec<Point>,
    /// 0 observed, 1 predicted, per point.
    pub source: Vec<u8>,
    /// The predicted points alone.
    pub predicted: Vec<Point>,
    /// How the scan was sampled to the model's input.
    pub sampling: SamplingReport,
    /// Stage timings.
    pub timing_ms: Timing,
    /// Requests in the inference call.
    pub batch_size: usize,
    /// The quality block.
    pub quality: Quality,
}

impl Completion {
    /// Assembles the answer from the pipeline's parts.
    fn new(
        (model, version): (&str, &str),
        request_id: String,
        sampling: SamplingReport,
        done: Completed,
        timing_ms: Timing,
        batch_size: usize,
    ) -> Self {
        Self {
            model: model.to_string(),
            version: version.to_string(),
            request_id,
            points: done.points,
            source: done.source,
            predicted: done.predicted,
            sampling,
            timing_ms,
            batch_size,
            quality: done.quality,
        }
    }

    /// The answer as a binary PLY: vertices with a `source` property (0 observed,
    /// 1 predicted), model, sampling, timing and quality in header comments.
    pub fn to_ply(&self) -> Result<Vec<u8>, ServeError> {
        let cloud = PointCloud {
            points: self.points.clone(),
            attributes: vec![Attribute {
                name: "source".into(),
                kind: ScalarKind::U8,
                values: self.source.iter().map(|&s| f32::from(s)).collect(),
            }],
        };
        let line = |v: serde_json::Value| v.to_string();
        let comments = vec![
            format!("aranet model {} version {}", self.model, self.version),
            format!("request_id {}", self.request_id),
            format!("sampling {}", line(serde_json::json!(self.sampling))),
            format!("timing_ms {}", line(serde_json::json!(self.timing_ms))),
            format!("batch_size {}", self.batch_size),
            format!("quality {}", line(serde_json::json!(self.quality))),
        ];
        let mut out = Vec::with_capacity(self.points.len() * 13 + 1024);
        write_ply(&cloud, PlyEncoding::BinaryLittleEndian, &comments, &mut out)
            .map_err(|e| ServeError::Internal(format!("cannot write the PLY answer: {e}")))?;
        Ok(out)
    }
}

/// Limits every transport enforces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest body, in bytes.
    pub max_body_bytes: usize,
    /// Most points per cloud.
    pub max_points: usize,
}

/// The service core shared by every transport.
pub struct Service {
    repo: ModelRepository,
    metrics: Metrics,
    limits: Limits,
    default_timeout: Option<Duration>,
    permits: Semaphore,
    draining: AtomicBool,
}

/// Milliseconds of a duration, as the answer reports them.
fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

impl Service {
    /// A service over `repo`, admitting `max_concurrency` requests at once.
    pub fn new(
        repo: ModelRepository,
        metrics: Metrics,
        limits: Limits,
        max_concurrency: usize,
        default_timeout: Option<Duration>,
    ) -> Self {
        metrics.ready.set(i64::from(!repo.is_empty()));
        Self {
            repo,
            metrics,
            limits,
            default_timeout,
            permits: Semaphore::new(max_concurrency),
            draining: AtomicBool::new(false),
        }
    }

    /// The model repository.
    pub fn repository(&self) -> &ModelRepository {
        &self.repo
    }

    /// The metrics.
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }

    /// The limits.
    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// Ready: models loaded and not draining.
    pub fn ready(&self) -> bool {
        !self.repo.is_empty() && !self.draining.load(Ordering::SeqCst)
    }

    /// Starts draining: readiness goes false and new work is refused with 503.
    pub fn drain(&self) {
        self.draining.store(true, Ordering::SeqCst);
        self.metrics.ready.set(0);
    }

    /// Runs one completion: `parse` turns the body into a request on the blocking pool.
    /// Counts the outcome in `aranet_requests_total` whatever it is.
    pub async fn complete<F>(&self, call: Call, parse: F) -> Result<Completion, ServeError>
    where
        F: FnOnce(Limits) -> Result<CompletionRequest, ServeError> + Send + 'static,
    {
        let label = call.model.clone().unwrap_or_default();
        let protocol = call.protocol;
        let started = call.started;
        self.metrics.inflight.inc();
        let result = self.run(call, parse).await;
        self.metrics.inflight.dec();
        let model = match &result {
            Ok(c) => c.model.as_str(),
            Err(ServeError::UnknownModel(_)) => "",
            Err(_) => label.as_str(),
        };
        // D-ops-2: numeric HTTP status for REST, canonical status name for gRPC.
        let code = match (&result, protocol) {
            (Ok(_), "grpc") => "OK".to_string(),
            (Ok(_), _) => "200".to_string(),
            (Err(e), "grpc") => e.grpc_code_name().to_string(),
            (Err(e), _) => e.http_status().as_u16().to_string(),
        };
        self.metrics
            .requests
            .with_label_values(&[model, protocol, code.as_str()])
            .inc();
        self.metrics
            .request_duration
            .with_label_values(&[model, protocol])
            .observe(started.elapsed().as_secs_f64());
        if let Err(e) = &result {
            tracing::info!(code = e.code(), error = %e, "request failed");
        }
        result
    }

    async fn run<F>(&self, call: Call, parse: F) -> Result<Completion, ServeError>
    where
        F: FnOnce(Limits) -> Result<CompletionRequest, ServeError> + Send + 'static,
    {
        if self.draining.load(Ordering::SeqCst) {
            return Err(ServeError::Unavailable(
                "the server is shutting down".into(),
            ));
        }
        let _permit = self
            .permits
            .try_acquire()
            .map_err(|_| ServeError::Overloaded {
                what: "the server's concurrency limit",
                retry_after: Duration::from_secs(1),
            })?;
        let entry = self.repo.get(call.model.as_deref())?;
        if entry.batcher.is_full() {
            return Err(queue_full());
        }
        let model = entry.info.name.clone();
        let limits = self.limits;
        let spec = entry.spec.clone();
        let pre_start = Instant::now();
        let (request, mut prepared) =
            blocking(move || prepare_request(parse(limits)?, &spec, limits)).await?;
        let preprocess = pre_start.elapsed();
        self.metrics
            .preprocess_duration
            .with_label_values(&[&model])
            .observe(preprocess.as_secs_f64());
        self.metrics
            .points
            .with_label_values(&["in"])
            .inc_by(request.points.len() as u64);

        let timeout = [
            call.timeout,
            request.options.timeout_ms.map(Duration::from_millis),
            self.default_timeout,
        ]
        .into_iter()
        .flatten()
        .min();
        let deadline = timeout.map(|t| call.started + t);
        let input = MultiScaleCloud {
            scales: std::mem::take(&mut prepared.input.scales),
        };
        let rx = entry.batcher.submit(input, deadline)?;
        let expired = || ServeError::DeadlineExceeded(timeout.map_or(0, |t| t.as_millis() as u64));
        let inferred = match deadline {
            Some(d) => tokio::time::timeout_at(d.into(), rx)
                .await
                .map_err(|_| expired())?,
            None => rx.await,
        }
        .map_err(|_| ServeError::Internal("the inference worker stopped".into()))??;

        let post_start = Instant::now();
        let calibration = entry.calibration.clone();
        let prediction = inferred.prediction;
        let (request, prepared, done) = blocking(move || {
            let done = finish_request(&request, &prepared, &prediction, calibration.as_ref())?;
            Ok((request, prepared, done))
        })
        .await?;
        drop(request);
        let postprocess = post_start.elapsed();
        self.metrics
            .postprocess_duration
            .with_label_values(&[&model])
            .observe(postprocess.as_secs_f64());
        self.metrics
            .points
            .with_label_values(&["out"])
            .inc_by(done.points.len() as u64);
        self.metrics
            .observe_quality(&model, &done.quality.signals, done.quality.plausibility);
        Ok(Completion::new(
            (&model, &entry.info.version),
            call.request_id,
            prepared.sampling,
            done,
            Timing {
                queue: ms(inferred.queue),
                preprocess: ms(preprocess),
                inference: ms(inferred.inference),
                postprocess: ms(postprocess),
                total: ms(call.started.elapsed()),
            },
            inferred.batch_size,
        ))
    }
}

/// Validates a request and prepares its model input (the pre-processing stage).
pub fn prepare_request(
    request: CompletionRequest,
    spec: &InputSpec,
    limits: Limits,
) -> Result<(CompletionRequest, Prepared), ServeError> {
    pipeline::validate(&request.points, "the scan", limits.max_points)?;
    if let Some(r) = &request.reference {
        pipeline::validate(r, "the reference", limits.max_points)?;
    }
    let sampling = request.options.sampling.unwrap_or_default();
    let seed = request.options.seed.unwrap_or(0);
    let prepared = pipeline::prepare(&request.points, spec, sampling, seed)?;
    Ok((request, prepared))
}

/// The post-processing stage: back to caller units, union, quality.
pub fn finish_request(
    request: &CompletionRequest,
    prepared: &Prepared,
    prediction: &ItemPrediction,
    calibration: Option<&Calibration>,
) -> Result<Completed, ServeError> {
    pipeline::finish(
        &request.points,
        prepared,
        prediction,
        request.reference.as_deref(),
        calibration,
    )
}

/// Runs the whole pipeline in the calling thread, without a queue (`aranet complete`): the
/// same stages as the service, so both give the same answer for the same input and model.
pub fn complete_offline(
    package: &ModelPackage,
    request: CompletionRequest,
    limits: Limits,
) -> Result<Completion, ServeError> {
    let started = Instant::now();
    let spec = InputSpec {
        scales: package.completer.input_scales().to_vec(),
        input_mode: package.manifest.input_mode,
    };
    let (request, mut prepared) = prepare_request(request, &spec, limits)?;
    let preprocess = started.elapsed();
    let input = MultiScaleCloud {
        scales: std::mem::take(&mut prepared.input.scales),
    };
    let infer_start = Instant::now();
    let predictions = package
        .completer
        .complete(std::slice::from_ref(&input))
        .map_err(|e| ServeError::Internal(format!("inference failed: {e}")))?;
    let inference = infer_start.elapsed();
    let prediction = split(predictions, 1)
        .map_err(ServeError::Internal)?
        .pop()
        .ok_or_else(|| ServeError::Internal("the model gave no prediction".into()))?;
    let post_start = Instant::now();
    let done = finish_request(
        &request,
        &prepared,
        &prediction,
        package.manifest.calibration.as_ref(),
    )?;
    let postprocess = post_start.elapsed();
    Ok(Completion::new(
        (&package.manifest.name, &package.manifest.version),
        String::new(),
        prepared.sampling,
        done,
        Timing {
            queue: 0.0,
            preprocess: ms(preprocess),
            inference: ms(inference),
            postprocess: ms(postprocess),
            total: ms(started.elapsed()),
        },
        1,
    ))
}

/// Runs CPU work on the blocking pool; a panic there becomes an internal error.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, ServeError> + Send + 'static,
) -> Result<T, ServeError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ServeError::Internal(format!("a processing task failed: {e}")))?
}
