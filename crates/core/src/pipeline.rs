//! The completion pipeline around the model, on plain point lists: validation, PF-Net
//! normalisation, sampling to the model's input size, the FPS pyramid of input scales
//! ([`prepare`]); then the way back to the caller's units, observed ∪ predicted with a source
//! mask, and the quality block ([`finish`]). Both are CPU work the service runs off the async
//! workers, in parallel with inference.

use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use aranet_geometry::cloud::answer::AnswerGeometry;
use aranet_geometry::cloud::fps::farthest_point_sample;
pub use aranet_geometry::cloud::normalize::PoseHint;
use aranet_geometry::cloud::normalize::Transform;
use aranet_geometry::cloud::plane::{PlaneOptions, remove_support_plane};
use aranet_geometry::cloud::{CloudError, Point};
use aranet_geometry::metrics::quality::{FreeSignals, free_signals};
use aranet_geometry::metrics::{MetricOptions, MetricsError, ReferenceMetrics, reference_metrics};

use crate::calibration::{Calibration, Expected};
use crate::completer::{ItemPrediction, MultiScaleCloud};
use crate::error::CompletionError;

/// Fewest points a scan may have.
pub const MIN_POINTS: usize = 64;

/// How a scan larger than the model's input is reduced to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sampling {
    /// Farthest point sampling (deterministic, even coverage).
    #[default]
    Fps,
    /// Uniform random subset (seeded, faster on huge scans).
    Random,
}

/// How a scan with fewer points than the model reads is brought up to its input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputMode {
    /// Repeat points (FPS order) up to the input size.
    #[default]
    Resample,
    /// PF-Net's training input: the missing places hold points at the origin.
    ZeroFill,
}

/// The frame a model reads a scan in, after PF-Net's normalisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseFrame {
    /// The scan's own axes, as the caller sent it (a model trained in the generator's pose).
    #[default]
    Scan,
    /// The scan's principal axes
    /// ([`Transform::principal`](aranet_geometry::cloud::normalize::Transform::principal)):
    /// the same input for every pose of the scan.
    Principal,
}

impl PoseFrame {
    /// The normalisation of `points` into this frame; a principal-frame model reads a scan in
    /// the frame the caller's `hint` picks ([`Transform::hinted`]), a scan-frame model ignores
    /// hints.
    pub fn transform(self, points: &[Point], hint: PoseHint) -> Result<Transform, CloudError> {
        match self {
            PoseFrame::Scan => Transform::fit(points),
            PoseFrame::Principal => Transform::hinted(points, hint),
        }
    }

    /// The name in manifests and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PoseFrame::Scan => "scan",
            PoseFrame::Principal => "principal",
        }
    }
}

/// An `up` hint from its text form, `x,y,z` (a query string's, a command line's).
pub fn up_of_text(text: &str) -> Result<[f64; 3], CompletionError> {
    let numbers: Option<Vec<f64>> = text.split(',').map(|c| c.trim().parse().ok()).collect();
    numbers
        .and_then(|v| <[f64; 3]>::try_from(v).ok())
        .ok_or_else(|| {
            CompletionError::InvalidArgument(format!("`up` as three numbers x,y,z, got `{text}`"))
        })
}

/// What the model reads.
#[derive(Debug, Clone, PartialEq)]
pub struct InputSpec {
    /// Points per input scale, finest first.
    pub scales: Vec<usize>,
    /// How a scan smaller than the finest scale is brought up to it.
    pub input_mode: InputMode,
    /// The frame the scan is turned into after normalisation.
    pub pose_frame: PoseFrame,
}

/// How the scan became the model's input (the `sampling` block of the answer).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SamplingReport {
    /// Points the caller sent.
    pub input_points: usize,
    /// Points the model read at its finest scale.
    pub model_points: usize,
    /// How it got there.
    pub method: SamplingMethod,
    /// Points of the scan's support plane removed before completion ([`without_support_plane`]);
    /// 0 when no plane qualified, `None` when removal was not asked for.
    pub support_plane_points: Option<usize>,
}

/// How a scan was brought to the model's input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SamplingMethod {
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

impl SamplingMethod {
    /// The name the answer carries (`fps`, `random`, `repeat`, `zero_fill`, `none`).
    pub fn name(self) -> &'static str {
        match self {
            SamplingMethod::Fps => "fps",
            SamplingMethod::Random => "random",
            SamplingMethod::Repeat => "repeat",
            SamplingMethod::ZeroFill => "zero_fill",
            SamplingMethod::None => "none",
        }
    }
}

/// A scan ready for the model.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The normalisation fitted to the scan.
    pub transform: Transform,
    /// The model input, in the normalised frame.
    pub input: MultiScaleCloud,
    /// The observed points the model read (without zero fill), normalised.
    pub observed: Vec<Point>,
    /// How the scan was sampled.
    pub sampling: SamplingReport,
}

impl Prepared {
    /// Moves the model input out (for the batcher or the completer), leaving it empty.
    pub fn take_input(&mut self) -> MultiScaleCloud {
        std::mem::take(&mut self.input)
    }
}

/// Checks a caller's cloud: at least [`MIN_POINTS`], at most `max_points`, all finite.
pub fn validate(points: &[Point], what: &str, max_points: usize) -> Result<(), CompletionError> {
    if points.len() < MIN_POINTS {
        return Err(CompletionError::InvalidArgument(format!(
            "{what} has {} points; at least {MIN_POINTS} are needed",
            points.len()
        )));
    }
    if points.len() > max_points {
        return Err(CompletionError::TooLarge(format!(
            "{what} has {} points; the limit is {max_points}",
            points.len()
        )));
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(CompletionError::InvalidArgument(format!(
            "{what}: point {i} has a non-finite coordinate"
        )));
    }
    Ok(())
}

/// The scan without its dominant support plane (the table or fixture the part rests on), found
/// by RANSAC ([`remove_support_plane`] with the default [`PlaneOptions`], a ChaCha8 stream from
/// `seed`), in the scan's order, and the number of points removed (0 when no plane qualifies).
/// A scan that the plane would leave empty, or one the search refuses, is an invalid argument.
pub fn without_support_plane(
    points: &[Point],
    seed: u64,
) -> Result<(Vec<Point>, usize), CompletionError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (kept, _) =
        remove_support_plane(points, &PlaneOptions::default(), &mut rng).map_err(|e| {
            CompletionError::InvalidArgument(format!("cannot remove the scan's support plane: {e}"))
        })?;
    if kept.is_empty() {
        return Err(CompletionError::InvalidArgument(format!(
            "the scan's {} points all lie on its support plane; nothing is left to complete",
            points.len()
        )));
    }
    let removed = points.len() - kept.len();
    Ok((kept, removed))
}

/// A normalised scan as the model's input: sampled (or padded) to the finest scale.
#[derive(Debug, Clone)]
pub struct Pyramid {
    /// The model input, finest scale first.
    pub input: MultiScaleCloud,
    /// The observed points the model read (without zero fill).
    pub observed: Vec<Point>,
    /// How the finest scale was reached.
    pub method: SamplingMethod,
}

/// Builds the model's input from an already normalised scan: the finest scale by `sampling`
/// (or padded by the spec's input mode), each coarser scale by FPS of the finest. Training and
/// evaluation call this directly where the frame is given; [`prepare`] fits it first.
pub fn pyramid(
    normalised: Vec<Point>,
    spec: &InputSpec,
    sampling: Sampling,
    seed: u64,
) -> Result<Pyramid, CompletionError> {
    let invalid = |e: CloudError| CompletionError::InvalidArgument(e.to_string());
    let n = *spec
        .scales
        .first()
        .ok_or_else(|| CompletionError::Internal("the model declares no input scale".into()))?;
    let (finest, observed, method) = if normalised.len() > n {
        let picked = match sampling {
            Sampling::Fps => farthest_point_sample(&normalised, n, 0).map_err(invalid)?,
            Sampling::Random => {
                sample(&mut ChaCha8Rng::seed_from_u64(seed), normalised.len(), n).into_vec()
            }
        };
        let chosen: Vec<Point> = picked.iter().map(|&i| normalised[i]).collect();
        let method = match sampling {
            Sampling::Fps => SamplingMethod::Fps,
            Sampling::Random => SamplingMethod::Random,
        };
        (chosen.clone(), chosen, method)
    } else if normalised.len() == n {
        (normalised.clone(), normalised, SamplingMethod::None)
    } else {
        match spec.input_mode {
            InputMode::Resample => {
                let picked = farthest_point_sample(&normalised, n, 0).map_err(invalid)?;
                let chosen = picked.iter().map(|&i| normalised[i]).collect();
                (chosen, normalised, SamplingMethod::Repeat)
            }
            InputMode::ZeroFill => {
                let mut filled = normalised.clone();
                filled.resize(n, [0.0; 3]);
                (filled, normalised, SamplingMethod::ZeroFill)
            }
        }
    };
    // FPS from one start is prefix-consistent: its first m picks are the FPS of size m. So one
    // FPS order serves every coarser scale, and a finest scale that FPS chose (from index 0)
    // is that order already.
    let coarser = &spec.scales[1..];
    let sampled: Vec<Point>;
    let order: &[Point] = match method {
        SamplingMethod::Fps | SamplingMethod::Repeat => &finest,
        _ => {
            let most = coarser.iter().copied().max().unwrap_or(0);
            let picked = farthest_point_sample(&finest, most, 0).map_err(invalid)?;
            sampled = picked.iter().map(|&i| finest[i]).collect();
            &sampled
        }
    };
    // FPS past the distinct points repeats its selection in order.
    let coarse: Vec<Vec<Point>> = coarser
        .iter()
        .map(|&size| (0..size).map(|k| order[k % order.len()]).collect())
        .collect();
    let scales: Vec<Vec<Point>> = std::iter::once(finest).chain(coarse).collect();
    Ok(Pyramid {
        input: MultiScaleCloud { scales },
        observed,
        method,
    })
}

/// Normalises a validated scan (PF-Net's unit sphere of the scan itself, turned into the
/// model's [`PoseFrame`] as `hint` picks it) and builds the model's input from it
/// ([`pyramid`]).
pub fn prepare(
    points: &[Point],
    spec: &InputSpec,
    hint: PoseHint,
    sampling: Sampling,
    seed: u64,
) -> Result<Prepared, CompletionError> {
    let transform = spec
        .pose_frame
        .transform(points, hint)
        .map_err(|e| CompletionError::InvalidArgument(e.to_string()))?;
    let normalised: Vec<Point> = points.iter().map(|&p| transform.apply(p)).collect();
    let model_points = spec.scales.first().copied().unwrap_or(0);
    let built = pyramid(normalised, spec, sampling, seed)?;
    Ok(Prepared {
        transform,
        input: built.input,
        observed: built.observed,
        sampling: SamplingReport {
            input_points: points.len(),
            model_points,
            method: built.method,
            support_plane_points: None,
        },
    })
}

/// What the quality block is based on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QualityBasis {
    /// A reference cloud was sent; its metrics fill `reference`.
    Reference,
    /// No reference: only the reference-free signals.
    ReferenceFree,
}

impl QualityBasis {
    /// The name the answer carries (`reference`, `reference_free`).
    pub fn name(self) -> &'static str {
        match self {
            QualityBasis::Reference => "reference",
            QualityBasis::ReferenceFree => "reference_free",
        }
    }
}

/// The `quality` block of an answer (docs/api.md), distances in normalised units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    /// What the block is based on.
    pub basis: QualityBasis,
    /// Metrics against the caller's reference; null without one.
    pub reference: Option<ReferenceMetrics>,
    /// Reference-free signals, always present.
    #[serde(flatten)]
    pub signals: FreeSignals,
    /// Discriminator score in [0, 1]; null when the model has no discriminator.
    pub plausibility: Option<f32>,
    /// Calibrated expectation of Gt→Pre; null when the model carries no calibration.
    pub expected_gt_to_pre: Option<Expected>,
    /// How many predicted points the surface filter kept.
    pub surface: SurfaceFilter,
    /// How many predicted points the stray filter dropped; absent when it is off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strays: Option<StrayFilter>,
    /// What the hole gate said and whether it dropped the prediction.
    pub hole: HoleGate,
    /// How familiar the scan is to the model, in [0, 1] (the share of held-out
    /// in-distribution scans whose latent lies at least as far from the model's reference);
    /// absent when the model carries no familiarity reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub familiarity: Option<f32>,
    /// The probability that the answer's predicted points lie farther from the part than the
    /// scan's own points would (its missing-region Chamfer above the copied scan's), from the
    /// latent and the signals; absent when the model carries no latent map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure_risk: Option<f32>,
}

/// The hole gate's verdict: a missing-region model always predicts its points, so where the
/// model carries a gate, its probability that the scan has a hole is compared with a threshold
/// and every predicted point is dropped below it (a complete scan gets nothing added).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HoleGate {
    /// The gate's probability that the scan has a hole; null when the model has no gate.
    pub probability: Option<f32>,
    /// The threshold used (the request's `hole_threshold`, else the model's).
    pub threshold: f32,
    /// Predicted points the gate dropped.
    pub dropped: usize,
}

/// One share the hole gate reads of a prediction beside the latent, at spacing factor `k`,
/// with its weight in the gate's logit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateTerm {
    /// Spacing factor (× the scan's median neighbour spacing).
    pub k: f32,
    /// Weight of the share in the gate's logit.
    pub weight: f32,
}

/// What the hole gate reads of a prediction beside the latent. A complete scan's prediction
/// falls mostly on its surface and spreads over all of it; a holed scan's lies in the hole and
/// reaches only the hole's rim. Each share moves the gate's logit by `weight × share`
/// (D-train-19, D-train-21).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GateTerms {
    /// The share of the prediction within `k` × the spacing of an observed point.
    pub surface: Option<GateTerm>,
    /// The share of the scan within `k` × its spacing of a predicted point.
    pub coverage: Option<GateTerm>,
}

/// The shares a gate's terms read of one prediction (0 where the gate has no such term).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GateShares {
    /// [`GateTerms::surface`]'s share.
    pub surface: f32,
    /// [`GateTerms::coverage`]'s share.
    pub coverage: f32,
}

impl GateTerms {
    /// Whether the gate reads the latent alone.
    pub fn is_empty(&self) -> bool {
        self.surface.is_none() && self.coverage.is_none()
    }

    /// The shares of the answer's prediction against its scan.
    pub fn shares(&self, answer: &AnswerGeometry) -> GateShares {
        GateShares {
            surface: self.surface.map_or(0.0, |t| answer.share_on(t.k)),
            coverage: self.coverage.map_or(0.0, |t| answer.covered_by(t.k)),
        }
    }

    /// The latent gate's probability `p` with the terms added to its logit.
    pub fn apply(&self, p: f32, shares: GateShares) -> f32 {
        let shift = self.surface.map_or(0.0, |t| t.weight * shares.surface)
            + self.coverage.map_or(0.0, |t| t.weight * shares.coverage);
        let p = p.clamp(1e-7, 1.0 - 1e-7);
        let z = (p / (1.0 - p)).ln() + shift;
        1.0 / (1.0 + (-z).exp())
    }
}

/// The hole gate's probability for one prediction: the latent gate's (`latent`, from the
/// completer), moved by the model's terms read from the answer's geometry; `None` without a
/// gate.
pub fn hole_probability(
    latent: Option<f32>,
    terms: &GateTerms,
    answer: &AnswerGeometry,
) -> Option<f32> {
    latent.map(|p| {
        if terms.is_empty() {
            p
        } else {
            terms.apply(p, terms.shares(answer))
        }
    })
}

/// The geometry of the answer to `prepared` (its model input against the prediction's finest
/// level), which the gate, the surface filter and the signals read.
pub fn answer_geometry(
    prepared: &Prepared,
    prediction: &ItemPrediction,
) -> Result<AnswerGeometry, CompletionError> {
    AnswerGeometry::new(&prepared.observed, &prediction.fine)
        .map_err(|e| CompletionError::Internal(format!("the answer's geometry: {e}")))
}

/// What the answer keeps of its prediction (normalised) and what each filter dropped.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Served {
    /// The predicted points kept.
    pub points: Vec<Point>,
    /// Predicted points dropped as lying on the scan's surface.
    pub on_surface: usize,
    /// Predicted points off the surface dropped as strays.
    pub strays: usize,
}

/// What the answer keeps of its prediction: nothing when the hole gate dropped it (`gated`),
/// else the predicted points off the scan's surface at factor `surface_k` that are no strays
/// at factor `stray_factor` ([`AnswerGeometry::strays`]).
pub fn served_prediction(
    answer: &AnswerGeometry,
    gated: bool,
    surface_k: f32,
    stray_factor: f32,
) -> Served {
    let mut served = Served::default();
    if gated {
        return served;
    }
    let strays = answer.strays(stray_factor);
    for ((&p, off), stray) in answer
        .predicted()
        .iter()
        .zip(answer.off(surface_k))
        .zip(strays)
    {
        match (off, stray) {
            (false, _) => served.on_surface += 1,
            (true, true) => served.strays += 1,
            (true, false) => served.points.push(p),
        }
    }
    served
}

/// The two filters on a prediction, as a request (or the model's defaults) sets them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Filters {
    /// Surface-filter factor ([`AnswerGeometry::off`]; 0 keeps every point).
    pub surface_k: f32,
    /// Stray-filter factor ([`AnswerGeometry::strays`]; 0 keeps every point).
    pub stray_factor: f32,
    /// Hole threshold (0 keeps the prediction whatever the gate says).
    pub hole_threshold: f32,
    /// The model's hole-gate terms beside the latent.
    pub hole_terms: GateTerms,
}

/// What the stray filter did: predicted points far from the rest of the prediction
/// ([`AnswerGeometry::strays`] at `factor`) are dropped after the surface filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StrayFilter {
    /// The factor used (the request's `stray_factor`, else the model's).
    pub factor: f32,
    /// Predicted points it dropped (of those the surface filter kept).
    pub dropped: usize,
}

/// What the surface filter did: predicted points within `k` × the scan's median neighbour
/// spacing of an observed point are dropped (`k = 0`: none), as they add nothing to the scan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SurfaceFilter {
    /// The factor used (the request's `surface_k`, else the model's).
    pub k: f32,
    /// Predicted points in the answer.
    pub kept: usize,
    /// Predicted points dropped as lying on the observed surface.
    pub dropped: usize,
}

/// The completed cloud in the caller's units.
#[derive(Debug, Clone, PartialEq)]
pub struct Completed {
    /// Observed (every point the caller sent) then predicted.
    pub points: Vec<Point>,
    /// 0 for observed, 1 for predicted, per point of `points`.
    pub source: Vec<u8>,
    /// The predicted points alone.
    pub predicted: Vec<Point>,
    /// The quality block.
    pub quality: Quality,
}

/// Drops the whole prediction when the hole gate's probability ([`hole_probability`]) is below
/// `filters.hole_threshold`, else the predicted points on the scan's surface
/// ([`AnswerGeometry::off`] with `filters.surface_k`); maps the rest back to the caller's
/// units, joins them to the scan and scores the answer; the reference-free signals read the
/// whole prediction (what the calibration was fitted on). `answer` is
/// [`answer_geometry`]`(prepared, prediction)`.
pub fn finish(
    scan: &[Point],
    prepared: &Prepared,
    prediction: &ItemPrediction,
    answer: &AnswerGeometry,
    reference: Option<&[Point]>,
    calibration: Option<&Calibration>,
    filters: Filters,
) -> Result<Completed, CompletionError> {
    let internal = |e: MetricsError| CompletionError::Internal(e.to_string());
    let probability = hole_probability(prediction.hole_probability, &filters.hole_terms, answer);
    let gated = probability.is_some_and(|p| p < filters.hole_threshold);
    let served = served_prediction(answer, gated, filters.surface_k, filters.stray_factor);
    let surface = SurfaceFilter {
        k: filters.surface_k.max(0.0),
        kept: served.points.len(),
        dropped: served.on_surface,
    };
    let strays = (filters.stray_factor > 0.0).then_some(StrayFilter {
        factor: filters.stray_factor,
        dropped: served.strays,
    });
    let kept = served.points;
    let hole = HoleGate {
        probability,
        threshold: filters.hole_threshold.max(0.0),
        dropped: if gated { prediction.fine.len() } else { 0 },
    };
    let predicted: Vec<Point> = kept.iter().map(|&p| prepared.transform.invert(p)).collect();
    let signals = free_signals(answer, &prediction.coarse).map_err(internal)?;
    let reference = match reference {
        Some(r) => {
            let gt: Vec<Point> = r.iter().map(|&p| prepared.transform.apply(p)).collect();
            // Scored on the answer itself: every point sent, then the prediction (D-serve-1).
            let completed: Vec<Point> = scan
                .iter()
                .map(|&p| prepared.transform.apply(p))
                .chain(kept.iter().copied())
                .collect();
            Some(reference_metrics(&completed, &gt, &MetricOptions::default()).map_err(internal)?)
        }
        None => None,
    };
    let mut points = Vec::with_capacity(scan.len() + predicted.len());
    points.extend_from_slice(scan);
    points.extend_from_slice(&predicted);
    let mut source = vec![0u8; scan.len()];
    source.resize(points.len(), 1);
    Ok(Completed {
        points,
        source,
        predicted,
        quality: Quality {
            basis: if reference.is_some() {
                QualityBasis::Reference
            } else {
                QualityBasis::ReferenceFree
            },
            reference,
            signals,
            plausibility: prediction.plausibility,
            expected_gt_to_pre: calibration
                .map(|c| c.expect(&signals, prediction.latent_terms.as_ref())),
            surface,
            hole,
            familiarity: prediction.familiarity,
            strays,
            failure_risk: calibration
                .and_then(|c| c.failure_risk(&signals, prediction.latent_terms.as_ref()))
                .map(|r| r as f32),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use aranet_geometry::cloud::dist_sq;

    fn sphere(n: usize, radius: f32, centre: Point) -> Vec<Point> {
        let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
        (0..n)
            .map(|i| {
                let y = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let r = (1.0 - y * y).sqrt();
                let t = golden * i as f32;
                [
                    centre[0] + radius * r * t.cos(),
                    centre[1] + radius * y,
                    centre[2] + radius * r * t.sin(),
                ]
            })
            .collect()
    }

    /// A 300-point sphere scan (radius 40 about x = 500) prepared at 256/128/64 points, its
    /// 64-point scale (on the scan's surface, normalised) and that scale at half the radius
    /// (inside, off the surface).
    fn sphere_scan() -> (Vec<Point>, Prepared, Vec<Point>, Vec<Point>) {
        let scan = sphere(300, 40.0, [500.0, 0.0, 0.0]);
        let p = prepared(&scan, InputMode::Resample, Sampling::Fps, 0);
        let on: Vec<Point> = p.input.scales[2].clone();
        let inside: Vec<Point> = on.iter().map(|q| q.map(|c| 0.5 * c)).collect();
        (scan, p, on, inside)
    }

    /// `scan` prepared for a scan-frame model reading `mode`, without a hint.
    fn prepared(scan: &[Point], mode: InputMode, sampling: Sampling, seed: u64) -> Prepared {
        prepare(scan, &spec(mode), PoseHint::None, sampling, seed).unwrap()
    }

    fn spec(mode: InputMode) -> InputSpec {
        InputSpec {
            scales: vec![256, 128, 64],
            input_mode: mode,
            pose_frame: PoseFrame::Scan,
        }
    }

    #[test]
    fn names_are_the_serialised_forms() {
        use SamplingMethod as M;
        for m in [M::Fps, M::Random, M::Repeat, M::ZeroFill, M::None] {
            assert_eq!(serde_json::to_value(m).unwrap(), m.name());
        }
        for b in [QualityBasis::Reference, QualityBasis::ReferenceFree] {
            assert_eq!(serde_json::to_value(b).unwrap(), b.name());
        }
    }

    #[test]
    fn large_scans_are_sampled_down_and_normalised() {
        let scan = sphere(5000, 250.0, [1000.0, -20.0, 5.0]);
        let p = prepared(&scan, InputMode::Resample, Sampling::Fps, 0);
        let sizes: Vec<usize> = p.input.scales.iter().map(Vec::len).collect();
        assert_eq!(sizes, [256, 128, 64]);
        assert_eq!(p.sampling.method, SamplingMethod::Fps);
        assert_eq!(p.sampling.input_points, 5000);
        let max_norm = p.input.scales[0]
            .iter()
            .map(|q| (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt())
            .fold(0.0f32, f32::max);
        assert!((0.95..=1.0001).contains(&max_norm), "{max_norm}");
        let r = prepared(&scan, InputMode::Resample, Sampling::Random, 3);
        assert_eq!(r.sampling.method, SamplingMethod::Random);
        assert_eq!(r.input.scales[0].len(), 256);
    }

    /// A lopsided scan (a cap of a sphere with a bar along one side) and the spec of a
    /// principal-frame model.
    fn lopsided_scan() -> (Vec<Point>, InputSpec) {
        let mut scan: Vec<Point> = sphere(400, 40.0, [500.0, 0.0, 0.0])
            .into_iter()
            .filter(|p| p[2] > -10.0)
            .collect();
        scan.extend((0..60).map(|i| [460.0 + 2.0 * i as f32, 45.0, 0.3 * i as f32]));
        let principal = InputSpec {
            pose_frame: PoseFrame::Principal,
            ..spec(InputMode::Resample)
        };
        (scan, principal)
    }

    #[test]
    fn the_principal_frame_gives_one_input_for_every_pose_of_a_scan() {
        let (scan, principal) = lopsided_scan();
        let reference = prepare(&scan, &principal, PoseHint::None, Sampling::Fps, 0).unwrap();
        let (s, c) = (0.9f32.sin(), 0.9f32.cos());
        for turn in [
            |p: Point, s: f32, c: f32| [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]],
            |p: Point, s: f32, c: f32| [p[0], c * p[1] - s * p[2], s * p[1] + c * p[2]],
            |p: Point, _: f32, _: f32| [p[2], p[0], p[1]],
        ] {
            let turned: Vec<Point> = scan.iter().map(|&p| turn(p, s, c)).collect();
            let scan_frame = prepared(&turned, InputMode::Resample, Sampling::Fps, 0);
            let got = prepare(&turned, &principal, PoseHint::None, Sampling::Fps, 0).unwrap();
            let nearest = |q: &Point, cloud: &[Point]| {
                cloud
                    .iter()
                    .map(|r| dist_sq(q, r))
                    .fold(f32::MAX, f32::min)
                    .sqrt()
            };
            // Every point sent, in the model's frame, point for point (the pyramid is FPS of
            // them, so its picks may differ where two distances tie to rounding).
            let gap = |input: &Prepared| {
                turned
                    .iter()
                    .zip(&scan)
                    .map(|(&a, &b)| {
                        dist_sq(&input.transform.apply(a), &reference.transform.apply(b)).sqrt()
                    })
                    .fold(0.0f32, f32::max)
            };
            assert!(gap(&got) < 1e-4, "{}", gap(&got));
            assert!(gap(&scan_frame) > 0.1, "the scan's own frame turns with it");
            // Back in the caller's frame, the transform undoes the turn.
            let back = got.transform.invert(got.input.scales[0][0]);
            assert!(nearest(&back, &turned) < 1e-2, "{back:?}");
        }
    }

    /// A principal-frame model reads a scan in the frame the hint picks (the scan's axes for a
    /// canonical pose, z along `up` for a known up); a scan-frame model ignores hints; a zero
    /// `up` is refused.
    #[test]
    fn a_pose_hint_picks_the_frame_of_a_principal_model() {
        let (scan, principal) = lopsided_scan();
        let frame = |spec: &InputSpec, hint| {
            prepare(&scan, spec, hint, Sampling::Fps, 0)
                .unwrap()
                .transform
                .axes
        };
        let up = [0.3, -0.2, 0.9];
        let n = (0.09f64 + 0.04 + 0.81).sqrt();
        let identity = Transform::fit(&scan).unwrap().axes;
        assert_eq!(frame(&principal, PoseHint::Canonical), identity);
        assert_eq!(
            frame(&spec(InputMode::Resample), PoseHint::Up(up)),
            identity
        );
        let upright = frame(&principal, PoseHint::Up(up));
        for k in 0..3 {
            assert!((upright[2][k] - up[k] / n).abs() < 1e-9, "{upright:?}");
        }
        assert_ne!(frame(&principal, PoseHint::None), upright);
        assert!(matches!(
            prepare(&scan, &principal, PoseHint::Up([0.0; 3]), Sampling::Fps, 0),
            Err(CompletionError::InvalidArgument(_))
        ));
    }

    #[test]
    fn small_scans_are_padded_by_the_models_input_mode() {
        let scan = sphere(100, 1.0, [0.0; 3]);
        let zf = prepared(&scan, InputMode::ZeroFill, Sampling::Fps, 0);
        assert_eq!(zf.sampling.method, SamplingMethod::ZeroFill);
        assert_eq!(zf.input.scales[0].len(), 256);
        assert_eq!(zf.observed.len(), 100);
        assert_eq!(zf.input.scales[0][255], [0.0; 3]);
        let rs = prepared(&scan, InputMode::Resample, Sampling::Fps, 0);
        assert_eq!(rs.sampling.method, SamplingMethod::Repeat);
        assert_eq!(rs.input.scales[0].len(), 256);
    }

    #[test]
    fn every_coarser_scale_is_the_fps_of_the_finest() {
        // A jittered sphere: no two distances tie exactly.
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut jitter = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        let cloud = |n: usize, jitter: &mut dyn FnMut() -> f32| -> Vec<Point> {
            sphere(n, 30.0, [5.0, 0.0, 0.0])
                .into_iter()
                .map(|q| q.map(|c| c + jitter()))
                .collect()
        };
        for (n, mode, sampling, method) in [
            (900, InputMode::Resample, Sampling::Fps, SamplingMethod::Fps),
            (
                900,
                InputMode::Resample,
                Sampling::Random,
                SamplingMethod::Random,
            ),
            (
                256,
                InputMode::Resample,
                Sampling::Fps,
                SamplingMethod::None,
            ),
            (
                100,
                InputMode::Resample,
                Sampling::Fps,
                SamplingMethod::Repeat,
            ),
            (
                100,
                InputMode::ZeroFill,
                Sampling::Fps,
                SamplingMethod::ZeroFill,
            ),
        ] {
            let scan = cloud(n, &mut jitter);
            let p = prepared(&scan, mode, sampling, 1);
            assert_eq!(p.sampling.method, method);
            let finest = &p.input.scales[0];
            for (scale, size) in p.input.scales[1..].iter().zip([128, 64]) {
                let fps: Vec<Point> = farthest_point_sample(finest, size, 0)
                    .unwrap()
                    .iter()
                    .map(|&i| finest[i])
                    .collect();
                assert_eq!(scale, &fps, "{method:?}, scale {size}");
            }
        }
    }

    #[test]
    fn validation_rejects_what_the_error_table_lists() {
        assert!(matches!(
            validate(&sphere(63, 1.0, [0.0; 3]), "scan", 1000),
            Err(CompletionError::InvalidArgument(_))
        ));
        assert!(matches!(
            validate(&sphere(2000, 1.0, [0.0; 3]), "scan", 1000),
            Err(CompletionError::TooLarge(_))
        ));
        let mut bad = sphere(100, 1.0, [0.0; 3]);
        bad[7][1] = f32::NAN;
        assert!(matches!(
            validate(&bad, "scan", 1000),
            Err(CompletionError::InvalidArgument(_))
        ));
        assert!(validate(&sphere(64, 1.0, [0.0; 3]), "scan", 1000).is_ok());
    }

    /// Uniform random points, 1000 per unit area, on the rectangle `lo`–`hi` of the plane
    /// `axis = at` (`lo`, `hi` in the next two axes, cyclically).
    fn face(lo: [f32; 2], hi: [f32; 2], axis: usize, at: f32, r: &mut ChaCha8Rng) -> Vec<Point> {
        use rand::Rng;
        let n = (1000.0 * (hi[0] - lo[0]) * (hi[1] - lo[1])).round() as usize;
        (0..n)
            .map(|_| {
                let mut p = [at; 3];
                p[(axis + 1) % 3] = r.random_range(lo[0]..hi[0]);
                p[(axis + 2) % 3] = r.random_range(lo[1]..hi[1]);
                p
            })
            .collect()
    }

    /// A 3 × 3 table at z = 0 and, standing on it, a unit box without its bottom face, scaled
    /// by 100 and moved (the table ends up at z = 7).
    fn box_on_table(seed: u64) -> (Vec<Point>, Vec<Point>) {
        let r = &mut ChaCha8Rng::seed_from_u64(seed);
        let table = face([-1.5, -1.5], [1.5, 1.5], 2, 0.0, r);
        let mut part = Vec::new();
        for at in [-0.5, 0.5] {
            part.extend(face([-0.5, 0.0], [0.5, 1.0], 0, at, r)); // x = at: y, z
            part.extend(face([0.0, -0.5], [1.0, 0.5], 1, at, r)); // y = at: z, x
        }
        part.extend(face([-0.5, -0.5], [0.5, 0.5], 2, 1.0, r));
        let moved = |v: Vec<Point>| -> Vec<Point> {
            v.into_iter()
                .map(|p| {
                    [
                        100.0 * p[0] + 500.0,
                        100.0 * p[1] - 20.0,
                        100.0 * p[2] + 7.0,
                    ]
                })
                .collect()
        };
        (moved(table), moved(part))
    }

    #[test]
    fn the_support_plane_under_a_box_is_removed_and_the_box_kept() {
        let (table, part) = box_on_table(11);
        assert!(part.iter().all(|p| (7.0..=107.0).contains(&p[2])));
        let scan = [table.clone(), part.clone()].concat();
        let (kept, removed) = without_support_plane(&scan, 0).unwrap();
        assert_eq!(kept.len() + removed, scan.len());
        // In the scan's order: a subsequence of it.
        let mut rest = scan.iter();
        assert!(kept.iter().all(|k| rest.any(|p| p == k)));
        let table_left = kept.iter().filter(|p| p[2] == 7.0).count();
        let part_kept = kept.iter().filter(|p| p[2] != 7.0).count();
        assert_eq!(table_left, 0, "{removed} removed");
        assert!(
            part_kept as f64 >= 0.95 * part.len() as f64,
            "{part_kept} of {}",
            part.len()
        );
        assert!(
            (table.len()..=table.len() + part.len() / 20).contains(&removed),
            "{removed}"
        );
        // The same seed, the same answer.
        assert_eq!(without_support_plane(&scan, 0).unwrap(), (kept, removed));
    }

    #[test]
    fn a_sphere_has_no_support_plane_and_a_bare_table_is_refused() {
        let scan = sphere(3000, 40.0, [500.0, 0.0, 0.0]);
        assert_eq!(without_support_plane(&scan, 3).unwrap(), (scan.clone(), 0));
        // A table alone is all plane: nothing would be left to complete.
        let (table, _) = box_on_table(12);
        let err = without_support_plane(&table, 0).unwrap_err();
        assert!(
            matches!(&err, CompletionError::InvalidArgument(m) if m.contains("support plane")),
            "{err:?}"
        );
        let mut bad = scan;
        bad[5][0] = f32::INFINITY;
        assert!(matches!(
            without_support_plane(&bad, 0),
            Err(CompletionError::InvalidArgument(_))
        ));
        assert!(matches!(
            without_support_plane(&[], 0),
            Err(CompletionError::InvalidArgument(_))
        ));
    }

    #[test]
    fn a_request_loses_its_support_plane_only_when_it_asks() {
        use crate::completion::{CompletionRequest, Limits, RequestOptions, prepare_request};
        let (table, part) = box_on_table(13);
        let scan = [table, part].concat();
        let reference = sphere(500, 50.0, [500.0, -20.0, 60.0]);
        let ask = |remove_plane| CompletionRequest {
            points: scan.clone(),
            reference: Some(reference.clone()),
            options: RequestOptions {
                remove_plane,
                seed: Some(4),
                ..RequestOptions::default()
            },
        };
        let spec = spec(InputMode::Resample);
        for remove_plane in [None, Some(false)] {
            let (request, prepared) =
                prepare_request(ask(remove_plane), &spec, Limits::default()).unwrap();
            assert_eq!(request.points, scan);
            assert_eq!(prepared.sampling.support_plane_points, None);
            assert_eq!(prepared.sampling.input_points, scan.len());
        }
        let (request, prepared) =
            prepare_request(ask(Some(true)), &spec, Limits::default()).unwrap();
        let (kept, removed) = without_support_plane(&scan, 4).unwrap();
        assert!(removed > 0);
        assert_eq!(request.points, kept);
        assert_eq!(request.reference.as_deref(), Some(&reference[..]));
        assert_eq!(prepared.sampling.support_plane_points, Some(removed));
        assert_eq!(prepared.sampling.input_points, scan.len());
        // A scan whose plane leaves too few points is refused, naming why.
        let few = [box_on_table(14).0, part_of(&scan, 30)].concat();
        let err = prepare_request(
            CompletionRequest {
                points: few,
                options: RequestOptions {
                    remove_plane: Some(true),
                    ..RequestOptions::default()
                },
                ..CompletionRequest::default()
            },
            &spec,
            Limits::default(),
        )
        .unwrap_err();
        assert!(
            matches!(&err, CompletionError::InvalidArgument(m) if m.contains("without its support plane")),
            "{err:?}"
        );
    }

    /// The first `n` points of `scan` above its table.
    fn part_of(scan: &[Point], n: usize) -> Vec<Point> {
        scan.iter()
            .copied()
            .filter(|p| p[2] > 20.0)
            .take(n)
            .collect()
    }

    #[test]
    fn finish_returns_the_prediction_in_caller_units_with_a_source_mask() {
        let scan = sphere(300, 40.0, [500.0, 0.0, 0.0]);
        let p = prepared(&scan, InputMode::Resample, Sampling::Fps, 0);
        let fine: Vec<Point> = p.input.scales[1]
            .iter()
            .map(|q| [q[0], q[1], -q[2]])
            .collect();
        let prediction = ItemPrediction {
            coarse: fine[..32].to_vec(),
            fine,
            plausibility: Some(0.7),
            hole_probability: None,
            ..Default::default()
        };
        let done = complete(&scan, &p, &prediction, Some(&scan), Filters::default());
        assert_eq!(done.points.len(), 300 + 128);
        assert_eq!(done.source.iter().filter(|&&s| s == 1).count(), 128);
        assert_eq!(&done.points[..300], &scan[..]);
        // The mirrored sphere is the sphere again: back in caller units it lies on radius 40.
        for q in &done.predicted {
            let r = ((q[0] - 500.0).powi(2) + q[1].powi(2) + q[2].powi(2)).sqrt();
            assert!((r - 40.0).abs() < 0.05, "{r}");
        }
        let reference = done.quality.reference.unwrap();
        assert!(reference.gt_to_pre < 1e-3, "{reference:?}");
        assert_eq!(done.quality.basis, QualityBasis::Reference);
        assert_eq!(done.quality.plausibility, Some(0.7));
        assert!(done.quality.expected_gt_to_pre.is_none());
    }

    #[test]
    fn the_stray_filter_drops_points_far_from_the_rest_of_the_prediction() {
        // 64 predicted points on a sphere inside the scan, 2 far outside it; with the surface
        // filter on, 64 more on the scan's surface go first.
        let (scan, p, on, inside) = sphere_scan();
        let far = vec![[3.0, 0.0, 0.0], [0.0, -3.0, 0.0]];
        let prediction = ItemPrediction {
            coarse: inside[..16].to_vec(),
            fine: [on, inside, far].concat(),
            ..Default::default()
        };
        let filters = |stray_factor| Filters {
            surface_k: 1.0,
            stray_factor,
            ..Filters::default()
        };
        let off = complete(&scan, &p, &prediction, None, filters(0.0));
        assert_eq!(off.quality.strays, None);
        assert_eq!(off.quality.surface.kept, 66);
        let on = complete(&scan, &p, &prediction, None, filters(2.0));
        assert_eq!(
            on.quality.strays,
            Some(StrayFilter {
                factor: 2.0,
                dropped: 2
            })
        );
        assert_eq!(on.quality.surface.kept, 64);
        assert_eq!(on.quality.surface.dropped, 64);
        assert_eq!(on.predicted.len(), 64);
        // The signals read the whole prediction, whatever the filters keep.
        assert_eq!(on.quality.signals, off.quality.signals);
    }

    #[test]
    fn the_surface_filter_drops_predicted_points_on_the_scan() {
        // 64 predicted points on the scan's own surface, 64 on a sphere half its radius.
        let (scan, p, on, inside) = sphere_scan();
        let prediction = ItemPrediction {
            coarse: inside[..16].to_vec(),
            fine: [on, inside].concat(),
            plausibility: None,
            hole_probability: None,
            ..Default::default()
        };
        let all = complete(&scan, &p, &prediction, Some(&scan), Filters::default());
        let surface = |surface_k| Filters {
            surface_k,
            ..Filters::default()
        };
        let kept = complete(&scan, &p, &prediction, Some(&scan), surface(1.0));
        assert_eq!(
            all.quality.surface,
            SurfaceFilter {
                k: 0.0,
                kept: 128,
                dropped: 0
            }
        );
        assert_eq!(
            kept.quality.surface,
            SurfaceFilter {
                k: 1.0,
                kept: 64,
                dropped: 64
            }
        );
        assert_eq!(kept.predicted.len(), 64);
        assert_eq!(kept.points.len(), 300 + 64);
        assert_eq!(kept.source.iter().filter(|&&s| s == 1).count(), 64);
        for q in &kept.predicted {
            let r = ((q[0] - 500.0).powi(2) + q[1].powi(2) + q[2].powi(2)).sqrt();
            assert!((r - 20.0).abs() < 0.05, "{r}");
        }
        // The signals read the whole prediction either way; the reference scores the answer.
        assert_eq!(all.quality.signals, kept.quality.signals);
        let (a, k) = (
            all.quality.reference.unwrap(),
            kept.quality.reference.unwrap(),
        );
        assert!(k.pre_to_gt > a.pre_to_gt, "{a:?} {k:?}");
    }

    #[test]
    fn the_hole_gate_drops_the_whole_prediction_below_its_threshold() {
        let (scan, p, _, fine) = sphere_scan();
        let with = |hole_probability| ItemPrediction {
            coarse: fine[..16].to_vec(),
            fine: fine.clone(),
            plausibility: None,
            hole_probability,
            ..Default::default()
        };
        let at = |hole_threshold| Filters {
            hole_threshold,
            ..Filters::default()
        };
        let gated = complete(&scan, &p, &with(Some(0.2)), None, at(0.5));
        assert!(gated.predicted.is_empty());
        assert_eq!(gated.points, scan);
        assert_eq!(
            gated.quality.hole,
            HoleGate {
                probability: Some(0.2),
                threshold: 0.5,
                dropped: 64
            }
        );
        assert_eq!(gated.quality.surface.kept, 0);
        let kept = complete(&scan, &p, &with(Some(0.5)), None, at(0.5));
        assert_eq!((kept.predicted.len(), kept.quality.hole.dropped), (64, 0));
        // Without a gate the threshold has nothing to compare.
        let ungated = complete(&scan, &p, &with(None), None, at(0.9));
        assert_eq!(ungated.predicted.len(), 64);
        assert_eq!(ungated.quality.hole.probability, None);
        // The signals read the whole prediction, gated or not (the calibration's input).
        assert_eq!(gated.quality.signals, kept.quality.signals);
    }

    #[test]
    fn the_gate_terms_lower_the_gate_for_a_prediction_over_the_observed_surface() {
        let (scan, p, on, inside) = sphere_scan();
        // On the surface, but only on one cap of it: it covers little of the scan.
        let cap: Vec<Point> = on.iter().copied().filter(|q| q[0] > 0.8).collect();
        let terms = GateTerms {
            surface: Some(GateTerm {
                k: 2.0,
                weight: -8.0,
            }),
            coverage: Some(GateTerm {
                k: 2.0,
                weight: -2.0,
            }),
        };
        let geometry = |v: &[Point]| AnswerGeometry::new(&p.observed, v).unwrap();
        let shares = |v: &[Point]| terms.shares(&geometry(v));
        assert_eq!(shares(&on).surface, 1.0);
        assert!(shares(&on).coverage > 0.9, "{:?}", shares(&on));
        assert_eq!(shares(&inside), GateShares::default());
        assert_eq!(shares(&cap).surface, 1.0);
        assert!(shares(&cap).coverage < 0.3, "{:?}", shares(&cap));
        let logistic = |z: f32| 1.0 / (1.0 + (-z).exp());
        let latent = (0.6f32 / 0.4).ln();
        let both = GateShares {
            surface: 1.0,
            coverage: 0.5,
        };
        assert!((terms.apply(0.6, both) - logistic(latent - 8.0 - 1.0)).abs() < 1e-6);
        assert!((terms.apply(0.6, GateShares::default()) - 0.6).abs() < 1e-6);
        assert!(
            terms.apply(1.0, GateShares::default()).is_finite() && terms.apply(0.0, both) >= 0.0
        );
        let filters = Filters {
            hole_threshold: 0.5,
            hole_terms: terms,
            ..Filters::default()
        };
        let with = |fine: &[Point]| ItemPrediction {
            coarse: fine[..4].to_vec(),
            fine: fine.to_vec(),
            plausibility: None,
            hole_probability: Some(0.6),
            ..Default::default()
        };
        let on_surface = complete(&scan, &p, &with(&on), None, filters);
        assert!(on_surface.predicted.is_empty());
        let expected = terms.apply(0.6, shares(&on));
        assert!((on_surface.quality.hole.probability.unwrap() - expected).abs() < 1e-6);
        let in_hole = complete(&scan, &p, &with(&inside), None, filters);
        assert_eq!(in_hole.predicted.len(), inside.len());
        assert!((in_hole.quality.hole.probability.unwrap() - 0.6).abs() < 1e-6);
        // The coverage term alone tells the cap (a prediction in a hole's rim) from the
        // whole surface.
        let coverage_only = GateTerms {
            surface: None,
            ..terms
        };
        let p_of = |v: &[Point]| hole_probability(Some(0.6), &coverage_only, &geometry(v)).unwrap();
        assert!(p_of(&cap) > p_of(&on), "{} {}", p_of(&cap), p_of(&on));
        // Without a latent gate the terms have nothing to move; without terms the latent stands.
        assert_eq!(hole_probability(None, &terms, &geometry(&on)), None);
        assert_eq!(
            hole_probability(Some(0.6), &GateTerms::default(), &geometry(&on)),
            Some(0.6)
        );
    }

    /// One answer indexes each of its clouds once: the model input, the prediction and the
    /// coverage estimate's even subsample, whatever the gate's terms and the filter read.
    #[test]
    fn an_answer_builds_each_index_once() {
        use aranet_geometry::cloud::knn::index_builds_on_this_thread;
        let (scan, p, _, fine) = sphere_scan();
        let prediction = ItemPrediction {
            coarse: fine[..16].to_vec(),
            fine,
            plausibility: None,
            hole_probability: Some(0.7),
            ..Default::default()
        };
        let term = |k| Some(GateTerm { k, weight: -1.0 });
        let filters = Filters {
            surface_k: 2.0,
            stray_factor: 0.0,
            hole_threshold: 0.1,
            hole_terms: GateTerms {
                surface: term(3.0),
                coverage: term(4.0),
            },
        };
        let before = index_builds_on_this_thread();
        let done = complete(&scan, &p, &prediction, None, filters);
        assert_eq!(index_builds_on_this_thread() - before, 3);
        assert!(!done.predicted.is_empty());
    }

    /// [`finish`] on the answer's own geometry, without a calibration.
    fn complete(
        scan: &[Point],
        p: &Prepared,
        prediction: &ItemPrediction,
        reference: Option<&[Point]>,
        filters: Filters,
    ) -> Completed {
        let answer = answer_geometry(p, prediction).unwrap();
        finish(scan, p, prediction, &answer, reference, None, filters).unwrap()
    }
}
