//! Evaluation on generated test parts (`aranet eval --dataset stream`): PF-Net's protocol at
//! 25 % and 50 % — and the same crops under other scan protocols (the part turned before the
//! cut, a cut toward a random direction, noise on the scan) — the training mix of corruptions,
//! and the resilience table stratified over every family — as many parts as asked, since
//! generated parts are cheap.
//!
//! PF-Net's protocol as the service meets it: the complete part's quarter (or half) nearest
//! to one of PF-Net's five viewpoints (cycled over the parts) is cut in the part's unit
//! sphere; the rest goes through the service's pipeline as a scan in the caller's
//! millimetres, moved off the origin, so the model must find the hole from the scan alone;
//! the prediction is scored against the cut points in both frames, in mm against a dense
//! sample of the missing surface, beside the copy-observed baseline ([`super::score`]).

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::cases::{
    DENSE_FACTOR, HintKind, PFNET_RATIOS, Part, TableKind, TestCase, Truth, ViewKind, run_tables,
    shift, table_kinds,
};
use super::score::standard_error;
use super::{Model, Report, ScanCompletion, load_model, resilience, resilience_report};
use crate::TrainError;
use aranet_core::PoseHint;
use aranet_geometry::cloud::normalize::Transform;
use aranet_geometry::cloud::{Point, PointCloud};
use aranet_geometry::metrics::NearestDistances;
use aranet_geometry::synth::protocol::ScanProtocol;
use aranet_geometry::synth::stream::{SampleStream, StreamSample, StreamSplit};

/// Factors the surface-filter sweep tries (0: the filter off).
pub const SURFACE_KS: [f32; 7] = [0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0];

/// A kept predicted point of a complete scan counts as a blob farther than this from the
/// part (its unit sphere).
pub const BLOB_DISTANCE: f64 = 0.03;

/// How many generated test parts to score.
#[derive(Debug, Clone)]
pub struct StreamEvalOptions {
    /// The parts' generator (its seed, families, size and mix).
    pub stream: SampleStream,
    /// Which split's parts: `Test` to report, `Val` to choose (the surface factor).
    pub split: StreamSplit,
    /// Test parts per family in each table.
    pub parts_per_family: usize,
    /// Test parts of the resilience table, families cycled (0 skips it).
    pub resilience_parts: usize,
    /// Seed of the resilience corruptions.
    pub seed: u64,
    /// The scan protocols of the crop tables (PF-Net's protocol for today's tables).
    pub protocols: Vec<ScanProtocol>,
    /// What each crop and single-view table tells the model of the scan's pose, one set of
    /// tables per hint.
    pub hints: Vec<HintKind>,
    /// The single-view tables.
    pub views: Vec<ViewKind>,
    /// Dense surface samples of each single view.
    pub view_samples: usize,
}

/// One generated sample, moved to the caller's frame.
fn shifted(sample: StreamSample) -> StreamSample {
    let cloud = |c: &PointCloud| PointCloud::from_points(shift(&c.points));
    StreamSample {
        complete: cloud(&sample.complete),
        partial: cloud(&sample.partial),
        missing: cloud(&sample.missing),
        ..sample
    }
}

/// Evaluates the model in `model_dir` on the stream's test parts, writing per-family figures
/// of each protocol's 25 % table and of each single view (two views of scan, prediction,
/// truth) into `figures` when given.
pub fn evaluate_stream(
    model_dir: &Path,
    options: &StreamEvalOptions,
    figures: Option<&Path>,
) -> Result<Report, TrainError> {
    let (model, name, arch) = load_model(model_dir)?;
    let stream = &options.stream;
    let split = options.split;
    stream.validate()?;
    let n = (options.parts_per_family * stream.families.len()) as u64;
    let mut times = Vec::new();
    let mut kinds = table_kinds(
        &options.protocols,
        &options.hints,
        &options.views,
        options.view_samples,
        figures,
    );
    kinds.push(TableKind {
        name: "mixed".into(),
        caption:
            "the training mix of corruptions (holes, occlusions, input noise) on the same test parts"
                .into(),
        make: Box::new(|i, _| {
            let s = stream.sample(split, 0, i)?;
            let mut rng = ChaCha8Rng::seed_from_u64(MIXED_DENSE_SEED.wrapping_add(i));
            let dense = s
                .mesh
                .sample_surface(DENSE_FACTOR * s.complete.len(), &mut rng);
            Ok(TestCase {
                label: s.family.to_string(),
                partial: shift(&s.partial.points),
                complete: shift(&s.complete.points),
                missing: shift(&s.missing.points),
                truth: Truth::Dense(shift(&dense.points)),
                remove_plane: false,
                up: [0.0, 0.0, 1.0],
            })
        }),
        figures: None,
        hint: HintKind::None,
    });
    let part = |i| -> Result<Part, TrainError> {
        let p = stream.part(split, i)?;
        Ok(Part {
            label: p.params.family().to_string(),
            mesh: p.mesh,
            cloud: p.cloud,
        })
    };
    // PF-Net's 25 % crops' completions, kept for the surface sweep.
    let mut quarter_crops: Vec<Option<ScanCompletion>> = (0..n).map(|_| None).collect();
    let tables = run_tables(&model, &kinds, n, &part, &mut times, |table, i, c| {
        if table == "pfnet_25" {
            quarter_crops[i as usize] = Some(c);
        }
    })?;
    // Resilience on the first parts (index i is of family i mod families: stratified).
    let parts = (0..options.resilience_parts as u64)
        .map(|i| {
            Ok(shifted(stream.sample(StreamSplit::Test, 0, i)?)
                .complete
                .points)
        })
        .collect::<Result<Vec<_>, TrainError>>()?;
    let cells = resilience(
        &parts,
        options.seed,
        &mut times,
        |c| -> Result<ScanCompletion, _> { model.complete(&c.partial.points, PoseHint::None) },
    )?;
    let surface = surface_sweep(&model, stream, split, &quarter_crops)?;
    let (resilience, latency, criteria) = resilience_report(cells, times, figures)?;
    Ok(Report {
        model: name,
        arch,
        dataset: format!(
            "generated {:?} parts ({}, {} per family)",
            split,
            stream.fingerprint(),
            options.parts_per_family
        ),
        tables,
        resilience,
        latency,
        criteria,
        surface,
    })
}

/// Seed of the mixed table's dense surface samples (per part: its index added).
const MIXED_DENSE_SEED: u64 = 0x31ced;

/// The surface filter at one factor, on complete scans and on PF-Net's 25 % crops.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SurfaceRow {
    /// The factor (× the scan's median neighbour spacing).
    pub k: f32,
    /// Complete scans: share whose prediction the hole gate dropped (at the model's threshold).
    pub complete_gated: f64,
    /// Complete scans: mean share of the predicted points kept.
    pub complete_kept: f64,
    /// Complete scans: share of all kept points farther than [`BLOB_DISTANCE`] from the part
    /// (0 when none is kept).
    pub complete_blob: f64,
    /// Complete scans: share of all predicted points that are kept and farther than
    /// [`BLOB_DISTANCE`] from the part (what the filter lets through of a blob).
    pub complete_far: f64,
    /// 25 % crops: share whose prediction the hole gate dropped.
    pub crop_gated: f64,
    /// 25 % crops: mean share of the predicted points kept.
    pub crop_kept: f64,
    /// 25 % crops: mean Gt→Pre ×1000 of the kept points against the cut (part's frame; a
    /// scan whose every point was dropped scores the cut against the scan itself).
    pub crop_gt_to_pre_x1000: f64,
    /// 25 % crops: mean Pre→Gt ×1000 of the kept points (over scans that kept any).
    pub crop_pre_to_gt_x1000: f64,
    /// 25 % crops: mean Gt→Pre ×1000 of the answer as served (the scan and the kept points)
    /// against the cut: what dropping points that duplicate the scan costs a caller.
    pub crop_answer_gt_to_pre_x1000: f64,
    /// Standard error ×1000 of the answer's Gt→Pre rise over the filter off (paired per scan;
    /// 0 in the row of k = 0).
    pub crop_answer_rise_se_x1000: f64,
}

/// Completes the first `crops.len()` parts of `split` whole (nothing missing) and takes their
/// PF-Net 25 % crops' completions from the `pfnet_25` table (`crops`, completing those the
/// table skipped), and applies the surface filter at every factor of [`SURFACE_KS`] to the same
/// predictions.
fn surface_sweep(
    model: &Model,
    stream: &SampleStream,
    split: StreamSplit,
    crops: &[Option<ScanCompletion>],
) -> Result<Vec<SurfaceRow>, TrainError> {
    #[derive(Default, Clone)]
    struct Sums {
        complete_gated: usize,
        crop_gated: usize,
        complete_kept: f64,
        blob: usize,
        kept_points: usize,
        predicted_points: usize,
        crop_kept: f64,
        g2p: f64,
        p2g: f64,
        p2g_scans: usize,
        /// Per crop: the answer's Gt→Pre.
        answer: Vec<f64>,
    }
    let mut sums = vec![Sums::default(); SURFACE_KS.len()];
    for (i, table_crop) in (0..).zip(crops) {
        let s = shifted(stream.pfnet_crop(split, i, PFNET_RATIOS[0])?);
        let part = Transform::fit(&s.complete.points)?;
        let in_part = |c: &ScanCompletion, v: &[Point]| -> Vec<Point> {
            v.iter()
                .map(|&p| part.apply(c.transform.invert(p)))
                .collect()
        };
        let whole = model.complete(&s.complete.points, PoseHint::None)?;
        let completed;
        let crop = match table_crop {
            Some(c) => c,
            None => {
                completed = model.complete(&s.partial.points, PoseHint::None)?;
                &completed
            }
        };
        let truth: Vec<Point> = s.complete.points.iter().map(|&p| part.apply(p)).collect();
        let cut: Vec<Point> = s.missing.points.iter().map(|&p| part.apply(p)).collect();
        let seen: Vec<Point> = s.partial.points.iter().map(|&p| part.apply(p)).collect();
        for (k, sum) in SURFACE_KS.iter().zip(sums.iter_mut()) {
            let kept = |c: &ScanCompletion| in_part(c, &c.served_at(*k));
            sum.complete_gated += usize::from(whole.gated);
            sum.crop_gated += usize::from(crop.gated);
            let w = kept(&whole);
            sum.complete_kept += w.len() as f64 / whole.answer.predicted().len().max(1) as f64;
            sum.predicted_points += whole.answer.predicted().len();
            if !w.is_empty() {
                let d = NearestDistances::compute(&w, &truth)?;
                let far = BLOB_DISTANCE * BLOB_DISTANCE;
                sum.blob += d.pred_to_gt.iter().filter(|&&x| f64::from(x) > far).count();
                sum.kept_points += w.len();
            }
            let c = kept(crop);
            sum.crop_kept += c.len() as f64 / crop.answer.predicted().len().max(1) as f64;
            let answer: Vec<Point> = seen.iter().chain(&c).copied().collect();
            let answer_gt_to_pre = NearestDistances::compute(&answer, &cut)?.gt_to_pre();
            sum.answer.push(answer_gt_to_pre);
            if c.is_empty() {
                // Nothing kept: the answer is the scan alone.
                sum.g2p += answer_gt_to_pre;
            } else {
                let d = NearestDistances::compute(&c, &cut)?;
                sum.g2p += d.gt_to_pre();
                sum.p2g += d.pre_to_gt();
                sum.p2g_scans += 1;
            }
        }
    }
    let n = crops.len().max(1) as f64;
    let unfiltered = sums[0].answer.clone();
    Ok(SURFACE_KS
        .iter()
        .zip(sums)
        .map(|(&k, s)| SurfaceRow {
            crop_answer_gt_to_pre_x1000: 1e3 * s.answer.iter().sum::<f64>() / n,
            crop_answer_rise_se_x1000: {
                let rise: Vec<f64> = s
                    .answer
                    .iter()
                    .zip(&unfiltered)
                    .map(|(a, b)| a - b)
                    .collect();
                1e3 * standard_error(&rise)
            },
            k,
            complete_gated: s.complete_gated as f64 / n,
            crop_gated: s.crop_gated as f64 / n,
            complete_kept: s.complete_kept / n,
            complete_blob: s.blob as f64 / s.kept_points.max(1) as f64,
            complete_far: s.blob as f64 / s.predicted_points.max(1) as f64,
            crop_kept: s.crop_kept / n,
            crop_gt_to_pre_x1000: 1e3 * s.g2p / n,
            crop_pre_to_gt_x1000: 1e3 * s.p2g / s.p2g_scans.max(1) as f64,
        })
        .collect())
}

/// The surface sweep as Markdown.
pub(super) fn surface_markdown(rows: &[SurfaceRow]) -> String {
    let mut s = format!(
        "\n## Surface filter (`surface_k`)\n\nThe same predictions filtered at each factor, after the hole gate at the model's threshold (the share of scans it emptied is the same in every row). Complete scans (nothing missing): share gated, share of predicted points kept, share of the kept points farther than {BLOB_DISTANCE} from the part, and share of all predicted points that are kept and that far. PF-Net 25 % crops: share gated, share kept, the kept points against the cut (×1000, the part's unit sphere), and the cut against the answer as served (the scan and the kept points), with the standard error of its rise over k = 0 (paired per scan).\n\n| k | complete: gated | complete: kept | complete: kept > {BLOB_DISTANCE}, of kept | of all | crop: gated | crop: kept | crop: Gt→Pre | crop: Pre→Gt | crop: answer Gt→Pre (rise s.e.) |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n"
    );
    for r in rows {
        s += &format!(
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {:.3} ({:.3}) |\n",
            r.k,
            r.complete_gated,
            r.complete_kept,
            r.complete_blob,
            r.complete_far,
            r.crop_gated,
            r.crop_kept,
            r.crop_gt_to_pre_x1000,
            r.crop_pre_to_gt_x1000,
            r.crop_answer_gt_to_pre_x1000,
            r.crop_answer_rise_se_x1000
        );
    }
    s
}
