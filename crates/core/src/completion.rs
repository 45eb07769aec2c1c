//! One completion from a parsed request to the answer, as every runner does it: pre-process
//! ([`prepare_request`]), run the model, post-process ([`finish_request`]). The service runs the
//! stages on its blocking pool around its batcher; [`complete_offline`] runs them in the calling
//! thread (`aranet complete`, evaluation, calibration), so all give the same answer.

use std::time::{Duration, Instant};

use aranet_geometry::cloud::{Attribute, Point, PointCloud, ScalarKind};
use aranet_geometry::io::ply::{PlyEncoding, write_ply};
use serde::{Deserialize, Serialize};

use crate::completer::ItemPrediction;
use crate::error::CompletionError;
use crate::model::{LoadedModel, ModelCard};
use crate::pipeline::{
    self, Completed, Filters, InputSpec, Prepared, Quality, Sampling, SamplingReport,
};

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
    /// Surface filter factor: predicted points within this many median scan spacings of an
    /// observed point are dropped (0 keeps all; default the model's).
    pub surface_k: Option<f32>,
    /// Stray filter factor: predicted points whose 8th nearest other predicted point lies
    /// farther than this many times the prediction's median of that distance are dropped (0
    /// keeps all; default the model's).
    pub stray_factor: Option<f32>,
    /// Hole threshold: the predicted points are dropped when the model's hole gate gives the
    /// scan a lower probability of having a hole (0 keeps them; default the model's).
    pub hole_threshold: Option<f32>,
    /// Serving priority level, 1 the highest; `None` or 0: the server's default level (the
    /// offline pipeline ignores it).
    pub priority: Option<u32>,
    /// Remove the dominant support plane (the table or fixture the part rests on) before
    /// completion ([`pipeline::without_support_plane`]); the answer's observed points are the
    /// scan without it. Default the server's `remove_support_plane`, false offline.
    pub remove_plane: Option<bool>,
    /// What the caller knows of the scan's pose: a principal-frame model reads the scan in the
    /// frame it picks ([`PoseFrame::transform`](crate::PoseFrame::transform)).
    #[serde(default)]
    pub pose_hint: crate::PoseHint,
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
    pub fn new(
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

    /// Observed ∪ predicted as a cloud with the `source` attribute (0 observed, 1 predicted).
    pub fn cloud(&self) -> PointCloud {
        PointCloud {
            points: self.points.clone(),
            attributes: vec![Attribute {
                name: "source".into(),
                kind: ScalarKind::U8,
                values: self.source.iter().map(|&s| f32::from(s)).collect(),
            }],
        }
    }

    /// The answer as a binary PLY: vertices with a `source` property (0 observed,
    /// 1 predicted), model, sampling, timing and quality in header comments; with `origin`
    /// (a georeferenced scan read relative to it) an `origin [x,y,z]` comment, the vertices
    /// relative to it.
    pub fn to_ply(&self, origin: Option<[f64; 3]>) -> Result<Vec<u8>, CompletionError> {
        let cloud = self.cloud();
        let line = |v: serde_json::Value| v.to_string();
        let comments = vec![
            format!("aranet model {} version {}", self.model, self.version),
            format!("request_id {}", self.request_id),
            format!("sampling {}", line(serde_json::json!(self.sampling))),
            format!("timing_ms {}", line(serde_json::json!(self.timing_ms))),
            format!("batch_size {}", self.batch_size),
            format!("quality {}", line(serde_json::json!(self.quality))),
        ];
        let comments = match origin {
            Some(o) => [
                comments,
                vec![format!("origin {}", line(serde_json::json!(o)))],
            ]
            .concat(),
            None => comments,
        };
        let mut out = Vec::with_capacity(self.points.len() * 13 + 1024);
        write_ply(&cloud, PlyEncoding::BinaryLittleEndian, &comments, &mut out)
            .map_err(|e| CompletionError::Internal(format!("cannot write the PLY answer: {e}")))?;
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

impl Limits {
    /// The service's default body limit, 256 MiB.
    pub const DEFAULT_MAX_BODY_BYTES: usize = 256 << 20;
    /// The service's default point limit.
    pub const DEFAULT_MAX_POINTS: usize = 2_000_000;
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_body_bytes: Self::DEFAULT_MAX_BODY_BYTES,
            max_points: Self::DEFAULT_MAX_POINTS,
        }
    }
}

/// Milliseconds of a duration, as the answer reports them.
pub fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Validates a request and prepares its model input (the pre-processing stage). With
/// `remove_plane` the scan's support plane is removed first: the returned request holds the
/// scan without it (the reference untouched), and the sampling report counts the points
/// removed (`input_points` stays the number sent).
pub fn prepare_request(
    mut request: CompletionRequest,
    spec: &InputSpec,
    limits: Limits,
) -> Result<(CompletionRequest, Prepared), CompletionError> {
    pipeline::validate(&request.points, "the scan", limits.max_points)?;
    for (name, value) in [
        ("surface_k", request.options.surface_k),
        ("stray_factor", request.options.stray_factor),
    ] {
        if let Some(k) = value
            && !(k.is_finite() && k >= 0.0)
        {
            return Err(CompletionError::InvalidArgument(format!(
                "{name} must be a finite number ≥ 0, not {k}"
            )));
        }
    }
    if let Some(t) = request.options.hole_threshold
        && !(0.0..=1.0).contains(&t)
    {
        return Err(CompletionError::InvalidArgument(format!(
            "hole_threshold must be a number in [0, 1], not {t}"
        )));
    }
    if let Some(r) = &request.reference {
        pipeline::validate(r, "the reference", limits.max_points)?;
    }
    let sampling = request.options.sampling.unwrap_or_default();
    let seed = request.options.seed.unwrap_or(0);
    let removed = if request.options.remove_plane == Some(true) {
        let (kept, removed) = pipeline::without_support_plane(&request.points, seed)?;
        pipeline::validate(
            &kept,
            "the scan without its support plane",
            limits.max_points,
        )?;
        request.points = kept;
        Some(removed)
    } else {
        None
    };
    let mut prepared = pipeline::prepare(
        &request.points,
        spec,
        request.options.pose_hint,
        sampling,
        seed,
    )?;
    if let Some(removed) = removed {
        prepared.sampling.input_points += removed;
        prepared.sampling.support_plane_points = Some(removed);
    }
    Ok((request, prepared))
}

/// The post-processing stage for a model described by `card`: hole gate and surface filter
/// (the request's `hole_threshold` and `surface_k`, else the model's), back to caller units,
/// union, quality.
pub fn finish_request(
    request: &CompletionRequest,
    prepared: &Prepared,
    prediction: &ItemPrediction,
    card: &ModelCard,
) -> Result<Completed, CompletionError> {
    pipeline::finish(
        &request.points,
        prepared,
        prediction,
        &pipeline::answer_geometry(prepared, prediction)?,
        request.reference.as_deref(),
        card.calibration.as_ref(),
        Filters {
            surface_k: request.options.surface_k.unwrap_or(card.surface_k),
            stray_factor: request.options.stray_factor.unwrap_or(card.stray_factor),
            hole_threshold: request
                .options
                .hole_threshold
                .unwrap_or(card.hole_threshold),
            hole_terms: card.hole_terms,
        },
    )
}

/// Runs the whole pipeline in the calling thread, without a queue (`aranet complete`,
/// evaluation, calibration): the same stages as the service, so all give the same answer for
/// the same input and model.
pub fn complete_offline(
    model: &LoadedModel,
    request: CompletionRequest,
    limits: Limits,
) -> Result<Completion, CompletionError> {
    let started = Instant::now();
    let (request, mut prepared) = prepare_request(request, &model.input_spec(), limits)?;
    let preprocess = started.elapsed();
    let input = prepared.take_input();
    let infer_start = Instant::now();
    let predictions = model.completer.complete(std::slice::from_ref(&input))?;
    let inference = infer_start.elapsed();
    let prediction = predictions
        .into_items(1)?
        .pop()
        .ok_or_else(|| CompletionError::Internal("the model gave no prediction".into()))?;
    let post_start = Instant::now();
    let done = finish_request(&request, &prepared, &prediction, &model.card)?;
    let postprocess = post_start.elapsed();
    Ok(Completion::new(
        (&model.card.name, &model.card.version),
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
