//! The JSON wire types of the REST API and of the OIP v2 REST routes, apart from the core's
//! result types: what the handlers parse and send, and what [`crate::openapi`] describes. Each
//! one derives its schema ([`utoipa::ToSchema`]); the answers are built from the core's types
//! by `From`, which destructure them whole, so a field added to the core fails to compile here
//! until the wire form (and with it the document) says what to do with it.
//!
//! The bytes are those the service sent before these types existed, and the tests below hold
//! them to that: a completion is serialised field by field in the core's order (the quality
//! block's four reference-free signals inline, as the core's `#[serde(flatten)]` wrote them);
//! the model list, model info and the OIP objects were built through `Value`, whose
//! objects sort their keys, so those types declare their fields in alphabetical order.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::openapi::path::{Parameter, ParameterBuilder, ParameterIn};
use utoipa::openapi::schema::{
    AnyOfBuilder, ArrayBuilder, KnownFormat, ObjectBuilder, Schema, SchemaFormat, SchemaType, Type,
};
use utoipa::openapi::{ContentBuilder, Ref, RefOr, Required, ResponseBuilder, response::Response};
use utoipa::{IntoParams, IntoResponses, PartialSchema, ToResponse, ToSchema};

use aranet_core::calibration as core_calibration;
use aranet_core::pipeline as core_pipeline;
use aranet_geometry::cloud::Point as CorePoint;
use aranet_geometry::io::Format;
use aranet_geometry::io::ply::PlyEncoding;
use aranet_geometry::metrics as core_metrics;

use super::error::{ErrorClass, ServeError};
use super::repository;

// ---------------------------------------------------------------------------------------------
// Schema helpers

/// A point, `[x, y, z]` (f32), in the caller's units. Only a schema: the wire types hold
/// `[f32; 3]`, the core's [`CorePoint`].
pub(crate) struct Point;

impl PartialSchema for Point {
    fn schema() -> RefOr<Schema> {
        ArrayBuilder::new()
            .items(
                ObjectBuilder::new()
                    .schema_type(Type::Number)
                    .format(Some(SchemaFormat::KnownFormat(KnownFormat::Float))),
            )
            .min_items(Some(3))
            .max_items(Some(3))
            .description(Some("A point `[x, y, z]`, in the caller's units"))
            .into()
    }
}

impl ToSchema for Point {}

/// A body of bytes (a cloud file, a PLY answer, OIP's binary tensor form). Only a schema,
/// always inlined.
pub(crate) struct Binary;

impl PartialSchema for Binary {
    fn schema() -> RefOr<Schema> {
        ObjectBuilder::new()
            .schema_type(Type::String)
            .format(Some(SchemaFormat::KnownFormat(KnownFormat::Binary)))
            .into()
    }
}

impl ToSchema for Binary {}

/// `source`: 0 observed, 1 predicted, per point.
fn source_schema() -> ArrayBuilder {
    ArrayBuilder::new()
        .items(
            ObjectBuilder::new()
                .schema_type(Type::Integer)
                .enum_values(Some([0, 1])),
        )
        .description(Some("0 observed, 1 predicted, per point of `points`."))
}

/// The error codes of the table in `error.rs`, in table order.
fn error_code_schema() -> ObjectBuilder {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(ErrorClass::ALL.map(|c| c.row().code)))
        .description(Some("The class of the error (docs/api.md \"Errors\")."))
}

// ---------------------------------------------------------------------------------------------
// The completion request

/// How a scan larger than the model's input is reduced to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Sampling {
    /// Farthest point sampling (deterministic, even coverage; the default).
    Fps,
    /// Uniform random subset (seeded, faster on huge scans).
    Random,
}

impl From<Sampling> for core_pipeline::Sampling {
    fn from(s: Sampling) -> Self {
        match s {
            Sampling::Fps => core_pipeline::Sampling::Fps,
            Sampling::Random => core_pipeline::Sampling::Random,
        }
    }
}

/// Per-request options: the JSON body's `options`, or the query string of a file upload.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct RequestOptions {
    /// Deadline for queue and run, in ms.
    #[param(nullable = false)]
    pub timeout_ms: Option<u64>,
    /// How to reduce a large scan to the model's input (default `fps`).
    #[param(nullable = false, inline)]
    pub sampling: Option<Sampling>,
    /// Seed of random sampling (default 0).
    #[param(nullable = false)]
    pub seed: Option<u64>,
    /// Surface filter: predicted points within this many median scan spacings of an observed
    /// point are dropped (0 keeps all; default the model's `surface_k`, `GET /v1/models`).
    #[param(nullable = false, minimum = 0)]
    #[schema(minimum = 0)]
    pub surface_k: Option<f32>,
    /// Stray filter: predicted points whose 8th nearest other predicted point lies farther
    /// than this many times the prediction's median of that distance are dropped (0 keeps all;
    /// default the model's `stray_factor`, `GET /v1/models`).
    #[param(nullable = false, minimum = 0)]
    #[schema(minimum = 0)]
    pub stray_factor: Option<f32>,
    /// Hole gate: the predicted points are dropped when the model's probability that the scan
    /// has a hole is below this (0 keeps them; default the model's `hole_threshold`,
    /// `GET /v1/models`).
    #[param(nullable = false, minimum = 0, maximum = 1)]
    #[schema(minimum = 0, maximum = 1)]
    pub hole_threshold: Option<f32>,
    /// Priority level, 1 the highest (default: the server's `default_priority_level`).
    #[param(nullable = false, minimum = 0)]
    #[schema(minimum = 0)]
    pub priority: Option<u32>,
    /// Remove the dominant support plane (the table or fixture the part rests on, found by
    /// RANSAC) before completion: the answer's observed points are the scan without it
    /// (default: the server's `remove_support_plane`).
    #[param(nullable = false)]
    #[serde(default, deserialize_with = "remove_plane")]
    pub remove_plane: Option<bool>,
    /// What the caller knows of the part's pose: `canonical` when a fixture holds it in its
    /// canonical pose (z up, x along the part), `any` (the default) otherwise. A model that reads
    /// scans in their principal frame then reads this one in the scan's own axes.
    #[param(nullable = false, inline)]
    pub pose: Option<PoseName>,
    /// The upward direction (against gravity) in the scan's coordinates, `[x, y, z]` (in the
    /// query string `x,y,z`), of any non-zero length: a model that reads scans in their
    /// principal frame then reads this one upright. Not with `pose = canonical`.
    #[param(nullable = false, value_type = String, example = "0,0,1")]
    #[schema(value_type = Vec<f64>, min_items = 3, max_items = 3)]
    #[serde(default, deserialize_with = "up")]
    pub up: Option<[f64; 3]>,
}

/// What the caller knows of the part's pose (`pose`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum PoseName {
    /// Any pose (the default).
    Any,
    /// The part's canonical pose, held by a fixture.
    Canonical,
}

/// The pose hint of a request's `pose` and `up`, refused when both say something (every
/// transport parses its own form of the two into these).
pub(crate) fn pose_hint(
    pose: Option<PoseName>,
    up: Option<[f64; 3]>,
) -> Result<core_pipeline::PoseHint, ServeError> {
    match (pose, up) {
        (Some(PoseName::Canonical), Some(_)) => Err(ServeError::InvalidArgument(
            "`pose = canonical` and `up` together: send one".into(),
        )),
        (Some(PoseName::Canonical), None) => Ok(core_pipeline::PoseHint::Canonical),
        (_, Some(up)) => {
            let length = up.iter().map(|c| c * c).sum::<f64>().sqrt();
            if length > 0.0 && length.is_finite() {
                Ok(core_pipeline::PoseHint::Up(up))
            } else {
                Err(ServeError::InvalidArgument(format!(
                    "`up` must be a finite non-zero direction, got {up:?}"
                )))
            }
        }
        (_, None) => Ok(core_pipeline::PoseHint::None),
    }
}

/// `pose` from its name (`canonical` or `any`).
pub(crate) fn pose_name(name: &str) -> Result<PoseName, ServeError> {
    match name {
        "canonical" => Ok(PoseName::Canonical),
        "any" => Ok(PoseName::Any),
        other => Err(ServeError::InvalidArgument(format!(
            "unknown pose `{other}` (canonical or any)"
        ))),
    }
}

/// `up`: `[x, y, z]`, `"x,y,z"` (the query string's form), or null.
fn up<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<[f64; 3]>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Up {
        Numbers([f64; 3]),
        Text(String),
    }
    match Option::<Up>::deserialize(d) {
        Ok(None) => Ok(None),
        Ok(Some(Up::Numbers(up))) => Ok(Some(up)),
        Ok(Some(Up::Text(text))) => core_pipeline::up_of_text(&text)
            .map(Some)
            .map_err(serde::de::Error::custom),
        Err(_) => Err(serde::de::Error::custom(
            "`up` as three numbers [x, y, z] (x,y,z in the query string)",
        )),
    }
}

/// `remove_plane`: a bool, or null; any other value is refused with an error that names it.
fn remove_plane<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<bool>, D::Error> {
    struct Flag;
    impl<'de> serde::de::Visitor<'de> for Flag {
        type Value = Option<bool>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("`remove_plane` as true or false")
        }
        fn visit_bool<E>(self, v: bool) -> Result<Self::Value, E> {
            Ok(Some(v))
        }
        fn visit_none<E>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_unit<E>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_some<D: serde::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            d.deserialize_bool(self)
        }
    }
    d.deserialize_option(Flag)
}

impl TryFrom<RequestOptions> for aranet_core::RequestOptions {
    type Error = ServeError;

    fn try_from(o: RequestOptions) -> Result<Self, ServeError> {
        let RequestOptions {
            timeout_ms,
            sampling,
            seed,
            surface_k,
            stray_factor,
            hole_threshold,
            priority,
            remove_plane,
            pose,
            up,
        } = o;
        Ok(Self {
            timeout_ms,
            sampling: sampling.map(Into::into),
            seed,
            surface_k,
            stray_factor,
            hole_threshold,
            priority,
            remove_plane,
            pose_hint: pose_hint(pose, up)?,
        })
    }
}

/// A JSON completion body. (Its parse errors call it `struct JsonBody`, as they always did.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields, expecting = "struct JsonBody")]
pub(crate) struct CompletionRequest {
    /// The scan, in the caller's units.
    #[schema(value_type = Vec<Point>, min_items = 64)]
    pub points: Vec<CorePoint>,
    /// A reference (CAD or ground truth) in the same units; the answer's quality block then
    /// holds the metrics against it.
    #[serde(default)]
    #[schema(value_type = Option<Vec<Point>>)]
    pub reference: Option<Vec<CorePoint>>,
    /// Options; they override those of the query string.
    #[serde(default)]
    pub options: Option<RequestOptions>,
}

// ---------------------------------------------------------------------------------------------
// The completion answer

/// How a scan was brought to the model's input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum SamplingMethod {
    /// Down-sampled by farthest point sampling.
    Fps,
    /// Down-sampled by a seeded uniform subset.
    Random,
    /// Padded by repeating points in FPS order.
    Repeat,
    /// Padded with points at the origin.
    ZeroFill,
    /// Already the model's size.
    None,
}

impl From<core_pipeline::SamplingMethod> for SamplingMethod {
    fn from(m: core_pipeline::SamplingMethod) -> Self {
        use core_pipeline::SamplingMethod as M;
        match m {
            M::Fps => Self::Fps,
            M::Random => Self::Random,
            M::Repeat => Self::Repeat,
            M::ZeroFill => Self::ZeroFill,
            M::None => Self::None,
        }
    }
}

/// How the scan became the model's input (`sampling`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct SamplingReport {
    /// Points the caller sent.
    pub input_points: usize,
    /// Points the model read at its finest scale.
    pub model_points: usize,
    /// How it got there.
    pub method: SamplingMethod,
    /// Points of the scan's support plane removed before completion (`remove_plane`): 0 when
    /// no plane qualified, null when removal was not asked for. The answer's observed points
    /// are `input_points` less these.
    pub support_plane_points: Option<usize>,
}

impl From<core_pipeline::SamplingReport> for SamplingReport {
    fn from(r: core_pipeline::SamplingReport) -> Self {
        let core_pipeline::SamplingReport {
            input_points,
            model_points,
            method,
            support_plane_points,
        } = r;
        Self {
            input_points,
            model_points,
            method: method.into(),
            support_plane_points,
        }
    }
}

/// Stage timings in ms (`timing_ms`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct Timing {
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

impl From<aranet_core::completion::Timing> for Timing {
    fn from(t: aranet_core::completion::Timing) -> Self {
        let aranet_core::completion::Timing {
            queue,
            preprocess,
            inference,
            postprocess,
            total,
        } = t;
        Self {
            queue,
            preprocess,
            inference,
            postprocess,
            total,
        }
    }
}

/// What the quality block is based on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum QualityBasis {
    /// A reference cloud was sent; its metrics fill `reference`.
    Reference,
    /// No reference: only the reference-free signals.
    ReferenceFree,
}

impl From<core_pipeline::QualityBasis> for QualityBasis {
    fn from(b: core_pipeline::QualityBasis) -> Self {
        match b {
            core_pipeline::QualityBasis::Reference => Self::Reference,
            core_pipeline::QualityBasis::ReferenceFree => Self::ReferenceFree,
        }
    }
}

/// Metrics of the completion against the caller's reference, in normalised units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct ReferenceMetrics {
    /// Mean over the reference of the squared distance to the nearest completed point.
    pub gt_to_pre: f64,
    /// Mean over the completion of the squared distance to the nearest reference point.
    pub pre_to_gt: f64,
    /// `gt_to_pre + pre_to_gt`.
    pub chamfer_l2: f64,
    /// Mean of the two directed mean (unsquared) nearest distances, halved (PCN's CD-L1).
    pub chamfer_l1: f64,
    /// F-score at the service's threshold.
    pub f_score: f64,
    /// Symmetric Hausdorff distance.
    pub hausdorff: f64,
    /// Euclidean-cost EMD; absent unless computed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub emd: Option<f64>,
}

impl From<core_metrics::ReferenceMetrics> for ReferenceMetrics {
    fn from(m: core_metrics::ReferenceMetrics) -> Self {
        let core_metrics::ReferenceMetrics {
            gt_to_pre,
            pre_to_gt,
            chamfer_l2,
            chamfer_l1,
            f_score,
            hausdorff,
            emd,
        } = m;
        Self {
            gt_to_pre,
            pre_to_gt,
            chamfer_l2,
            chamfer_l1,
            f_score,
            hausdorff,
            emd,
        }
    }
}

/// A calibrated expectation: central value and interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct Expected {
    /// Central estimate.
    pub value: f64,
    /// Lower end of the interval.
    pub low: f64,
    /// Upper end of the interval.
    pub high: f64,
}

impl From<core_calibration::Expected> for Expected {
    fn from(e: core_calibration::Expected) -> Self {
        let core_calibration::Expected { value, low, high } = e;
        Self { value, low, high }
    }
}

/// The quality block (`quality`), distances in normalised units. The four reference-free
/// signals sit in the block itself (the core's `FreeSignals`, flattened).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct Quality {
    /// What the block is based on.
    pub basis: QualityBasis,
    /// Metrics against the caller's reference; null without one.
    #[schema(required = true)]
    pub reference: Option<ReferenceMetrics>,
    /// Mean distance to the observed scan of the predicted points nearest to it (the seam).
    pub seam_gap: f64,
    /// Coefficient of variation of nearest-neighbour spacing over the completed cloud.
    pub density_cv: f64,
    /// Estimated fraction of the completed shape that no observed point covers.
    pub missing_ratio_estimate: f64,
    /// Chamfer L2 between the coarsest and the finest decoder level.
    pub coarse_fine_consistency: f64,
    /// Discriminator score in [0, 1]; null when the model has no discriminator.
    #[schema(required = true, minimum = 0, maximum = 1)]
    pub plausibility: Option<f32>,
    /// Calibrated expectation of Gt→Pre; null when the model carries no calibration.
    #[schema(required = true)]
    pub expected_gt_to_pre: Option<Expected>,
    /// What the surface filter kept.
    pub surface: SurfaceFilter,
    /// What the stray filter dropped; absent when it is off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strays: Option<StrayFilter>,
    /// What the hole gate said.
    pub hole: HoleGate,
    /// How familiar the scan is to the model, in [0, 1]: the share of held-out scans like the
    /// model's training scans whose latent lies at least as far from the model's reference
    /// (near 0: unlike anything the model was fitted on). Absent when the model carries no
    /// familiarity reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0, maximum = 1)]
    pub familiarity: Option<f32>,
    /// The probability that the predicted points lie farther from the part than the scan's
    /// own points would (the completion is worse than copying the scan), from the latent and
    /// the signals. Absent when the model carries no latent map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 0, maximum = 1)]
    pub failure_risk: Option<f32>,
}

/// The hole gate's verdict (`quality.hole`): below the threshold every predicted point is
/// dropped, as the model finds nothing missing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct HoleGate {
    /// The model's probability that the scan has a hole; null when the model has no gate.
    #[schema(required = true, minimum = 0, maximum = 1)]
    pub probability: Option<f32>,
    /// The threshold used (the request's `hole_threshold`, else the model's).
    pub threshold: f32,
    /// Predicted points the gate dropped.
    pub dropped: usize,
}

impl From<core_pipeline::HoleGate> for HoleGate {
    fn from(g: core_pipeline::HoleGate) -> Self {
        let core_pipeline::HoleGate {
            probability,
            threshold,
            dropped,
        } = g;
        Self {
            probability,
            threshold,
            dropped,
        }
    }
}

/// What the stray filter did (`quality.strays`): predicted points whose 8th nearest other
/// predicted point lies farther than `factor` × the prediction's median of that distance are
/// dropped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct StrayFilter {
    /// The factor used (the request's `stray_factor`, else the model's).
    pub factor: f32,
    /// Predicted points it dropped.
    pub dropped: usize,
}

impl From<core_pipeline::StrayFilter> for StrayFilter {
    fn from(f: core_pipeline::StrayFilter) -> Self {
        let core_pipeline::StrayFilter { factor, dropped } = f;
        Self { factor, dropped }
    }
}

/// What the surface filter did (`quality.surface`): predicted points within `k` × the scan's
/// median neighbour spacing of an observed point are dropped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct SurfaceFilter {
    /// The factor used (the request's `surface_k`, else the model's; 0 keeps all).
    pub k: f32,
    /// Predicted points in the answer.
    pub kept: usize,
    /// Predicted points dropped as lying on the observed surface.
    pub dropped: usize,
}

impl From<core_pipeline::SurfaceFilter> for SurfaceFilter {
    fn from(f: core_pipeline::SurfaceFilter) -> Self {
        let core_pipeline::SurfaceFilter { k, kept, dropped } = f;
        Self { k, kept, dropped }
    }
}

impl From<core_pipeline::Quality> for Quality {
    fn from(q: core_pipeline::Quality) -> Self {
        let core_pipeline::Quality {
            basis,
            reference,
            signals,
            plausibility,
            expected_gt_to_pre,
            surface,
            hole,
            strays,
            familiarity,
            failure_risk,
        } = q;
        let core_metrics::quality::FreeSignals {
            seam_gap,
            density_cv,
            missing_ratio_estimate,
            coarse_fine_consistency,
        } = signals;
        Self {
            basis: basis.into(),
            reference: reference.map(Into::into),
            seam_gap,
            density_cv,
            missing_ratio_estimate,
            coarse_fine_consistency,
            plausibility,
            expected_gt_to_pre: expected_gt_to_pre.map(Into::into),
            surface: surface.into(),
            hole: hole.into(),
            strays: strays.map(Into::into),
            familiarity,
            failure_risk,
        }
    }
}

/// The answer to a completion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct Completion {
    /// Model name.
    pub model: String,
    /// Model version.
    pub version: String,
    /// The request id (`x-request-id`).
    pub request_id: String,
    /// Observed ∪ predicted, in the caller's units.
    #[schema(value_type = Vec<Point>)]
    pub points: Vec<CorePoint>,
    /// 0 observed, 1 predicted, per point of `points`.
    #[schema(schema_with = source_schema)]
    pub source: Vec<u8>,
    /// The predicted points alone.
    #[schema(value_type = Vec<Point>)]
    pub predicted: Vec<CorePoint>,
    /// How the scan was sampled to the model's input.
    pub sampling: SamplingReport,
    /// Stage timings.
    pub timing_ms: Timing,
    /// Requests in the inference call.
    pub batch_size: usize,
    /// The quality block.
    pub quality: Quality,
    /// What `points` and `predicted` are relative to, when the scan was read relative to an
    /// origin (georeferenced LAS/LAZ): add it, in `f64`, for the caller's coordinates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<[f64; 3]>,
}

impl From<aranet_core::Completion> for Completion {
    fn from(c: aranet_core::Completion) -> Self {
        let aranet_core::Completion {
            model,
            version,
            request_id,
            points,
            source,
            predicted,
            sampling,
            timing_ms,
            batch_size,
            quality,
        } = c;
        Self {
            model,
            version,
            request_id,
            points,
            source,
            predicted,
            sampling: sampling.into(),
            timing_ms: timing_ms.into(),
            batch_size,
            quality: quality.into(),
            origin: None,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Models

/// A network architecture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub(crate) enum Arch {
    /// PF-Net's generator.
    #[serde(rename = "pfnet")]
    PfNet,
    /// PF-Net's local discriminator.
    #[serde(rename = "pfnet-discriminator")]
    PfNetDiscriminator,
    /// PCN at its published size.
    #[serde(rename = "pcn")]
    Pcn,
    /// ARaNet at the paper's size.
    #[serde(rename = "aranet-full")]
    AranetFull,
    /// ARaNet, same topology, CPU-trainable widths.
    #[serde(rename = "aranet-compact")]
    AranetCompact,
}

impl From<aranet_core::Arch> for Arch {
    fn from(a: aranet_core::Arch) -> Self {
        use aranet_core::Arch as A;
        match a {
            A::PfNet => Self::PfNet,
            A::PfNetDiscriminator => Self::PfNetDiscriminator,
            A::Pcn => Self::Pcn,
            A::AranetFull => Self::AranetFull,
            A::AranetCompact => Self::AranetCompact,
        }
    }
}

/// How a scan smaller than the model's input is padded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum InputMode {
    /// Repeat points (FPS order) up to the input size.
    Resample,
    /// Points at the origin fill the missing places (PF-Net's training input).
    ZeroFill,
}

impl From<aranet_core::InputMode> for InputMode {
    fn from(m: aranet_core::InputMode) -> Self {
        match m {
            aranet_core::InputMode::Resample => Self::Resample,
            aranet_core::InputMode::ZeroFill => Self::ZeroFill,
        }
    }
}

/// The frame a model reads a scan in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum PoseFrame {
    /// The scan's own axes.
    Scan,
    /// The scan's principal axes: any pose of a scan is one input.
    Principal,
}

impl From<aranet_core::PoseFrame> for PoseFrame {
    fn from(f: aranet_core::PoseFrame) -> Self {
        match f {
            aranet_core::PoseFrame::Scan => Self::Scan,
            aranet_core::PoseFrame::Principal => Self::Principal,
        }
    }
}

/// What a model predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub(crate) enum OutputMode {
    /// The missing region only.
    MissingRegion,
    /// The complete shape.
    Complete,
}

impl From<aranet_core::OutputKind> for OutputMode {
    fn from(k: aranet_core::OutputKind) -> Self {
        match k {
            aranet_core::OutputKind::MissingRegion => Self::MissingRegion,
            aranet_core::OutputKind::Complete => Self::Complete,
        }
    }
}

/// A served model (fields in alphabetical order, as the service has always sent them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(as = Model)]
pub(crate) struct ModelInfo {
    /// Architecture.
    pub arch: Arch,
    /// Whether answers carry `expected_gt_to_pre`.
    pub calibrated: bool,
    /// Whether this is the model `/v1/complete` uses.
    pub default: bool,
    /// Whether answers carry a plausibility score.
    pub discriminator: bool,
    /// Whether answers carry the hole gate's probability (`quality.hole.probability`).
    pub hole_gate: bool,
    /// Default `hole_threshold` of its answers (0: the prediction is always kept).
    pub hole_threshold: f32,
    /// How smaller scans are padded.
    pub input_mode: InputMode,
    /// Points per input scale, finest first.
    pub input_points: Vec<usize>,
    /// Name it is served under.
    pub name: String,
    /// What the model predicts.
    pub output_mode: OutputMode,
    /// Points the model predicts per scan.
    pub output_points: usize,
    /// The frame it reads a scan in: `principal` (any pose; the request's `pose` / `up` hint
    /// picks another) or `scan` (the scan's own axes; hints change nothing).
    pub pose_frame: PoseFrame,
    /// Default `stray_factor` of its answers (0: no stray filter).
    pub stray_factor: f32,
    /// Default `surface_k` of its answers (0: every predicted point kept).
    pub surface_k: f32,
    /// Hash of the training data; null when the manifest records none.
    #[schema(required = true)]
    pub training_data_hash: Option<String>,
    /// Version.
    pub version: String,
}

impl From<repository::ModelInfo> for ModelInfo {
    fn from(i: repository::ModelInfo) -> Self {
        let repository::ModelInfo {
            name,
            arch,
            version,
            input_mode,
            output_mode,
            input_points,
            output_points,
            calibrated,
            discriminator,
            training_data_hash,
            surface_k,
            stray_factor,
            pose_frame,
            hole_gate,
            hole_threshold,
            default,
        } = i;
        Self {
            arch: arch.into(),
            calibrated,
            default,
            discriminator,
            hole_gate,
            hole_threshold,
            input_mode: input_mode.into(),
            input_points,
            name,
            output_mode: output_mode.into(),
            output_points,
            pose_frame: pose_frame.into(),
            stray_factor,
            surface_k,
            training_data_hash,
            version,
        }
    }
}

/// A model directory that could not be loaded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct LoadFailure {
    /// The directory.
    pub dir: String,
    /// Why.
    pub error: String,
}

impl From<repository::LoadFailure> for LoadFailure {
    fn from(f: repository::LoadFailure) -> Self {
        let repository::LoadFailure { dir, error } = f;
        Self { dir, error }
    }
}

/// `GET /v1/models`: the served models and the directories that failed to load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct ModelList {
    /// Directories that could not be loaded.
    pub failed: Vec<LoadFailure>,
    /// The served models, by name.
    pub models: Vec<ModelInfo>,
}

// ---------------------------------------------------------------------------------------------
// Errors

/// The error body of the REST API, `{"error": {"code": …, "message": …}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(as = Error)]
pub(crate) struct ErrorBody {
    /// The error.
    pub error: ErrorDetail,
}

/// The class and text of an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct ErrorDetail {
    /// The class of the error (docs/api.md "Errors").
    #[schema(schema_with = error_code_schema)]
    pub code: Cow<'static, str>,
    /// What went wrong.
    pub message: String,
}

/// The error body of the OIP REST routes, `{"error": "message"}` (what OIP clients read). A
/// refused API key is answered with the REST [`ErrorBody`] there too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipError {
    /// What went wrong.
    pub error: String,
}

/// A JSON response whose content is the schema `schema` (a reusable response of the document).
fn json_response(description: &str, schema: &str) -> Response {
    ResponseBuilder::new()
        .description(description)
        .content(
            "application/json",
            ContentBuilder::new()
                .schema(Some(Ref::from_schema_name(schema)))
                .build(),
        )
        .build()
}

/// The reusable response `Error` (REST error body).
pub(crate) struct ErrorResponse;

impl<'r> ToResponse<'r> for ErrorResponse {
    fn response() -> (&'r str, RefOr<Response>) {
        ("Error", json_response("An error", "Error").into())
    }
}

/// The reusable response `OipError` (OIP error body).
pub(crate) struct OipErrorResponse;

impl<'r> ToResponse<'r> for OipErrorResponse {
    fn response() -> (&'r str, RefOr<Response>) {
        ("OipError", json_response("An OIP error", "OipError").into())
    }
}

/// A 200 answer: `schema` (a component) as JSON, or `binary` bytes.
fn ok_response(description: &str, schema: &str, binary: &[&str]) -> RefOr<Response> {
    let mut response = ResponseBuilder::new().description(description).content(
        "application/json",
        ContentBuilder::new()
            .schema(Some(Ref::from_schema_name(schema)))
            .build(),
    );
    for media in binary {
        response = response.content(
            *media,
            ContentBuilder::new().schema(Some(Binary::schema())).build(),
        );
    }
    response.build().into()
}

/// `ok` as the 200 answer and, per status, a reference to a reusable error response.
fn with_errors(ok: RefOr<Response>, errors: &[(u16, &str)]) -> BTreeMap<String, RefOr<Response>> {
    let refs = errors
        .iter()
        .map(|&(status, response)| (status.to_string(), Ref::from_response_name(response).into()));
    std::iter::once(("200".to_string(), ok))
        .chain(refs)
        .collect()
}

/// The answers of both completion routes.
pub(crate) struct CompletionResponses;

impl IntoResponses for CompletionResponses {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        let ok = ok_response(
            "The completion (PLY, LAS, LAZ or E57 when `Accept` asks for it)",
            "Completion",
            &[
                Format::Ply(PlyEncoding::BinaryLittleEndian),
                Format::Las { compressed: false },
                Format::Las { compressed: true },
                Format::E57,
            ]
            .map(Format::media_type),
        );
        let errors = [400, 401, 404, 413, 429, 503, 504].map(|s| (s, "Error"));
        with_errors(ok, &errors)
    }
}

/// The answers of both OIP inference routes (a refused API key gets the REST error body).
pub(crate) struct OipInferResponses;

impl IntoResponses for OipInferResponses {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        let ok = ok_response(
            "Output tensors",
            "OipInferResponse",
            &["application/octet-stream"],
        );
        let errors = [400, 401, 404, 413, 429, 503, 504]
            .map(|s| (s, if s == 401 { "Error" } else { "OipError" }));
        with_errors(ok, &errors)
    }
}

/// An optional request header of schema `T`.
fn header<T: PartialSchema>(name: &str, description: &str) -> Parameter {
    ParameterBuilder::new()
        .name(name)
        .parameter_in(ParameterIn::Header)
        .required(Required::False)
        .description(Some(description))
        .schema(Some(T::schema()))
        .build()
}

/// The request headers of both completion routes.
pub(crate) struct CompletionHeaders;

impl IntoParams for CompletionHeaders {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![
            header::<u64>("X-Request-Timeout-Ms", "Deadline for queue and run, in ms"),
            header::<String>("x-request-id", "Request id (echoed; made when absent)"),
        ]
    }
}

/// The request header of both OIP inference routes.
pub(crate) struct OipInferHeaders;

impl IntoParams for OipInferHeaders {
    fn into_params(_: impl Fn() -> Option<ParameterIn>) -> Vec<Parameter> {
        vec![header::<u64>(
            "Inference-Header-Content-Length",
            "Length of the JSON part of a binary-extension body",
        )]
    }
}

// ---------------------------------------------------------------------------------------------
// Open Inference Protocol v2 (REST)

/// A request parameter value: OIP allows booleans, numbers and strings.
pub(crate) struct OipParameter;

impl PartialSchema for OipParameter {
    fn schema() -> RefOr<Schema> {
        ObjectBuilder::new()
            .schema_type(SchemaType::Array(vec![
                Type::Boolean,
                Type::Number,
                Type::String,
            ]))
            .into()
    }
}

impl ToSchema for OipParameter {}

/// Tensor data in the JSON form: numbers (FP32, UINT8) or strings (BYTES), row-major, flat or
/// nested.
pub(crate) struct OipTensorData;

impl PartialSchema for OipTensorData {
    fn schema() -> RefOr<Schema> {
        ArrayBuilder::new()
            .items(
                AnyOfBuilder::new()
                    .item(ObjectBuilder::new().schema_type(Type::Number))
                    .item(ObjectBuilder::new().schema_type(Type::String))
                    .item(Ref::from_schema_name("OipTensorData")),
            )
            .into()
    }
}

impl ToSchema for OipTensorData {}

/// `GET /v2/health/live`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipLive {
    /// Always true while the server answers.
    pub live: bool,
}

/// `GET /v2/health/ready` (200 when true, 503 when false).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipReady {
    /// Models loaded and not draining.
    pub ready: bool,
}

/// `POST /v2/repository/index`: the request (an empty body is `{}`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct RepositoryIndexRequest {
    /// Only the models that are served.
    #[serde(default)]
    pub ready: bool,
}

/// One model of the repository index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct RepositoryIndexEntry {
    /// The model.
    pub name: String,
    /// The served version.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub version: Option<String>,
    /// `READY` or `UNAVAILABLE`.
    pub state: String,
    /// Why it is not served, or why its last load failed while the old version serves on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl From<crate::repository::IndexEntry> for RepositoryIndexEntry {
    fn from(e: crate::repository::IndexEntry) -> Self {
        let crate::repository::IndexEntry {
            name,
            version,
            state,
            reason,
        } = e;
        Self {
            name,
            version,
            state: state.as_str().into(),
            reason,
        }
    }
}

/// `POST /v2/repository/models/{name}/load` and `…/unload`: the request (an empty body is
/// `{}`). Parameters that override a model's configuration or files are refused;
/// `unload_dependents` is accepted (no model has dependents).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct RepositoryModelRequest {
    /// Triton's load and unload parameters.
    #[serde(default)]
    pub parameters: BTreeMap<String, RepositoryParameter>,
}

/// The value of a load or unload parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(untagged)]
pub(crate) enum RepositoryParameter {
    /// A flag (`unload_dependents`).
    Flag(bool),
    /// A number.
    Number(i64),
    /// A text (Triton's `config`, or a file's base64 content).
    Text(String),
}

/// `GET /v2/models/{name}/ready`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipModelReady {
    /// The model.
    pub name: String,
    /// Whether it takes requests.
    pub ready: bool,
}

/// `GET /v2`: server metadata (fields in alphabetical order, as always sent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipServerMetadata {
    /// Protocol extensions (`binary_tensor_data`).
    pub extensions: Vec<String>,
    /// `aranet`.
    pub name: String,
    /// The server's version.
    pub version: String,
}

/// Name, datatype and shape of a model's tensor (-1: any size).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipTensorMetadata {
    /// `FP32`, `UINT8` or `BYTES`.
    pub datatype: String,
    /// The tensor's name.
    pub name: String,
    /// Its shape.
    pub shape: Vec<i64>,
}

/// `GET /v2/models/{name}`: model metadata (fields in alphabetical order, as always sent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipModelMetadata {
    /// Inputs: `points` (required), `reference`.
    pub inputs: Vec<OipTensorMetadata>,
    /// The model.
    pub name: String,
    /// Outputs: `completed`, `source`, `predicted`, `report`.
    pub outputs: Vec<OipTensorMetadata>,
    /// `aranet_burn`.
    pub platform: String,
    /// Its one version.
    pub versions: Vec<String>,
}

/// `GET /v2/models/{name}/config`: Triton's model configuration, the fields aranet fills
/// (in Triton's JSON form: its field names, enum names as strings, int64 as numbers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipModelConfig {
    /// The model.
    pub name: String,
    /// `aranet_burn`.
    pub platform: String,
    /// `aranet`.
    pub backend: String,
    /// The versions served: the latest N.
    pub version_policy: OipVersionPolicy,
    /// 0: the tensors carry no batch dimension (the server batches whole requests).
    pub max_batch_size: i32,
    /// `points` and the optional `reference`.
    pub input: Vec<OipConfigInput>,
    /// `completed`, `source`, `predicted`, `report`.
    pub output: Vec<OipConfigOutput>,
    /// The server-side batcher.
    pub dynamic_batching: OipDynamicBatching,
    /// The inference threads, as one group of CPU instances.
    pub instance_group: Vec<OipInstanceGroup>,
    /// What Triton's fields cannot say: `aranet_max_batch` (requests per inference call),
    /// `aranet_version`, `aranet_arch`, `aranet_pose_frame`.
    pub parameters: BTreeMap<String, OipModelParameter>,
}

/// Triton's version policy: the latest `num_versions`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipVersionPolicy {
    /// The latest versions served.
    pub latest: OipLatestVersions,
}

/// How many of the latest versions are served.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipLatestVersions {
    /// Their number.
    pub num_versions: u32,
}

/// An input of Triton's model configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipConfigInput {
    /// `points` or `reference`.
    pub name: String,
    /// `TYPE_FP32`.
    pub data_type: String,
    /// `FORMAT_NONE`.
    pub format: String,
    /// `[-1, 3]`.
    pub dims: Vec<i64>,
    /// Whether a request may leave it out.
    pub optional: bool,
}

/// An output of Triton's model configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipConfigOutput {
    /// The output's name.
    pub name: String,
    /// `TYPE_FP32`, `TYPE_UINT8` or `TYPE_STRING` (`report`).
    pub data_type: String,
    /// Its dims, -1 for the points' count.
    pub dims: Vec<i64>,
}

/// The server-side batcher in Triton's terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipDynamicBatching {
    /// How long the first request of a batch waits for company, µs.
    pub max_queue_delay_microseconds: u64,
    /// Priority levels, 1 the highest.
    pub priority_levels: u64,
    /// The level of a request that names none.
    pub default_priority_level: u64,
    /// The default level's queue.
    pub default_queue_policy: OipQueuePolicy,
}

/// A queue's policy in Triton's terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipQueuePolicy {
    /// `REJECT`: a request past its deadline is answered with an error.
    pub timeout_action: String,
    /// Deadline of a request that names none, µs (0: none).
    pub default_timeout_microseconds: u64,
    /// Whether a request may name its own deadline.
    pub allow_timeout_override: bool,
    /// Requests the queue holds now, every level together.
    pub max_queue_size: u32,
}

/// A group of model instances in Triton's terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipInstanceGroup {
    /// The model's name.
    pub name: String,
    /// `KIND_CPU`.
    pub kind: String,
    /// Inference threads.
    pub count: i32,
}

/// A string parameter of Triton's model configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipModelParameter {
    /// Its value.
    pub string_value: String,
}

/// `GET /v2/models[/{name}[/versions/{version}]]/stats`: Triton's statistics, one entry per
/// served version.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipModelStats {
    /// The versions the call names.
    pub model_stats: Vec<OipVersionStats>,
}

/// One served version's statistics, in Triton's form.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipVersionStats {
    /// The model.
    pub name: String,
    /// The version.
    pub version: String,
    /// When the last answer left, ms since the Unix epoch (0: none yet).
    pub last_inference: u64,
    /// Requests inferred.
    pub inference_count: u64,
    /// Inference calls (batches).
    pub execution_count: u64,
    /// Counts and summed durations per phase.
    pub inference_stats: OipInferStats,
    /// Per batch size: not kept (empty).
    pub batch_stats: Vec<OipBatchStats>,
}

/// Triton's per-batch-size compute times (the list is empty: not kept).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipBatchStats {
    /// The batch size.
    pub batch_size: u64,
    /// Pre-processing.
    pub compute_input: OipStatDuration,
    /// Inference.
    pub compute_infer: OipStatDuration,
    /// Post-processing.
    pub compute_output: OipStatDuration,
}

/// Counts and summed durations, Triton's `InferStatistics`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipInferStats {
    /// Answered requests: arrival to answer.
    pub success: OipStatDuration,
    /// Failed requests.
    pub fail: OipStatDuration,
    /// Waits in the batch queue.
    pub queue: OipStatDuration,
    /// Parsing, validation, normalisation, sampling.
    pub compute_input: OipStatDuration,
    /// The inference call each request was part of.
    pub compute_infer: OipStatDuration,
    /// Post-processing.
    pub compute_output: OipStatDuration,
    /// No response cache: zero.
    pub cache_hit: OipStatDuration,
    /// No response cache: zero.
    pub cache_miss: OipStatDuration,
}

/// A count and its summed duration in ns, Triton's `StatisticDuration`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipStatDuration {
    /// How many.
    pub count: u64,
    /// Their summed duration, ns.
    pub ns: u64,
}

impl From<crate::stats::Duration64> for OipStatDuration {
    fn from(d: crate::stats::Duration64) -> Self {
        Self {
            count: d.count,
            ns: d.ns,
        }
    }
}

impl From<(String, String, crate::stats::StatsSnapshot)> for OipVersionStats {
    fn from((name, version, s): (String, String, crate::stats::StatsSnapshot)) -> Self {
        let zero = OipStatDuration { count: 0, ns: 0 };
        Self {
            name,
            version,
            last_inference: s.last_inference_ms,
            inference_count: s.inferences,
            execution_count: s.executions,
            inference_stats: OipInferStats {
                success: s.success.into(),
                fail: s.fail.into(),
                queue: s.queue.into(),
                compute_input: s.compute_input.into(),
                compute_infer: s.compute_infer.into(),
                compute_output: s.compute_output.into(),
                cache_hit: zero,
                cache_miss: zero,
            },
            batch_stats: vec![],
        }
    }
}

/// An input tensor of an inference request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipInferInput {
    /// `points` or `reference`.
    pub name: String,
    /// `[N, 3]` or `[1, N, 3]`.
    pub shape: Vec<i64>,
    /// `FP32`.
    pub datatype: String,
    /// `binary_data_size` when the data follows the JSON in the binary extension.
    #[serde(default)]
    #[schema(value_type = HashMap<String, OipParameter>)]
    pub parameters: HashMap<String, Value>,
    /// The values, when not binary.
    #[serde(default)]
    #[schema(value_type = Option<OipTensorData>, nullable = false)]
    pub data: Option<Value>,
}

/// A requested output of an inference request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipRequestedOutput {
    /// `completed`, `source`, `predicted` or `report`.
    pub name: String,
    /// `binary_data` asks for the binary form of this output.
    #[serde(default)]
    #[schema(value_type = HashMap<String, OipParameter>)]
    pub parameters: HashMap<String, Value>,
}

/// An inference request (the JSON part of a binary-extension body).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipInferRequest {
    /// Echoed in the answer.
    #[serde(default)]
    #[schema(nullable = false)]
    pub id: Option<String>,
    /// `timeout_ms`, `sampling` (`fps`, `random`), `seed`, `surface_k`, `hole_threshold`,
    /// `priority`, `remove_plane` (a bool), `binary_data_output`; others are ignored.
    #[serde(default)]
    #[schema(value_type = HashMap<String, OipParameter>)]
    pub parameters: HashMap<String, Value>,
    /// The input tensors.
    pub inputs: Vec<OipInferInput>,
    /// The outputs to answer (all when empty).
    #[serde(default)]
    pub outputs: Vec<OipRequestedOutput>,
}

/// Parameters of an output tensor sent in binary.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipOutputParameters {
    /// Bytes of this tensor in the binary part of the body.
    pub binary_data_size: usize,
}

/// An output tensor of an inference answer (fields in alphabetical order, as always sent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipOutputTensor {
    /// The values, unless sent in binary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<OipTensorData>, nullable = false)]
    pub data: Option<Value>,
    /// `FP32`, `UINT8` or `BYTES`.
    pub datatype: String,
    /// `completed`, `source`, `predicted` or `report`.
    pub name: String,
    /// Present when the tensor is sent in binary.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub parameters: Option<OipOutputParameters>,
    /// Its shape.
    pub shape: Vec<i64>,
}

/// An inference answer (the JSON part of a binary-extension body; fields in alphabetical order,
/// as always sent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub(crate) struct OipInferResponse {
    /// The request's `id`, when it had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(nullable = false)]
    pub id: Option<String>,
    /// The model.
    pub model_name: String,
    /// Its version.
    pub model_version: String,
    /// The output tensors.
    pub outputs: Vec<OipOutputTensor>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;
    use serde_json::json;

    /// Serialised directly, as the handlers do.
    fn text<T: Serialize>(v: &T) -> String {
        serde_json::to_string(v).unwrap()
    }

    /// Serialised through `Value`, as the handlers did for the model and OIP objects (sorted
    /// keys); equal to [`text`] only when the fields are declared in alphabetical order.
    fn through_value<T: Serialize>(v: &T) -> String {
        serde_json::to_value(v).unwrap().to_string()
    }

    fn core_completion(reference: bool, calibrated: bool) -> aranet_core::Completion {
        use aranet_core::pipeline::{Quality as Q, QualityBasis as B};
        aranet_core::Completion {
            model: "rail".into(),
            version: "1".into(),
            request_id: "abc".into(),
            points: vec![[0.1, -2.5, 3.0], [1e-7, 4.25, -0.3]],
            source: vec![0, 1],
            predicted: vec![[1e-7, 4.25, -0.3]],
            sampling: core_pipeline::SamplingReport {
                input_points: 1000,
                model_points: 2048,
                method: core_pipeline::SamplingMethod::ZeroFill,
                support_plane_points: calibrated.then_some(4321),
            },
            timing_ms: aranet_core::completion::Timing {
                queue: 0.25,
                preprocess: 1.0 / 3.0,
                inference: 12.5,
                postprocess: 0.1,
                total: 14.0,
            },
            batch_size: 3,
            quality: Q {
                basis: if reference {
                    B::Reference
                } else {
                    B::ReferenceFree
                },
                reference: reference.then_some(core_metrics::ReferenceMetrics {
                    gt_to_pre: 0.001,
                    pre_to_gt: 0.002,
                    chamfer_l2: 0.003,
                    chamfer_l1: 0.04,
                    f_score: 0.9,
                    hausdorff: 0.2,
                    emd: calibrated.then_some(0.05),
                }),
                signals: core_metrics::quality::FreeSignals {
                    seam_gap: 0.01,
                    density_cv: 0.3,
                    missing_ratio_estimate: 0.25,
                    coarse_fine_consistency: 0.002,
                },
                plausibility: calibrated.then_some(0.7314f32),
                expected_gt_to_pre: calibrated.then_some(core_calibration::Expected {
                    value: 0.001,
                    low: 0.0005,
                    high: 0.002,
                }),
                surface: core_pipeline::SurfaceFilter {
                    k: 1.5,
                    kept: 1,
                    dropped: 511,
                },
                strays: calibrated.then_some(core_pipeline::StrayFilter {
                    factor: 2.0,
                    dropped: 3,
                }),
                hole: core_pipeline::HoleGate {
                    probability: calibrated.then_some(0.875),
                    threshold: 0.5,
                    dropped: 0,
                },
                familiarity: calibrated.then_some(0.375),
                failure_risk: calibrated.then_some(0.125),
            },
        }
    }

    #[test]
    fn a_completion_is_sent_byte_for_byte_as_the_core_serialises_it() {
        for (reference, calibrated) in [(false, false), (true, false), (false, true), (true, true)]
        {
            let core = core_completion(reference, calibrated);
            let wire = Completion::from(core.clone());
            assert_eq!(
                text(&wire),
                text(&core),
                "reference {reference}, calibrated {calibrated}"
            );
            // The OIP report goes through `Value`: the same there too.
            assert_eq!(
                through_value(&wire.quality),
                through_value(&core.quality),
                "report quality"
            );
            let back: Completion = serde_json::from_str(&text(&wire)).unwrap();
            assert_eq!(back, wire);
        }
    }

    #[test]
    fn wire_enums_carry_the_core_names() {
        for a in aranet_core::Arch::ALL {
            assert_eq!(json!(Arch::from(a)), json!(a));
        }
        for m in [
            aranet_core::InputMode::Resample,
            aranet_core::InputMode::ZeroFill,
        ] {
            assert_eq!(json!(InputMode::from(m)), json!(m));
        }
        for k in [
            aranet_core::OutputKind::MissingRegion,
            aranet_core::OutputKind::Complete,
        ] {
            assert_eq!(json!(OutputMode::from(k)), json!(k));
        }
        use core_pipeline::SamplingMethod as M;
        for m in [M::Fps, M::Random, M::Repeat, M::ZeroFill, M::None] {
            assert_eq!(json!(SamplingMethod::from(m)), json!(m));
        }
        for b in [
            core_pipeline::QualityBasis::Reference,
            core_pipeline::QualityBasis::ReferenceFree,
        ] {
            assert_eq!(json!(QualityBasis::from(b)), json!(b));
        }
        for s in [
            core_pipeline::Sampling::Fps,
            core_pipeline::Sampling::Random,
        ] {
            let wire: Sampling = serde_json::from_value(json!(s)).unwrap();
            assert_eq!(core_pipeline::Sampling::from(wire), s);
        }
    }

    #[test]
    fn request_bodies_parse_as_before() {
        let body: CompletionRequest = serde_json::from_str(
            r#"{"points": [[1, 2, 3]], "options": {"timeout_ms": 50, "sampling": "random", "seed": 7, "surface_k": 1.5}}"#,
        )
        .unwrap();
        assert_eq!(body.points, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(body.reference, None);
        assert_eq!(
            aranet_core::RequestOptions::try_from(body.options.unwrap()).unwrap(),
            aranet_core::RequestOptions {
                timeout_ms: Some(50),
                sampling: Some(core_pipeline::Sampling::Random),
                seed: Some(7),
                surface_k: Some(1.5),
                stray_factor: None,
                hole_threshold: None,
                priority: None,
                remove_plane: None,
                pose_hint: aranet_core::PoseHint::None,
            }
        );
        let unknown = serde_json::from_str::<CompletionRequest>(r#"{"points": [], "colour": 1}"#);
        assert!(
            unknown
                .unwrap_err()
                .to_string()
                .contains("unknown field `colour`")
        );
        let option = serde_json::from_str::<CompletionRequest>(
            r#"{"points": [], "options": {"sampling": "best"}}"#,
        );
        assert!(
            option
                .unwrap_err()
                .to_string()
                .contains("unknown variant `best`, expected `fps` or `random`")
        );
        // Serde's name of the body, in its errors, is the one it always had.
        let shape = serde_json::from_str::<CompletionRequest>("[]").unwrap_err();
        assert!(shape.to_string().contains("struct JsonBody"), "{shape}");
    }

    /// `pose` and `up` parse from the body (`up` an array) and the query (`up` as `x,y,z`) into
    /// one hint; both at once, a zero or short `up` and an unknown pose are refused by name.
    #[test]
    fn the_pose_hint_parses_from_the_body_and_the_query() {
        use aranet_core::PoseHint;
        let hint =
            |o: RequestOptions| aranet_core::RequestOptions::try_from(o).map(|o| o.pose_hint);
        let body = |options: &str| -> Result<RequestOptions, String> {
            serde_json::from_str::<CompletionRequest>(&format!(
                r#"{{"points": [[1, 2, 3]], "options": {options}}}"#
            ))
            .map(|b| b.options.unwrap())
            .map_err(|e| e.to_string())
        };
        let query = |q: &str| -> Result<RequestOptions, String> {
            let uri: axum::http::Uri = format!("/v1/complete?{q}").parse().unwrap();
            axum::extract::Query::<RequestOptions>::try_from_uri(&uri)
                .map(|axum::extract::Query(o)| o)
                .map_err(|e| e.body_text())
        };
        for (options, expected) in [
            (body("{}"), PoseHint::None),
            (body(r#"{"pose": "any"}"#), PoseHint::None),
            (body(r#"{"pose": "canonical"}"#), PoseHint::Canonical),
            (
                body(r#"{"up": [0, -1, 0.5]}"#),
                PoseHint::Up([0.0, -1.0, 0.5]),
            ),
            (body(r#"{"up": null}"#), PoseHint::None),
            (query("pose=canonical&seed=1"), PoseHint::Canonical),
            (query("up=0,-1,0.5"), PoseHint::Up([0.0, -1.0, 0.5])),
            (query("seed=1"), PoseHint::None),
        ] {
            assert_eq!(hint(options.unwrap()).unwrap(), expected);
        }
        for wrong in [r#"{"up": [0, 1]}"#, r#"{"up": "north"}"#, r#"{"up": 3}"#] {
            let err = body(wrong).unwrap_err();
            assert!(err.contains("`up` as three numbers"), "{wrong}: {err}");
        }
        assert!(
            body(r#"{"pose": "upright"}"#)
                .unwrap_err()
                .contains("unknown variant")
        );
        assert!(
            query("up=1,2")
                .unwrap_err()
                .contains("`up` as three numbers")
        );
        for refused in [
            body(r#"{"pose": "canonical", "up": [0, 0, 1]}"#),
            body(r#"{"up": [0, 0, 0]}"#),
            query("up=0,0,NaN"),
        ] {
            let err = hint(refused.unwrap()).unwrap_err();
            assert!(
                matches!(&err, ServeError::InvalidArgument(m) if m.contains("`up`")),
                "{err:?}"
            );
        }
    }

    #[test]
    fn remove_plane_parses_from_the_body_and_the_query_and_its_count_is_sent() {
        let body: CompletionRequest =
            serde_json::from_str(r#"{"points": [[1, 2, 3]], "options": {"remove_plane": true}}"#)
                .unwrap();
        let options = aranet_core::RequestOptions::try_from(body.options.unwrap()).unwrap();
        assert_eq!(options.remove_plane, Some(true));
        let wrong = serde_json::from_str::<CompletionRequest>(
            r#"{"points": [], "options": {"remove_plane": 3}}"#,
        )
        .unwrap_err()
        .to_string();
        assert!(
            wrong.contains("invalid type: integer `3`, expected `remove_plane` as true or false"),
            "{wrong}"
        );
        for (text, expected) in [("null", None), ("false", Some(false))] {
            let o: RequestOptions =
                serde_json::from_str(&format!(r#"{{"remove_plane": {text}}}"#)).unwrap();
            assert_eq!(o.remove_plane, expected, "{text}");
        }
        let o: RequestOptions = serde_json::from_str("{}").unwrap();
        assert_eq!(o.remove_plane, None);
        for (query, expected) in [
            ("remove_plane=true", Some(true)),
            ("remove_plane=false&seed=2", Some(false)),
            ("seed=2", None),
        ] {
            let uri: axum::http::Uri = format!("/v1/complete?{query}").parse().unwrap();
            let axum::extract::Query(o) =
                axum::extract::Query::<RequestOptions>::try_from_uri(&uri).unwrap();
            assert_eq!(o.remove_plane, expected, "{query}");
        }
        let uri: axum::http::Uri = "/v1/complete?remove_plane=3".parse().unwrap();
        let wrong = axum::extract::Query::<RequestOptions>::try_from_uri(&uri).unwrap_err();
        assert!(
            wrong.body_text().contains("remove_plane"),
            "{}",
            wrong.body_text()
        );

        // The count follows the method; null when removal was not asked for.
        let mut core = core_completion(false, false);
        let sent = |c: &aranet_core::Completion| {
            serde_json::to_value(Completion::from(c.clone())).unwrap()["sampling"].clone()
        };
        assert_eq!(
            sent(&core),
            json!({"input_points": 1000, "model_points": 2048, "method": "zero_fill",
                   "support_plane_points": null})
        );
        core.sampling.support_plane_points = Some(0);
        assert_eq!(sent(&core)["support_plane_points"], 0);
        core.sampling.support_plane_points = Some(250);
        let text = text(&Completion::from(core.clone()));
        assert!(
            text.contains(r#""method":"zero_fill","support_plane_points":250}"#),
            "{text}"
        );
    }

    #[test]
    fn models_and_errors_are_sent_as_through_a_sorted_value() {
        let info = repository::ModelInfo {
            name: "rail".into(),
            arch: aranet_core::Arch::AranetCompact,
            version: "1".into(),
            input_mode: aranet_core::InputMode::ZeroFill,
            output_mode: aranet_core::OutputKind::MissingRegion,
            input_points: vec![2048, 1024, 512],
            output_points: 512,
            calibrated: true,
            discriminator: false,
            training_data_hash: None,
            surface_k: 0.0,
            stray_factor: 3.0,
            pose_frame: aranet_core::PoseFrame::Principal,
            hole_gate: true,
            hole_threshold: 0.25,
            default: true,
        };
        let list = ModelList {
            failed: vec![LoadFailure::from(repository::LoadFailure {
                dir: "/m/broken".into(),
                error: "no model.toml".into(),
            })],
            models: vec![info.into()],
        };
        let expected = concat!(
            r#"{"failed":[{"dir":"/m/broken","error":"no model.toml"}],"models":[{"arch":"aranet-compact","#,
            r#""calibrated":true,"default":true,"discriminator":false,"hole_gate":true,"#,
            r#""hole_threshold":0.25,"input_mode":"zero_fill","#,
            r#""input_points":[2048,1024,512],"name":"rail","output_mode":"missing_region","#,
            r#""output_points":512,"pose_frame":"principal","stray_factor":3.0,"surface_k":0.0,"#,
            r#""training_data_hash":null,"version":"1"}]}"#
        );
        assert_eq!(text(&list), expected);
        assert_eq!(through_value(&list), expected);
        let error = ErrorBody {
            error: ErrorDetail {
                code: "not_found".into(),
                message: "unknown model `x`".into(),
            },
        };
        assert_eq!(
            text(&error),
            r#"{"error":{"code":"not_found","message":"unknown model `x`"}}"#
        );
        assert_eq!(
            text(&OipError { error: "m".into() }),
            json!({"error": "m"}).to_string()
        );
    }

    #[test]
    fn oip_objects_are_sent_as_the_json_values_they_were_built_as() {
        let t = |n: &str, d: &str, s: Vec<i64>| OipTensorMetadata {
            datatype: d.into(),
            name: n.into(),
            shape: s,
        };
        let metadata = OipModelMetadata {
            inputs: vec![t("points", "FP32", vec![-1, 3])],
            name: "rail".into(),
            outputs: vec![
                t("source", "UINT8", vec![-1]),
                t("report", "BYTES", vec![1]),
            ],
            platform: "aranet_burn".into(),
            versions: vec!["1".into()],
        };
        let old = json!({"name": "rail", "versions": ["1"], "platform": "aranet_burn",
            "inputs": [{"name": "points", "datatype": "FP32", "shape": [-1, 3]}],
            "outputs": [{"name": "source", "datatype": "UINT8", "shape": [-1]},
                        {"name": "report", "datatype": "BYTES", "shape": [1]}]});
        assert_eq!(text(&metadata), old.to_string());
        let server = OipServerMetadata {
            extensions: vec!["binary_tensor_data".into()],
            name: "aranet".into(),
            version: "9".into(),
        };
        let old = json!({"name": "aranet", "version": "9", "extensions": ["binary_tensor_data"]});
        assert_eq!(text(&server), old.to_string());
        assert_eq!(
            text(&OipModelReady {
                name: "rail".into(),
                ready: true
            }),
            json!({"name": "rail", "ready": true}).to_string()
        );
        let data = json!([0.1f32, 2.0f32]);
        for id in [None, Some("req-1".to_string())] {
            let answer = OipInferResponse {
                id: id.clone(),
                model_name: "rail".into(),
                model_version: "1".into(),
                outputs: vec![
                    OipOutputTensor {
                        data: Some(data.clone()),
                        datatype: "FP32".into(),
                        name: "completed".into(),
                        parameters: None,
                        shape: vec![2, 3],
                    },
                    OipOutputTensor {
                        data: None,
                        datatype: "BYTES".into(),
                        name: "report".into(),
                        parameters: Some(OipOutputParameters {
                            binary_data_size: 10,
                        }),
                        shape: vec![1],
                    },
                ],
            };
            let mut old = json!({"model_name": "rail", "model_version": "1", "outputs": [
                {"name": "completed", "datatype": "FP32", "shape": [2, 3], "data": data},
                {"name": "report", "datatype": "BYTES", "shape": [1],
                 "parameters": {"binary_data_size": 10}}]});
            if let Some(id) = id {
                old["id"] = json!(id);
            }
            assert_eq!(text(&answer), old.to_string());
        }
    }
}
