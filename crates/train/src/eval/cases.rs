//! The test scans of the crop and single-view tables, for any source of parts with a mesh
//! (generated parts, real third-party shapes): each part scanned under a [`ScanProtocol`] at
//! each of PF-Net's ratios, or seen from one camera ([`ViewKind`]), moved into the caller's
//! frame, completed as the service completes it and scored ([`super::score_completion`]).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{Model, ScanCompletion, Table, TableBuilder, TestScan, side_by_side};
use crate::{TrainError, io_err};
use aranet_core::pipeline::without_support_plane;
use aranet_core::{OutputKind, PoseHint};
use aranet_geometry::cloud::mesh::TriangleMesh;
use aranet_geometry::cloud::{Point, PointCloud};
use aranet_geometry::synth::protocol::{ScanProtocol, missing_surface, protocol_scan};
use aranet_geometry::synth::view::{SCANNER_NOISE, SupportPlane, ViewScanConfig, scan_view};

/// Where the test scans lie in the caller's frame, mm: away from the origin, as a scanner's
/// coordinates are.
pub const CALLER_OFFSET_MM: Point = [1500.0, -800.0, 300.0];

/// Shares of the part PF-Net's protocol cuts, one table each.
pub const PFNET_RATIOS: [f64; 2] = [0.25, 0.5];

/// Dense samples of a part's surface per point of its cloud: the truth the millimetre columns
/// of the crop tables measure against.
pub const DENSE_FACTOR: usize = 16;

/// Seed of the dense surface samples and of the protocols' draws (per part: its index added).
const CASE_SEED: u64 = 0xde05e;

/// A part to scan: the label its rows are reported under, its mesh and a cloud sampled on it,
/// in mm.
pub struct Part {
    /// Family or source.
    pub label: String,
    /// The surface.
    pub mesh: TriangleMesh,
    /// Points sampled on it (the complete part of the tables).
    pub cloud: PointCloud,
}

/// What a missing-region prediction is measured against in mm.
pub enum Truth {
    /// Samples of the part's surface, dense: the missing surface is their share nearest to the
    /// missing points.
    Dense(Vec<Point>),
    /// The missing surface itself (a single view's hidden samples).
    Missing,
}

/// What a table tells the model of each scan's pose (`aranet eval --hint`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HintKind {
    /// Nothing.
    None,
    /// The part's upward direction in the scan's coordinates (for a real shape: its source's
    /// z axis).
    Up,
    /// That the pose is the canonical one (true only of canonical-pose tables).
    Canonical,
}

impl HintKind {
    /// The hint sent with a scan whose part points `up`.
    pub fn hint(self, up: [f64; 3]) -> PoseHint {
        match self {
            HintKind::None => PoseHint::None,
            HintKind::Up => PoseHint::Up(up),
            HintKind::Canonical => PoseHint::Canonical,
        }
    }

    /// The table name's suffix (none without a hint).
    fn suffix(self) -> &'static str {
        match self {
            HintKind::None => "",
            HintKind::Up => "_hint_up",
            HintKind::Canonical => "_hint_canonical",
        }
    }

    /// The caption's addition (none without a hint).
    fn caption(self) -> &'static str {
        match self {
            HintKind::None => "",
            HintKind::Up => "; the part's upward direction sent as the `up` hint",
            HintKind::Canonical => "; `pose = canonical` sent as a hint",
        }
    }
}

/// One test scan of a table, in the caller's frame.
pub struct TestCase {
    /// Family or source.
    pub label: String,
    /// What is sent.
    pub partial: Vec<Point>,
    /// The complete part.
    pub complete: Vec<Point>,
    /// The truth of the missing region.
    pub missing: Vec<Point>,
    /// The millimetres' truth.
    pub truth: Truth,
    /// Remove the support plane before completion, as the service's `remove_plane` does.
    pub remove_plane: bool,
    /// The part's upward direction in the scan's coordinates.
    pub up: [f64; 3],
}

/// A single view of the part from a random camera outside it (PCN's partial views): what is
/// visible kept, the density falling with distance and incidence, noise, optionally the table
/// it lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewKind {
    /// The part alone.
    Bare,
    /// The part on a support plane, the plane in the scan.
    Plane,
    /// As `Plane`, the plane removed before completion (the service's `remove_plane`).
    PlaneRemoved,
}

impl ViewKind {
    /// The table's name.
    pub fn name(self) -> &'static str {
        match self {
            ViewKind::Bare => "single_view",
            ViewKind::Plane => "single_view_plane",
            ViewKind::PlaneRemoved => "single_view_plane_removed",
        }
    }

    fn caption(self, samples: usize) -> String {
        let what = match self {
            ViewKind::Bare => "the part alone",
            ViewKind::Plane => "the part on a support plane, sent with the plane",
            ViewKind::PlaneRemoved => {
                "the part on a support plane, the plane removed by RANSAC before completion"
            }
        };
        format!(
            "a single view from a random camera outside the part (depth-buffer visibility, density falling with distance and incidence, noise σ = {SCANNER_NOISE} scan radii, {samples} surface samples): {what}; scored against the hidden surface at full density"
        )
    }

    /// The scanner's settings for this kind, `samples` dense surface samples.
    pub fn config(self, samples: usize) -> ViewScanConfig {
        let plane = self != ViewKind::Bare;
        ViewScanConfig {
            // Above the table where there is one (at least 10° over the horizon).
            min_direction_z: if plane { 0.17 } else { -1.0 },
            support_plane: plane.then(SupportPlane::default),
            ..ViewScanConfig::scanner(samples)
        }
    }
}

/// One table: its name, caption, how case `i` is made from part `i`, and where its figures go.
pub struct TableKind<'a> {
    /// Table name.
    pub name: String,
    /// What the scans are.
    pub caption: String,
    /// Case `i` from part `i`.
    pub make: Box<dyn Fn(u64, Part) -> Result<TestCase, TrainError> + 'a>,
    /// The first case of each label is drawn here, when given.
    pub figures: Option<PathBuf>,
    /// What the model is told of each scan's pose.
    pub hint: HintKind,
}

/// The crop tables of `protocols` at each of [`PFNET_RATIOS`] (PF-Net's protocol keeps its
/// names `pfnet_25`, `pfnet_50`), then the single views of `views` (`view_samples` dense
/// samples each), each once per hint of `hints`; figures for each protocol's 25 % table and
/// each view.
pub fn table_kinds<'a>(
    protocols: &[ScanProtocol],
    hints: &[HintKind],
    views: &[ViewKind],
    view_samples: usize,
    figures: Option<&Path>,
) -> Vec<TableKind<'a>> {
    let mut kinds = Vec::new();
    for protocol in protocols {
        for &hint in hints {
            kinds.extend(crop_kinds(protocol, hint, figures));
        }
    }
    for &view in views {
        for &hint in hints {
            let name = format!("{}{}", view.name(), hint.suffix());
            kinds.push(TableKind {
                caption: format!("{}{}", view.caption(view_samples), hint.caption()),
                make: Box::new(move |i, part| view_case(i, part, view, view_samples)),
                figures: figures.map(|dir| dir.join(&name)),
                name,
                hint,
            });
        }
    }
    kinds
}

/// The crop tables of `protocol` told `hint`, one per ratio.
fn crop_kinds<'a>(
    protocol: &ScanProtocol,
    hint: HintKind,
    figures: Option<&Path>,
) -> Vec<TableKind<'a>> {
    let mut kinds = Vec::new();
    for (r, &ratio) in PFNET_RATIOS.iter().enumerate() {
        let percent = ratio * 100.0;
        let pfnet = *protocol == ScanProtocol::PFNET;
        let (name, caption) = if pfnet {
            (
                format!("pfnet_{percent:.0}"),
                format!(
                    "PF-Net's protocol: {percent:.0} % nearest to a viewpoint cut from the part's unit sphere, the scan sent in mm off the origin"
                ),
            )
        } else {
            (
                format!("{}_{percent:.0}", protocol.slug()),
                format!(
                    "{protocol}: {percent:.0} % of the part removed in its unit sphere, the scan sent in mm off the origin"
                ),
            )
        };
        let figures = figures.filter(|_| r == 0).map(|dir| match (pfnet, hint) {
            (true, HintKind::None) => dir.to_path_buf(),
            (true, _) => dir.join(format!("pfnet{}", hint.suffix())),
            (false, _) => dir.join(format!("{}{}", protocol.slug(), hint.suffix())),
        });
        let protocol = *protocol;
        kinds.push(TableKind {
            name: format!("{name}{}", hint.suffix()),
            caption: format!("{caption}{}", hint.caption()),
            make: Box::new(move |i, part| crop_case(i, part, ratio, &protocol)),
            figures,
            hint,
        });
    }
    kinds
}

/// Part `i` scanned under `protocol` at `ratio`, with its dense surface.
fn crop_case(
    i: u64,
    part: Part,
    ratio: f64,
    protocol: &ScanProtocol,
) -> Result<TestCase, TrainError> {
    let mut rng = ChaCha8Rng::seed_from_u64(CASE_SEED.wrapping_add(i));
    let scan = protocol_scan(&part.mesh, &part.cloud, i, ratio, protocol, &mut rng)?;
    let dense = scan
        .mesh
        .sample_surface(DENSE_FACTOR * scan.complete.len(), &mut rng);
    Ok(TestCase {
        label: part.label,
        partial: shift(&scan.partial.points),
        complete: shift(&scan.complete.points),
        missing: shift(&scan.missing.points),
        truth: Truth::Dense(shift(&dense.points)),
        remove_plane: false,
        up: scan.up,
    })
}

/// Part `i` seen from a random camera.
fn view_case(i: u64, part: Part, view: ViewKind, samples: usize) -> Result<TestCase, TrainError> {
    let mut rng = ChaCha8Rng::seed_from_u64(CASE_SEED.wrapping_add(i));
    let scan = scan_view(&part.mesh, &view.config(samples), &mut rng)?;
    Ok(TestCase {
        label: part.label,
        partial: shift(&scan.scan),
        complete: shift(&part.cloud.points),
        missing: shift(&scan.hidden),
        truth: Truth::Missing,
        remove_plane: view == ViewKind::PlaneRemoved,
        // The camera moves; the part stands as the generator built it.
        up: [0.0, 0.0, 1.0],
    })
}

/// Points moved to the caller's frame.
pub(super) fn shift(points: &[Point]) -> Vec<Point> {
    points
        .iter()
        .map(|p| std::array::from_fn(|k| p[k] + CALLER_OFFSET_MM[k]))
        .collect()
}

/// Runs every table of `kinds` over parts `0..n` (`part(i)`), timing each completion into
/// `times`; `keep(table, i, completion)` sees every completion.
pub(super) fn run_tables(
    model: &Model,
    kinds: &[TableKind],
    n: u64,
    part: &dyn Fn(u64) -> Result<Part, TrainError>,
    times: &mut Vec<f64>,
    mut keep: impl FnMut(&str, u64, ScanCompletion),
) -> Result<Vec<Table>, TrainError> {
    let mut tables = Vec::new();
    for kind in kinds {
        let mut table = TableBuilder::default();
        let mut pictured = BTreeSet::new();
        if let Some(dir) = &kind.figures {
            std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        }
        for i in 0..n {
            let case = (kind.make)(i, part(i)?)?;
            let scored = score_case(model, &case, kind.hint, i)?;
            let Some(c) = table.add(&case.label, scored, times) else {
                continue;
            };
            if let Some(dir) = &kind.figures
                && pictured.insert(case.label.clone())
            {
                let title = format!(
                    "{}, part {i}: table {}, {:.0} % of the surface missing",
                    case.label,
                    kind.name,
                    100.0 * missing_share(&case)
                );
                side_by_side(
                    &c,
                    &case.complete,
                    &title,
                    &dir.join(format!("{}.png", case.label.replace('/', "_"))),
                )?;
            }
            keep(&kind.name, i, c);
        }
        tables.push(table.finish(kind.name.clone(), kind.caption.clone(), model));
    }
    Ok(tables)
}

/// The share of the surface the case's truth says is missing (of the cloud, or of the dense
/// samples for a single view).
fn missing_share(case: &TestCase) -> f64 {
    match case.truth {
        Truth::Dense(_) => case.missing.len() as f64 / case.complete.len().max(1) as f64,
        Truth::Missing => {
            let seen = case.partial.len();
            case.missing.len() as f64 / (case.missing.len() + seen).max(1) as f64
        }
    }
}

/// The surface a prediction of `output` is measured against in mm: the missing surface for a
/// missing-region model, the whole dense surface for a complete model (none for a single view,
/// whose seen surface is not sampled apart from the scan).
fn truth_surface(case: &TestCase, output: OutputKind) -> Result<Option<Vec<Point>>, TrainError> {
    Ok(match (&case.truth, output) {
        (Truth::Dense(dense), OutputKind::MissingRegion) => {
            Some(missing_surface(dense, &case.complete, &case.missing)?)
        }
        (Truth::Dense(dense), OutputKind::Complete) => Some(dense.clone()),
        (Truth::Missing, OutputKind::MissingRegion) => Some(case.missing.clone()),
        (Truth::Missing, OutputKind::Complete) => None,
    })
}

/// Completes and scores one case; `None` where the model skips it.
fn score_case(
    model: &Model,
    case: &TestCase,
    hint: HintKind,
    index: u64,
) -> Result<Option<super::ScoredScan>, TrainError> {
    let sent = if case.remove_plane {
        without_support_plane(&case.partial, 0)?.0
    } else {
        case.partial.clone()
    };
    let surface = truth_surface(case, model.output)?;
    model.score(&TestScan {
        partial: &sent,
        complete: &case.complete,
        missing: &case.missing,
        surface: surface.as_deref(),
        hint: hint.hint(case.up),
        index,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::score_completion;
    use aranet_geometry::cloud::normalize::Transform;
    use aranet_geometry::synth::protocol::{Cut, Pose};
    use aranet_geometry::synth::stream::{SampleStream, StreamSplit};

    fn rms(v: &[f32]) -> f64 {
        (v.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt()
    }

    /// The true missing points as the prediction of `case`, scored.
    fn oracle(case: &TestCase, index: u64) -> super::super::ScoredScan {
        let transform = Transform::fit(&case.partial).unwrap();
        let c = ScanCompletion::oracle(transform, &case.partial, &case.missing, 0.0);
        let surface = truth_surface(case, OutputKind::MissingRegion).unwrap();
        let scan = TestScan {
            partial: &case.partial,
            complete: &case.complete,
            missing: &case.missing,
            surface: surface.as_deref(),
            hint: PoseHint::None,
            index,
        };
        score_completion(c, &scan, OutputKind::MissingRegion).unwrap()
    }

    /// Under every protocol and single view, the true missing points as the prediction score 0
    /// in both frames, the millimetres sit on the truth's floor, and the copy-observed baseline
    /// is far worse.
    #[test]
    fn an_oracle_scores_zero_under_every_protocol_and_view() {
        let stream = SampleStream::new(3, 512);
        let protocols = [
            ScanProtocol::PFNET,
            ScanProtocol {
                pose: Pose::Yaw,
                cut: Cut::Random,
                noise: 0.0,
            },
            ScanProtocol {
                pose: Pose::So3,
                cut: Cut::Random,
                noise: 0.005,
            },
        ];
        let hints = [HintKind::None, HintKind::Up];
        let kinds = table_kinds(
            &protocols,
            &hints,
            &[ViewKind::Bare, ViewKind::Plane],
            20_000,
            None,
        );
        assert_eq!(kinds.len(), 2 * (2 * protocols.len() + 2));
        let names: BTreeSet<&str> = kinds.iter().map(|k| k.name.as_str()).collect();
        assert_eq!(names.len(), kinds.len(), "{names:?}");
        assert!(names.contains("pfnet_25") && names.contains("so3_random_noise0.005_50_hint_up"));
        for kind in &kinds {
            for i in 0..stream.families.len() as u64 {
                let p = stream.part(StreamSplit::Test, i).unwrap();
                let part = Part {
                    label: p.params.family().to_string(),
                    mesh: p.mesh,
                    cloud: p.cloud,
                };
                let radius = Transform::fit(&part.cloud.points).unwrap().scale;
                let case = (kind.make)(i, part).unwrap();
                let scored = oracle(&case, i);
                let what = format!("{} part {i}", kind.name);
                for f in scored.model.frames {
                    assert!(f.gt_to_pre < 1e-9 && f.pre_to_gt < 1e-9, "{what}: {f:?}");
                }
                let mm = scored.model.mm.unwrap();
                let (pred, floor) = (rms(&mm.pred_to_surface), rms(&mm.floor));
                assert!(pred <= floor * 1.01 + 1e-3, "{what}: {pred} vs {floor}");
                assert!(
                    floor < 0.03 * radius,
                    "{what}: floor {floor} mm of {radius}"
                );
                let base = &scored.baseline;
                assert!(base.frames[1].gt_to_pre > 1e-4, "{what}: {base:?}");
                let base_mm = rms(&base.mm.as_ref().unwrap().pred_to_surface);
                assert!(
                    base_mm > 3.0 * floor.max(0.001 * radius),
                    "{what}: {base_mm}"
                );
            }
        }
    }

    /// A single view's scan holds what the camera saw; with a plane, the plane's points are in
    /// the scan (below the part) and removing the plane takes them out again.
    #[test]
    fn single_views_keep_the_seen_surface_and_the_plane_comes_off() {
        let stream = SampleStream::new(5, 512);
        let p = stream.part(StreamSplit::Test, 4).unwrap();
        let lowest = p
            .mesh
            .vertices
            .iter()
            .map(|v| v[2])
            .fold(f32::INFINITY, f32::min);
        let part = || Part {
            label: "i_beam".into(),
            mesh: p.mesh.clone(),
            cloud: p.cloud.clone(),
        };
        let bare = view_case(4, part(), ViewKind::Bare, 40_000).unwrap();
        let plane = view_case(4, part(), ViewKind::Plane, 40_000).unwrap();
        let share = bare.missing.len() as f64 / (bare.missing.len() + bare.partial.len()) as f64;
        assert!((0.2..0.95).contains(&share), "hidden share {share}");
        let on_plane = |v: &[Point]| {
            v.iter()
                .filter(|q| (q[2] - CALLER_OFFSET_MM[2] - lowest).abs() < 1.0)
                .count()
        };
        assert!(on_plane(&plane.partial) > plane.partial.len() / 10);
        let (kept, removed) = without_support_plane(&plane.partial, 0).unwrap();
        assert!(removed > 0);
        assert!(
            on_plane(&kept) * 50 < on_plane(&plane.partial),
            "{}",
            on_plane(&kept)
        );
        assert!(!bare.remove_plane && matches!(plane.truth, Truth::Missing));
    }
}
