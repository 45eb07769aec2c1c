//! Evaluation on generated test parts (`aranet eval --dataset stream`): PF-Net's protocol at
//! 25 % and 50 %, the training mix of corruptions, and the resilience table stratified over
//! every family — as many parts as asked, since generated parts are cheap.
//!
//! PF-Net's protocol as the service meets it: the complete part's quarter (or half) nearest
//! to one of PF-Net's five viewpoints (cycled over the parts) is cut in the part's unit
//! sphere; the rest goes through the service's pipeline as a scan in the caller's
//! millimetres, moved off the origin, so the model must find the hole from the scan alone;
//! the prediction is scored against the cut points in both frames ([`super::score`]).

use std::path::Path;

use super::score::{Accumulator, Frames};
use super::{
    Report, ScanCompletion, Table, load_model, resilience, resilience_report, side_by_side,
};
use crate::TrainError;
use crate::data::MIN_MISSING;
use aranet_core::OutputKind;
use aranet_geometry::cloud::normalize::Transform;
use aranet_geometry::cloud::{Point, PointCloud};
use aranet_geometry::synth::SynthError;
use aranet_geometry::synth::stream::{SampleStream, StreamSample, StreamSplit};

/// Where the scans of the generated tables lie in the caller's frame, mm: away from the
/// origin, as a scanner's coordinates are.
pub const CALLER_OFFSET_MM: Point = [1500.0, -800.0, 300.0];

/// Shares of the part PF-Net's protocol cuts, one table each.
pub const PFNET_RATIOS: [f64; 2] = [0.25, 0.5];

/// How many generated test parts to score.
#[derive(Debug, Clone)]
pub struct StreamEvalOptions {
    /// The parts' generator (its seed, families, size and mix).
    pub stream: SampleStream,
    /// Test parts per family in each table.
    pub parts_per_family: usize,
    /// Test parts of the resilience table, families cycled (0 skips it).
    pub resilience_parts: usize,
    /// Seed of the resilience corruptions.
    pub seed: u64,
}

/// One generated sample, moved to the caller's frame.
fn shifted(sample: StreamSample) -> StreamSample {
    let shift = |c: PointCloud| {
        PointCloud::from_points(
            c.points
                .iter()
                .map(|p| std::array::from_fn(|k| p[k] + CALLER_OFFSET_MM[k]))
                .collect(),
        )
    };
    StreamSample {
        complete: shift(sample.complete),
        partial: shift(sample.partial),
        missing: shift(sample.missing),
        ..sample
    }
}

/// Evaluates the model in `model_dir` on the stream's test parts, writing per-family figures
/// of the 25 % table (two views of scan, prediction, truth) into `figures` when given.
pub fn evaluate_stream(
    model_dir: &Path,
    options: &StreamEvalOptions,
    figures: Option<&Path>,
) -> Result<Report, TrainError> {
    let (model, name, arch) = load_model(model_dir)?;
    let stream = &options.stream;
    stream.validate()?;
    let n = (options.parts_per_family * stream.families.len()) as u64;
    let mut times = Vec::new();
    let mut tables = Vec::new();
    type Draw<'a> = Box<dyn Fn(u64) -> Result<StreamSample, SynthError> + 'a>;
    let mut kinds: Vec<(String, String, Draw)> = PFNET_RATIOS
        .iter()
        .map(|&r| {
            let draw: Draw = Box::new(move |i| stream.pfnet_crop(StreamSplit::Test, i, r));
            (
                format!("pfnet_{:.0}", r * 100.0),
                format!(
                    "PF-Net's protocol: {:.0} % nearest to a viewpoint cut from the part's unit sphere, the scan sent in mm off the origin",
                    r * 100.0
                ),
                draw,
            )
        })
        .collect();
    kinds.push((
        "mixed".into(),
        "the training mix of corruptions (holes, occlusions, input noise) on the same test parts"
            .into(),
        Box::new(|i| stream.sample(StreamSplit::Test, 0, i)),
    ));
    for (t, (table, caption, draw)) in kinds.iter().enumerate() {
        let mut acc = Accumulator::default();
        let mut skipped = 0;
        for i in 0..n {
            let s = shifted(draw(i)?);
            let family = s.family.to_string();
            if model.output == OutputKind::MissingRegion && s.missing.len() < MIN_MISSING {
                skipped += 1;
                continue;
            }
            let c = model.complete(&s.partial.points)?;
            times.push(c.ms);
            let frames = Frames {
                scan: c.transform,
                part: Transform::fit(&s.complete.points)?,
            };
            let target = match model.output {
                OutputKind::MissingRegion => &s.missing.points,
                OutputKind::Complete => &s.complete.points,
            };
            acc.add(&family, &frames.score(&c.predicted, target)?);
            if let Some(dir) = figures
                && t == 0
                && i < stream.families.len() as u64
            {
                side_by_side(&c, &s.complete.points, &dir.join(format!("{family}.png")))?;
            }
        }
        tables.push(Table {
            name: table.clone(),
            caption: caption.clone(),
            rows: acc.rows(),
            skipped,
        });
    }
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
        |c| -> Result<ScanCompletion, _> { model.complete(&c.partial.points) },
    )?;
    let (resilience, latency, criteria) = resilience_report(cells, times, figures)?;
    Ok(Report {
        model: name,
        arch,
        dataset: format!(
            "generated test parts ({}, {} per family)",
            stream.fingerprint(),
            options.parts_per_family
        ),
        tables,
        resilience,
        latency,
        criteria,
    })
}
