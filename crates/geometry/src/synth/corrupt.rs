//! Scanner corruption models: how a real scan of a part differs from its complete surface.
//!
//! Every corruption works in the cloud's normalised space (centroid at the origin, farthest
//! point at distance 1, as PF-Net normalises), because PF-Net's viewpoints lie on the unit
//! sphere; results are mapped back to the input's units (mm) with the same
//! [`Transform`]. Parameters below are in normalised units unless said otherwise.
//!
//! Self-occlusion is an approximate hidden-point removal with a z-buffer from each scanner
//! station, not Katz et al.'s spherical flipping: every point is splatted into a perspective
//! depth image as a disc of the cloud's local spacing, and a point is visible when it is
//! within one spacing of the nearest depth in its pixel.
//!
//! Removal corruptions report the removed points of the original cloud as the missing region;
//! `partial` ∪ `missing` is then exactly the original cloud. Spatter adds outliers (listed in
//! [`Corrupted::outliers`]); jitter moves points but leaves `missing` exact.

use super::SynthError;
use crate::cloud::crop::{PFNET_VIEWPOINTS, viewpoint_crop};
use crate::cloud::normalize::Transform;
use crate::cloud::{Attribute, CloudError, PointCloud, ScalarKind};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_distr::{Distribution, Normal, UnitSphere};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::num::NonZeroUsize;
use std::str::FromStr;

type V3 = [f64; 3];

/// The kinds of corruption, for choosing one by name or severity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorruptionKind {
    /// PF-Net's crop of the points nearest to one of its five viewpoints.
    ViewpointCrop,
    /// Fixture or clamp boxes hiding parts of the surface.
    FixtureOcclusion,
    /// Surfaces the scanner stations cannot see (hidden-point removal).
    SelfOcclusion,
    /// Welding-spatter outlier clusters off the surface.
    WeldingSpatter,
    /// Gaussian vibration jitter.
    VibrationJitter,
    /// Density falling with distance and angle from the scanner.
    NonUniformDensity,
    /// Uniform random drop-out.
    Sparsity,
    /// Two or three of the others in sequence.
    Combined,
}

impl CorruptionKind {
    /// Every kind, in a fixed order.
    pub const ALL: [CorruptionKind; 8] = [
        CorruptionKind::ViewpointCrop,
        CorruptionKind::FixtureOcclusion,
        CorruptionKind::SelfOcclusion,
        CorruptionKind::WeldingSpatter,
        CorruptionKind::VibrationJitter,
        CorruptionKind::NonUniformDensity,
        CorruptionKind::Sparsity,
        CorruptionKind::Combined,
    ];

    /// The kind's name (`viewpoint_crop`, …).
    pub fn name(self) -> &'static str {
        match self {
            CorruptionKind::ViewpointCrop => "viewpoint_crop",
            CorruptionKind::FixtureOcclusion => "fixture_occlusion",
            CorruptionKind::SelfOcclusion => "self_occlusion",
            CorruptionKind::WeldingSpatter => "welding_spatter",
            CorruptionKind::VibrationJitter => "vibration_jitter",
            CorruptionKind::NonUniformDensity => "non_uniform_density",
            CorruptionKind::Sparsity => "sparsity",
            CorruptionKind::Combined => "combined",
        }
    }
}

impl fmt::Display for CorruptionKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for CorruptionKind {
    type Err = SynthError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        CorruptionKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| SynthError::UnknownCorruption(s.to_string()))
    }
}

/// A corruption with its parameters (normalised units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Corruption {
    /// Removes the `ratio` share of points nearest to `PFNET_VIEWPOINTS[viewpoint]`.
    ViewpointCrop {
        /// Index into [`PFNET_VIEWPOINTS`].
        viewpoint: usize,
        /// Share of points removed, in [0, 1] (PF-Net: 0.25 = 512 of 2048).
        ratio: f64,
    },
    /// PF-Net's crop seen from any direction: removes the `ratio` share of points nearest to
    /// `centre` (a point on the unit sphere). Its kind is [`CorruptionKind::ViewpointCrop`].
    PointCrop {
        /// The point the crop is nearest to.
        centre: [f64; 3],
        /// Share of points removed, in [0, 1].
        ratio: f64,
    },
    /// Removes the points inside `boxes` boxes centred on random surface points.
    FixtureOcclusion {
        /// Number of boxes.
        boxes: usize,
        /// Mean half-extent of a box (each axis varies by ±30 %).
        half_extent: f64,
    },
    /// Keeps only points visible from at least one of `stations` scanner positions spread
    /// over `arc_deg` degrees around the vertical axis, starting from `viewpoint`.
    SelfOcclusion {
        /// First scanner position.
        viewpoint: [f64; 3],
        /// Arc of the stations about the z axis (0: one position, 360: all round).
        arc_deg: f64,
        /// Number of stations (at least 1).
        stations: usize,
    },
    /// Adds `clusters` clusters of `points` outliers, `offset` off the surface on average.
    WeldingSpatter {
        /// Number of clusters.
        clusters: usize,
        /// Points per cluster.
        points: usize,
        /// Mean distance off the surface.
        offset: f64,
    },
    /// Adds Gaussian noise of standard deviation `sigma`, clipped at 3σ, to every coordinate.
    VibrationJitter {
        /// Standard deviation.
        sigma: f64,
    },
    /// Drops points with probability rising linearly to `max_drop` with distance from the
    /// scanner and with angle off its optical axis (which points at the centroid).
    NonUniformDensity {
        /// Scanner position.
        scanner: [f64; 3],
        /// Drop probability of the farthest, most oblique point, in [0, 1].
        max_drop: f64,
    },
    /// Keeps a uniformly random `keep` share of the points.
    Sparsity {
        /// Share kept, in [0, 1].
        keep: f64,
    },
    /// Applies `steps` in order.
    Combined {
        /// The corruptions, first applied first.
        steps: Vec<Corruption>,
    },
}

/// The result of corrupting a cloud, in the input cloud's units.
#[derive(Debug, Clone, PartialEq)]
pub struct Corrupted {
    /// What the scanner delivers (kept points, possibly moved, plus outliers).
    pub partial: PointCloud,
    /// Original points that were removed, in their original order and position.
    pub missing: PointCloud,
    /// `missing.len()` over the original point count.
    pub missing_ratio: f64,
    /// Indices into `partial` of the outliers that were added.
    pub outliers: Vec<usize>,
    /// A human-readable account of what was done.
    pub description: String,
}

impl Corrupted {
    /// Number of outliers added.
    pub fn outliers_added(&self) -> usize {
        self.outliers.len()
    }
}

fn check_severity(s: f64) -> Result<(), SynthError> {
    if (0.0..=1.0).contains(&s) {
        Ok(())
    } else {
        Err(SynthError::InvalidSeverity(s))
    }
}

/// A scanner position 3 units from the centroid, at a random azimuth and 15–45° elevation.
fn random_scanner<R: Rng + ?Sized>(rng: &mut R) -> [f64; 3] {
    let az = rng.random_range(0.0..std::f64::consts::TAU);
    let el = rng.random_range(15.0f64..45.0).to_radians();
    [
        3.0 * el.cos() * az.cos(),
        3.0 * el.cos() * az.sin(),
        3.0 * el.sin(),
    ]
}

impl Corruption {
    /// Builds a corruption of `kind` at `severity` in [0, 1] (0: none or mildest, 1: harshest);
    /// random choices (viewpoint, scanner position, combined steps) come from `rng`.
    ///
    /// Severity maps to: crop ratio 0.5·s; fixture boxes 1 + ⌊3s⌋ of half-extent 0.3·s;
    /// self-occlusion stations over (1 − s)·360°; spatter ⌈6s⌉ clusters of 4 + ⌊12s⌋ points;
    /// jitter σ = 0.02·s; density max drop 0.9·s; sparsity keep 1 − 0.9·s.
    pub fn with_severity<R: Rng + ?Sized>(
        kind: CorruptionKind,
        severity: f64,
        rng: &mut R,
    ) -> Result<Corruption, SynthError> {
        check_severity(severity)?;
        let s = severity;
        Ok(match kind {
            CorruptionKind::ViewpointCrop => Corruption::ViewpointCrop {
                viewpoint: rng.random_range(0..PFNET_VIEWPOINTS.len()),
                ratio: 0.5 * s,
            },
            CorruptionKind::FixtureOcclusion => Corruption::FixtureOcclusion {
                boxes: 1 + (3.0 * s).floor() as usize,
                half_extent: 0.3 * s,
            },
            CorruptionKind::SelfOcclusion => Corruption::SelfOcclusion {
                viewpoint: random_scanner(rng),
                arc_deg: 360.0 * (1.0 - s),
                stations: 8,
            },
            CorruptionKind::WeldingSpatter => Corruption::WeldingSpatter {
                clusters: (6.0 * s).ceil() as usize,
                points: 4 + (12.0 * s).floor() as usize,
                offset: 0.06,
            },
            CorruptionKind::VibrationJitter => Corruption::VibrationJitter { sigma: 0.02 * s },
            CorruptionKind::NonUniformDensity => Corruption::NonUniformDensity {
                scanner: random_scanner(rng),
                max_drop: 0.9 * s,
            },
            CorruptionKind::Sparsity => Corruption::Sparsity {
                keep: 1.0 - 0.9 * s,
            },
            CorruptionKind::Combined => {
                let mut pool = CorruptionKind::ALL[..7].to_vec();
                pool.shuffle(rng);
                let n = rng.random_range(2..=3);
                let steps = pool[..n]
                    .iter()
                    .map(|&k| Corruption::with_severity(k, s, rng))
                    .collect::<Result<_, _>>()?;
                Corruption::Combined { steps }
            }
        })
    }

    /// The corruption's kind.
    pub fn kind(&self) -> CorruptionKind {
        match self {
            Corruption::ViewpointCrop { .. } | Corruption::PointCrop { .. } => {
                CorruptionKind::ViewpointCrop
            }
            Corruption::FixtureOcclusion { .. } => CorruptionKind::FixtureOcclusion,
            Corruption::SelfOcclusion { .. } => CorruptionKind::SelfOcclusion,
            Corruption::WeldingSpatter { .. } => CorruptionKind::WeldingSpatter,
            Corruption::VibrationJitter { .. } => CorruptionKind::VibrationJitter,
            Corruption::NonUniformDensity { .. } => CorruptionKind::NonUniformDensity,
            Corruption::Sparsity { .. } => CorruptionKind::Sparsity,
            Corruption::Combined { .. } => CorruptionKind::Combined,
        }
    }

    fn validate(&self) -> Result<(), SynthError> {
        let bad = |what: &str| Err(SynthError::InvalidParameter(what.to_string()));
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        let finite3 = |p: &[f64; 3]| p.iter().all(|c| c.is_finite());
        match self {
            Corruption::ViewpointCrop { viewpoint, ratio } => {
                if *viewpoint >= PFNET_VIEWPOINTS.len() {
                    return bad("viewpoint index must be below 5");
                }
                if !unit(*ratio) {
                    return bad("crop ratio must be in [0, 1]");
                }
            }
            Corruption::PointCrop { centre, ratio } => {
                if !finite3(centre) || !unit(*ratio) {
                    return bad("crop centre must be finite and the ratio in [0, 1]");
                }
            }
            Corruption::FixtureOcclusion { half_extent, .. } => {
                if !(half_extent.is_finite() && *half_extent >= 0.0) {
                    return bad("box half-extent must be finite and ≥ 0");
                }
            }
            Corruption::SelfOcclusion {
                viewpoint,
                arc_deg,
                stations,
            } => {
                let r = viewpoint.iter().map(|c| c * c).sum::<f64>().sqrt();
                if !finite3(viewpoint) || r <= 1.05 {
                    return bad("scanner must be outside the unit sphere (distance > 1.05)");
                }
                if !(0.0..=360.0).contains(arc_deg) || *stations == 0 {
                    return bad("arc must be in [0, 360] degrees with at least one station");
                }
            }
            Corruption::WeldingSpatter { offset, .. } => {
                if !(offset.is_finite() && *offset > 0.0) {
                    return bad("spatter offset must be finite and > 0");
                }
            }
            Corruption::VibrationJitter { sigma } => {
                if !(sigma.is_finite() && *sigma >= 0.0) {
                    return bad("jitter sigma must be finite and ≥ 0");
                }
            }
            Corruption::NonUniformDensity { scanner, max_drop } => {
                if !finite3(scanner) || !unit(*max_drop) {
                    return bad("scanner must be finite and max_drop in [0, 1]");
                }
            }
            Corruption::Sparsity { keep } => {
                if !unit(*keep) {
                    return bad("sparsity keep ratio must be in [0, 1]");
                }
            }
            Corruption::Combined { steps } => {
                for s in steps {
                    s.validate()?;
                }
            }
        }
        Ok(())
    }

    /// Corrupts `cloud` (any units; attributes are dropped) and reports what was removed.
    pub fn apply<R: Rng + ?Sized>(
        &self,
        cloud: &PointCloud,
        rng: &mut R,
    ) -> Result<Corrupted, SynthError> {
        self.validate()?;
        cloud.validate()?;
        if cloud.is_empty() {
            return Err(CloudError::Empty.into());
        }
        let t = Transform::fit(&cloud.points)?;
        let points: Vec<V3> = cloud
            .points
            .iter()
            .map(|p| [0, 1, 2].map(|k| (f64::from(p[k]) - t.centroid[k]) / t.scale))
            .collect();
        let mut work = Work {
            origin: (0..points.len()).map(Some).collect(),
            points,
        };
        self.step(&mut work, rng)?;
        let back = |p: &V3| [0, 1, 2].map(|k| (p[k] * t.scale + t.centroid[k]) as f32);
        let mut kept = vec![false; cloud.len()];
        for &i in work.origin.iter().flatten() {
            kept[i] = true;
        }
        let missing: Vec<usize> = (0..cloud.len()).filter(|&i| !kept[i]).collect();
        Ok(Corrupted {
            partial: PointCloud::from_points(work.points.iter().map(back).collect()),
            missing: PointCloud::from_points(missing.iter().map(|&i| cloud.points[i]).collect()),
            missing_ratio: missing.len() as f64 / cloud.len() as f64,
            outliers: (0..work.origin.len())
                .filter(|&i| work.origin[i].is_none())
                .collect(),
            description: self.to_string(),
        })
    }

    fn step<R: Rng + ?Sized>(&self, work: &mut Work, rng: &mut R) -> Result<(), SynthError> {
        let n = work.points.len();
        match self {
            Corruption::ViewpointCrop { viewpoint, ratio } => {
                work.crop_nearest(PFNET_VIEWPOINTS[*viewpoint], *ratio);
            }
            Corruption::PointCrop { centre, ratio } => {
                work.crop_nearest(centre.map(|c| c as f32), *ratio);
            }
            Corruption::FixtureOcclusion { boxes, half_extent } => {
                let boxes: Vec<(V3, V3)> = (0..*boxes)
                    .filter(|_| n > 0)
                    .map(|_| {
                        let c = work.points[rng.random_range(0..n)];
                        let h = [0; 3].map(|_| half_extent * rng.random_range(0.7..1.3));
                        (c, h)
                    })
                    .collect();
                let inside = |p: &V3| {
                    boxes
                        .iter()
                        .any(|(c, h)| (0..3).all(|k| (p[k] - c[k]).abs() <= h[k]))
                };
                let keep: Vec<bool> = work.points.iter().map(|p| !inside(p)).collect();
                work.retain(&keep);
            }
            Corruption::SelfOcclusion {
                viewpoint,
                arc_deg,
                stations,
            } => {
                let spacing = mean_spacing(&work.points)?;
                let mut seen = vec![false; n];
                for k in 0..*stations {
                    let a = (arc_deg * k as f64 / *stations as f64).to_radians();
                    let (c, s) = (a.cos(), a.sin());
                    let eye = [
                        c * viewpoint[0] - s * viewpoint[1],
                        s * viewpoint[0] + c * viewpoint[1],
                        viewpoint[2],
                    ];
                    for (i, v) in visible_from(&work.points, eye, spacing)
                        .into_iter()
                        .enumerate()
                    {
                        seen[i] |= v;
                    }
                }
                work.retain(&seen);
            }
            Corruption::WeldingSpatter {
                clusters,
                points,
                offset,
            } => {
                if n == 0 {
                    return Ok(());
                }
                let tree = kd_tree(&work.points)?;
                let spread = Normal::new(0.0, 0.3 * offset)
                    .map_err(|e| SynthError::InvalidParameter(e.to_string()))?;
                for _ in 0..*clusters {
                    let anchor = work.points[rng.random_range(0..n)];
                    let dir: V3 = UnitSphere.sample(rng);
                    for _ in 0..*points {
                        // A few tries to land clearly off the surface; give up on the point otherwise.
                        for _ in 0..16 {
                            let d = offset * rng.random_range(0.7..1.6);
                            let q = [0, 1, 2].map(|k| anchor[k] + d * dir[k] + spread.sample(rng));
                            let nearest = tree
                                .query(&q)
                                .nearest_one::<SquaredEuclidean<f64>>()
                                .execute();
                            if nearest.distance.sqrt() >= 0.5 * offset {
                                work.points.push(q);
                                work.origin.push(None);
                                break;
                            }
                        }
                    }
                }
            }
            Corruption::VibrationJitter { sigma } => {
                if *sigma > 0.0 {
                    let normal = Normal::new(0.0, *sigma)
                        .map_err(|e| SynthError::InvalidParameter(e.to_string()))?;
                    for p in &mut work.points {
                        for c in p.iter_mut() {
                            *c += normal.sample(rng).clamp(-3.0 * sigma, 3.0 * sigma);
                        }
                    }
                }
            }
            Corruption::NonUniformDensity { scanner, max_drop } => {
                let axis = normalize([-scanner[0], -scanner[1], -scanner[2]]);
                let geo: Vec<(f64, f64)> = work
                    .points
                    .iter()
                    .map(|p| {
                        let d = sub(*p, *scanner);
                        let r = dot(d, d).sqrt().max(1e-12);
                        (r, (dot(d, axis) / r).clamp(-1.0, 1.0).acos())
                    })
                    .collect();
                let range = |f: fn(&(f64, f64)) -> f64| {
                    geo.iter()
                        .map(f)
                        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                            (lo.min(v), hi.max(v))
                        })
                };
                let (r0, r1) = range(|g| g.0);
                let (a0, a1) = range(|g| g.1);
                let unit =
                    |v: f64, lo: f64, hi: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
                let keep: Vec<bool> = geo
                    .iter()
                    .map(|&(r, a)| {
                        let p = max_drop * 0.5 * (unit(r, r0, r1) + unit(a, a0, a1));
                        rng.random::<f64>() >= p
                    })
                    .collect();
                work.retain(&keep);
            }
            Corruption::Sparsity { keep } => {
                let mut order: Vec<usize> = (0..n).collect();
                order.shuffle(rng);
                let mut mask = vec![false; n];
                for &i in &order[..(keep * n as f64).round() as usize] {
                    mask[i] = true;
                }
                work.retain(&mask);
            }
            Corruption::Combined { steps } => {
                for s in steps {
                    s.step(work, rng)?;
                }
            }
        }
        Ok(())
    }
}

impl fmt::Display for Corruption {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Corruption::ViewpointCrop { viewpoint, ratio } => write!(
                f,
                "viewpoint crop: {:.1}% nearest to PF-Net viewpoint {viewpoint} {:?}",
                100.0 * ratio,
                PFNET_VIEWPOINTS
                    .get(*viewpoint)
                    .copied()
                    .unwrap_or_default()
            ),
            Corruption::PointCrop { centre, ratio } => write!(
                f,
                "point crop: {:.1}% nearest to [{:.3}, {:.3}, {:.3}]",
                100.0 * ratio,
                centre[0],
                centre[1],
                centre[2]
            ),
            Corruption::FixtureOcclusion { boxes, half_extent } => {
                write!(
                    f,
                    "fixture occlusion: {boxes} box(es) of half-extent {half_extent:.3}"
                )
            }
            Corruption::SelfOcclusion {
                viewpoint,
                arc_deg,
                stations,
            } => write!(
                f,
                "self-occlusion: {stations} station(s) over {arc_deg:.0}° from [{:.2}, {:.2}, {:.2}]",
                viewpoint[0], viewpoint[1], viewpoint[2]
            ),
            Corruption::WeldingSpatter {
                clusters,
                points,
                offset,
            } => write!(
                f,
                "welding spatter: {clusters} cluster(s) of {points} points, {offset:.3} off the surface"
            ),
            Corruption::VibrationJitter { sigma } => {
                write!(f, "vibration jitter: sigma {sigma:.4}")
            }
            Corruption::NonUniformDensity { scanner, max_drop } => write!(
                f,
                "non-uniform density: up to {:.0}% dropped away from scanner [{:.2}, {:.2}, {:.2}]",
                100.0 * max_drop,
                scanner[0],
                scanner[1],
                scanner[2]
            ),
            Corruption::Sparsity { keep } => write!(f, "sparsity: {:.1}% kept", 100.0 * keep),
            Corruption::Combined { steps } => {
                f.write_str("combined: ")?;
                for (i, s) in steps.iter().enumerate() {
                    if i > 0 {
                        f.write_str(" + ")?;
                    }
                    write!(f, "{s}")?;
                }
                Ok(())
            }
        }
    }
}

/// The working cloud: normalised points and, for each, its index in the original cloud
/// (`None` for added outliers).
struct Work {
    points: Vec<V3>,
    origin: Vec<Option<usize>>,
}

impl Work {
    fn retain(&mut self, keep: &[bool]) {
        let idx: Vec<usize> = (0..keep.len()).filter(|&i| keep[i]).collect();
        self.retain_indices(&idx);
    }

    fn retain_indices(&mut self, idx: &[usize]) {
        self.points = idx.iter().map(|&i| self.points[i]).collect();
        self.origin = idx.iter().map(|&i| self.origin[i]).collect();
    }

    /// Removes the `ratio` share of points nearest to `centre` ([`viewpoint_crop`]).
    fn crop_nearest(&mut self, centre: [f32; 3], ratio: f64) {
        let n = self.points.len();
        let index = Attribute {
            name: "index".into(),
            kind: ScalarKind::U32,
            values: (0..n).map(|i| i as f32).collect(),
        };
        let cloud = PointCloud {
            points: self.points.iter().map(|p| p.map(|c| c as f32)).collect(),
            attributes: vec![index],
        };
        let crop = viewpoint_crop(&cloud, centre, (ratio * n as f64).round() as usize);
        let keep: Vec<usize> = crop.partial.attributes[0]
            .values
            .iter()
            .map(|&v| v as usize)
            .collect();
        self.retain_indices(&keep);
    }
}

fn kd_tree(points: &[V3]) -> Result<ImmutableKdTree<f64, 3>, SynthError> {
    ImmutableKdTree::new_from_slice(points)
        .map_err(|e| SynthError::InvalidParameter(format!("k-d tree: {e:?}")))
}

/// Mean distance to the 4th nearest neighbour: the splat size of the depth image.
fn mean_spacing(points: &[V3]) -> Result<f64, SynthError> {
    if points.len() < 2 {
        return Ok(1.0);
    }
    let tree = kd_tree(points)?;
    let k = NonZeroUsize::new(5.min(points.len())).unwrap_or(NonZeroUsize::MIN);
    let total: f64 = points
        .iter()
        .map(|p| {
            let nn = tree
                .query(p)
                .nearest_n::<SquaredEuclidean<f64>>(k)
                .execute();
            nn.last().map_or(0.0, |r| r.distance.sqrt())
        })
        .sum();
    Ok((total / points.len() as f64).max(1e-6))
}

/// Which points a pinhole scanner at `eye`, looking at the origin, sees: a z-buffer with
/// splats of world radius 0.7 × `spacing` and a depth tolerance of 2 × `spacing` (so points
/// seen at grazing angles are not hidden by their own neighbours).
fn visible_from(points: &[V3], eye: V3, spacing: f64) -> Vec<bool> {
    let fwd = normalize([-eye[0], -eye[1], -eye[2]]);
    let helper = if fwd[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let right = normalize(cross(fwd, helper));
    let up = cross(right, fwd);
    let proj: Vec<(f64, f64, f64)> = points
        .iter()
        .map(|p| {
            let d = sub(*p, eye);
            let depth = dot(d, fwd).max(1e-6);
            (dot(d, right) / depth, dot(d, up) / depth, depth)
        })
        .collect();
    let extent = proj
        .iter()
        .fold(1e-9f64, |m, &(u, v, _)| m.max(u.abs()).max(v.abs()));
    let res = ((points.len() as f64).sqrt() * 4.0).clamp(64.0, 2048.0) as usize;
    let pix = 2.0 * extent / (res - 1) as f64;
    let cell = |u: f64| (((u + extent) / pix).round() as usize).min(res - 1);
    let mut zbuf = vec![f64::INFINITY; res * res];
    for &(u, v, depth) in &proj {
        let rad = 0.7 * spacing / depth / pix;
        let r = rad.ceil() as isize;
        let (cu, cv) = (cell(u) as isize, cell(v) as isize);
        for dv in -r..=r {
            for du in -r..=r {
                let (x, y) = (cu + du, cv + dv);
                if ((du * du + dv * dv) as f64) <= rad * rad + 0.5
                    && x >= 0
                    && y >= 0
                    && (x as usize) < res
                    && (y as usize) < res
                {
                    let z = &mut zbuf[y as usize * res + x as usize];
                    *z = z.min(depth);
                }
            }
        }
    }
    proj.iter()
        .map(|&(u, v, depth)| depth <= zbuf[cell(v) * res + cell(u)] + 2.0 * spacing)
        .collect()
}

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: V3) -> V3 {
    let n = dot(a, a).sqrt().max(1e-12);
    a.map(|c| c / n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Points on a sphere of radius 500 mm centred at (100, 200, 300) (Fibonacci lattice).
    fn sphere(n: usize) -> PointCloud {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        PointCloud::from_points(
            (0..n)
                .map(|i| {
                    let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                    let r = (1.0 - z * z).sqrt();
                    let a = golden * i as f64;
                    [
                        (100.0 + 500.0 * r * a.cos()) as f32,
                        (200.0 + 500.0 * r * a.sin()) as f32,
                        (300.0 + 500.0 * z) as f32,
                    ]
                })
                .collect(),
        )
    }

    fn sorted(mut p: Vec<[f32; 3]>) -> Vec<[f32; 3]> {
        p.sort_by(|a, b| a.partial_cmp(b).unwrap());
        p
    }

    fn run(kind: CorruptionKind, s: f64, cloud: &PointCloud) -> Corrupted {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        Corruption::with_severity(kind, s, &mut rng)
            .unwrap()
            .apply(cloud, &mut rng)
            .unwrap()
    }

    #[test]
    fn removal_corruptions_grow_with_severity_and_partition_the_cloud() {
        let cloud = sphere(2048);
        for kind in [
            CorruptionKind::ViewpointCrop,
            CorruptionKind::FixtureOcclusion,
            CorruptionKind::SelfOcclusion,
            CorruptionKind::NonUniformDensity,
            CorruptionKind::Sparsity,
        ] {
            let ratios: Vec<f64> = [0.0, 0.5, 1.0]
                .iter()
                .map(|&s| {
                    let c = run(kind, s, &cloud);
                    assert_eq!(c.outliers_added(), 0);
                    assert_eq!(c.partial.len() + c.missing.len(), cloud.len(), "{kind}");
                    let mut both = c.partial.points.clone();
                    both.extend_from_slice(&c.missing.points);
                    assert_eq!(
                        sorted(both),
                        sorted(cloud.points.clone()),
                        "{kind}: partial ∪ missing"
                    );
                    assert_eq!(c.missing_ratio, c.missing.len() as f64 / 2048.0);
                    c.missing_ratio
                })
                .collect();
            assert!(
                ratios[0] <= ratios[1] && ratios[1] <= ratios[2],
                "{kind}: {ratios:?}"
            );
            assert!(ratios[2] > ratios[0] + 0.1, "{kind}: {ratios:?}");
        }
    }

    #[test]
    fn pfnet_crop_removes_512_of_2048_at_a_quarter() {
        let cloud = sphere(2048);
        let c = Corruption::ViewpointCrop {
            viewpoint: 0,
            ratio: 0.25,
        }
        .apply(&cloud, &mut ChaCha8Rng::seed_from_u64(0))
        .unwrap();
        assert_eq!(c.missing.len(), 512);
        // Viewpoint +x: the missing cap is the +x side of the sphere (centre x = 100).
        assert!(c.missing.points.iter().all(|p| p[0] > 100.0));
        // A point crop from the same direction is the same crop; from -z, the bottom cap.
        let rng = &mut ChaCha8Rng::seed_from_u64(0);
        let same = Corruption::PointCrop {
            centre: [1.0, 0.0, 0.0],
            ratio: 0.25,
        };
        assert_eq!(same.apply(&cloud, rng).unwrap().missing, c.missing);
        let below = Corruption::PointCrop {
            centre: [0.0, 0.0, -1.0],
            ratio: 0.25,
        };
        let b = below.apply(&cloud, rng).unwrap();
        assert_eq!(b.missing.len(), 512);
        assert!(b.missing.points.iter().all(|p| p[2] < 300.0));
        assert_eq!(below.kind(), CorruptionKind::ViewpointCrop);
    }

    #[test]
    fn hidden_point_removal_keeps_the_near_side() {
        let cloud = sphere(4000);
        let c = Corruption::SelfOcclusion {
            viewpoint: [3.0, 0.0, 0.0],
            arc_deg: 0.0,
            stations: 1,
        }
        .apply(&cloud, &mut ChaCha8Rng::seed_from_u64(0))
        .unwrap();
        let kept = c.partial.len() as f64 / 4000.0;
        // From distance 3 a unit sphere shows the cap x > 1/3, a third of its area; the z-buffer
        // also loses part of the grazing rim, as real scanners do.
        assert!((0.25..0.36).contains(&kept), "kept {kept}");
        let near = c
            .partial
            .points
            .iter()
            .filter(|p| p[0] > 100.0 + 0.2 * 500.0)
            .count();
        assert!(
            near as f64 >= 0.97 * c.partial.len() as f64,
            "{near} of {}",
            c.partial.len()
        );
    }

    #[test]
    fn spatter_adds_outliers_off_the_surface() {
        let cloud = sphere(2048);
        assert_eq!(
            run(CorruptionKind::WeldingSpatter, 0.0, &cloud).outliers_added(),
            0
        );
        let c = run(CorruptionKind::WeldingSpatter, 1.0, &cloud);
        assert!(c.outliers_added() >= 40, "{}", c.outliers_added());
        assert_eq!(c.partial.len(), 2048 + c.outliers_added());
        assert!(c.missing.is_empty() && c.missing_ratio == 0.0);
        // 0.5 × offset (0.06) in normalised units is 15 mm on a 500 mm sphere.
        for &i in &c.outliers {
            let q = c.partial.points[i];
            let d = cloud
                .points
                .iter()
                .map(|p| crate::cloud::dist_sq(p, &q))
                .fold(f32::INFINITY, f32::min)
                .sqrt();
            assert!(d >= 14.9, "outlier {i} only {d} mm off the surface");
        }
    }

    #[test]
    fn jitter_moves_points_by_sigma_without_removing_any() {
        let cloud = sphere(2048);
        let c = run(CorruptionKind::VibrationJitter, 1.0, &cloud);
        assert_eq!(c.partial.len(), 2048);
        assert_eq!(c.missing_ratio, 0.0);
        let var: f64 = c
            .partial
            .points
            .iter()
            .zip(&cloud.points)
            .map(|(a, b)| f64::from(crate::cloud::dist_sq(a, b)))
            .sum::<f64>()
            / (3.0 * 2048.0);
        let sigma_mm = 0.02 * 500.0;
        assert!(
            (var.sqrt() / sigma_mm - 1.0).abs() < 0.1,
            "sigma {}",
            var.sqrt()
        );
        assert_eq!(
            run(CorruptionKind::VibrationJitter, 0.0, &cloud).partial,
            cloud
        );
    }

    #[test]
    fn combined_chains_steps_and_describes_them() {
        let cloud = sphere(2048);
        let c = run(CorruptionKind::Combined, 0.8, &cloud);
        assert!(c.description.starts_with("combined: ") && c.description.contains(" + "));
        assert_eq!(c.missing_ratio, c.missing.len() as f64 / 2048.0);
        assert_eq!(c.partial.len(), 2048 - c.missing.len() + c.outliers_added());
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for s in [-0.1, 1.5, f64::NAN] {
            assert!(matches!(
                Corruption::with_severity(CorruptionKind::Sparsity, s, &mut rng),
                Err(SynthError::InvalidSeverity(_))
            ));
        }
        let crop = Corruption::ViewpointCrop {
            viewpoint: 0,
            ratio: 0.25,
        };
        assert!(matches!(
            crop.apply(&PointCloud::default(), &mut rng),
            Err(SynthError::Cloud(CloudError::Empty))
        ));
        let flat = PointCloud::from_points(vec![[1.0; 3]; 4]);
        assert!(matches!(
            crop.apply(&flat, &mut rng),
            Err(SynthError::Cloud(CloudError::Degenerate))
        ));
        let bad = Corruption::ViewpointCrop {
            viewpoint: 7,
            ratio: 0.25,
        };
        assert!(matches!(
            bad.apply(&sphere(10), &mut rng),
            Err(SynthError::InvalidParameter(_))
        ));
        assert!("dust".parse::<CorruptionKind>().is_err());
        for k in CorruptionKind::ALL {
            assert_eq!(k.name().parse::<CorruptionKind>().unwrap(), k);
        }
    }
}
