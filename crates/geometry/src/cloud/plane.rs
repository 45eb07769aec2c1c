//! The support plane of a scan — the table or fixture the part rests on — found by RANSAC and
//! removed, so that completion sees the part alone (any units).
//!
//! Candidate planes pass through three random points of a subsample (at most
//! [`PlaneOptions::max_sample`] points) and are scored on it. A candidate is a support plane
//! when
//!
//! * at least [`min_inliers`](PlaneOptions::min_inliers) of the points lie within the inlier
//!   threshold of it;
//! * almost all the other points ([`one_side`](PlaneOptions::one_side)) beyond a band of
//!   [`side_band`](PlaneOptions::side_band) thresholds lie on one side of it: the part rests on
//!   the plane and does not pierce it, so a face of the part with material on both sides of its
//!   plane is refused;
//! * at least [`min_outside`](PlaneOptions::min_outside) of its inliers lie outside the part's
//!   shadow — the cells of an in-plane grid that hold the orthogonal projection of a point beyond
//!   the band. A table reaches out around the part; a part lying on nothing has, for every face
//!   whose plane leaves the rest of the part on one side (every face of a convex part, the faces
//!   of a thin plate), the rest of the part over that face, so the face is refused.
//!
//! Of the candidates, the one with the most inliers is refined by least squares (the normal is
//! the eigenvector of the smallest eigenvalue of its inliers' covariance), checked again, and
//! its inliers collected from the whole cloud. Its normal points to the part's side.
//!
//! The inlier threshold is in units of the scan's median nearest-neighbour spacing. That is
//! measured on the subsample (with [`NearestIndex`]) and, for clouds above `max_sample`, scaled
//! by √(subsample / cloud size) to the whole cloud's density: right for points sampled at random
//! over a surface, about half the true spacing for a scan on a regular grid.
//!
//! What cannot be told apart: a scan that shows only one face of a lone flat part (a single
//! view of a plate from above) looks like a bare table and loses that face; a plate thinner
//! than the side band is one sheet to the scan; a fixture no larger than the part's footprint
//! is refused like a face of the part.

use std::cmp::Reverse;
use std::collections::HashSet;

use rand::Rng;
use rand::seq::index;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::knn::{KnnError, NearestIndex, check_points};
use super::{CloudError, Point};

use super::vec3::{V3, add, cross, dot, norm, normalize, sub};

/// Points of the subsample whose nearest-neighbour spacing is measured.
const SPACING_QUERIES: usize = 4096;
/// Side of a shadow cell, in the subsample's spacings: wide enough that a surface over the
/// plane leaves no empty cell in its shadow.
const SHADOW_CELL: f64 = 3.0;
/// Rotation sweeps of the 3 × 3 eigen solve (it converges in 4–6).
const JACOBI_SWEEPS: usize = 16;

/// How the support plane is searched for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PlaneOptions {
    /// RANSAC hypotheses drawn.
    pub iterations: usize,
    /// Largest distance of an inlier from the plane, in median nearest-neighbour spacings.
    pub threshold: f64,
    /// Least share of the points beyond the band that lie on the part's side.
    pub one_side: f64,
    /// Half-width of the band around the plane whose points count on neither side and cast no
    /// shadow, in inlier thresholds.
    pub side_band: f64,
    /// Least share of the (subsampled) cloud a support plane holds as inliers.
    pub min_inliers: f64,
    /// Least share of a support plane's inliers outside the part's shadow; 0 turns the test off.
    pub min_outside: f64,
    /// Most points the hypotheses are drawn from and scored on.
    pub max_sample: usize,
}

impl Default for PlaneOptions {
    fn default() -> Self {
        Self {
            iterations: 300,
            threshold: 1.5,
            one_side: 0.97,
            side_band: 3.0,
            min_inliers: 0.05,
            min_outside: 0.5,
            max_sample: 50_000,
        }
    }
}

impl PlaneOptions {
    /// Checks every field; NaN is out of every domain.
    pub fn validate(&self) -> Result<(), PlaneError> {
        let bad = |what: &str| Err(PlaneError::InvalidOption(what.to_string()));
        if self.iterations == 0 {
            return bad("at least one RANSAC iteration is needed");
        }
        if !(self.threshold > 0.0 && self.threshold.is_finite()) {
            return bad("inlier threshold must be finite and > 0");
        }
        if !(0.5..=1.0).contains(&self.one_side) {
            return bad("one-side share must be in [0.5, 1]");
        }
        if !(self.side_band >= 1.0 && self.side_band.is_finite()) {
            return bad("side band must be finite and ≥ 1 threshold");
        }
        if !(self.min_inliers > 0.0 && self.min_inliers <= 1.0) {
            return bad("least inlier share must be in (0, 1]");
        }
        if !(0.0..=1.0).contains(&self.min_outside) {
            return bad("least share outside the shadow must be in [0, 1]");
        }
        if self.max_sample < 3 {
            return bad("the subsample needs at least 3 points");
        }
        Ok(())
    }
}

/// A fitted support plane.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFit {
    /// Unit normal, pointing to the part's side.
    pub normal: [f32; 3],
    /// The plane is `normal · p = offset`.
    pub offset: f32,
    /// Indices of the points within the inlier threshold of the plane, ascending.
    pub inliers: Vec<usize>,
}

/// Why the support plane could not be searched for.
#[derive(Debug, Error, PartialEq)]
pub enum PlaneError {
    /// The cloud is empty or has a non-finite coordinate.
    #[error(transparent)]
    Cloud(#[from] CloudError),
    /// The subsample's nearest-neighbour index could not be built.
    #[error(transparent)]
    Index(KnnError),
    /// An option outside its domain.
    #[error("invalid plane option: {0}")]
    InvalidOption(String),
}

impl From<KnnError> for PlaneError {
    fn from(e: KnnError) -> Self {
        match e {
            KnnError::Cloud(c) => c.into(),
            other => PlaneError::Index(other),
        }
    }
}

/// The support plane of `points`, `None` when no plane qualifies (fewer than three points, or
/// all on a line or in one spot, included); an error for an empty or non-finite cloud or bad
/// options. The same rng state gives the same fit.
pub fn support_plane<R: Rng + ?Sized>(
    points: &[Point],
    options: &PlaneOptions,
    rng: &mut R,
) -> Result<Option<PlaneFit>, PlaneError> {
    options.validate()?;
    check_points(points)?;
    let n = points.len();
    if n < 3 {
        return Ok(None);
    }
    let m = n.min(options.max_sample);
    // In random order, so that any prefix is a random sample too.
    let subset: Vec<Point> = index::sample(rng, n, m).iter().map(|i| points[i]).collect();
    let Some(sub_spacing) = median_spacing(&subset)? else {
        return Ok(None);
    };
    let sample: Vec<V3> = subset.iter().map(|p| p.map(f64::from)).collect();
    let threshold = options.threshold * sub_spacing * (m as f64 / n as f64).sqrt();
    let scorer = Scorer {
        points: &sample,
        threshold,
        band: options.side_band * threshold,
        min_inliers: ((options.min_inliers * m as f64).ceil() as usize).max(3),
        one_side: options.one_side,
    };
    let hypotheses: Vec<[usize; 3]> = (0..options.iterations)
        .map(|_| {
            let h = index::sample(rng, m, 3);
            [h.index(0), h.index(1), h.index(2)]
        })
        .collect();
    let candidates: Vec<Option<(Plane, Tally)>> = hypotheses
        .par_iter()
        .map(|h| {
            let plane = Plane::through(h.map(|i| sample[i]))?;
            let tally = scorer.tally(&plane);
            scorer.qualifies(&tally).then_some((plane, tally))
        })
        .collect();
    let mut order: Vec<usize> = (0..candidates.len())
        .filter(|&k| candidates[k].is_some())
        .collect();
    order.sort_by_key(|&k| (Reverse(candidates[k].map_or(0, |c| c.1.inliers)), k));

    let cell = SHADOW_CELL * sub_spacing;
    let mut refused: Vec<Plane> = Vec::new();
    for k in order {
        let Some((plane, _)) = candidates[k] else {
            continue;
        };
        // A hypothesis drawn from a plane already refused would be refused again.
        let drawn_from = |r: &Plane| hypotheses[k].iter().all(|&i| scorer.on_band(r, sample[i]));
        if refused.iter().any(drawn_from) {
            continue;
        }
        let refined = scorer.refine(&plane);
        let tally = scorer.tally(&refined);
        if scorer.qualifies(&tally) && scorer.outside_shadow(&refined, cell) >= options.min_outside
        {
            let plane = if tally.below > tally.above {
                refined.flipped()
            } else {
                refined
            };
            return Ok(Some(plane.fit(points, threshold)));
        }
        refused.push(refined);
    }
    Ok(None)
}

/// The points off the support plane (in their order) and the plane; all points and `None`
/// when no plane qualifies. Errors as [`support_plane`].
pub fn remove_support_plane<R: Rng + ?Sized>(
    points: &[Point],
    options: &PlaneOptions,
    rng: &mut R,
) -> Result<(Vec<Point>, Option<PlaneFit>), PlaneError> {
    let fit = support_plane(points, options, rng)?;
    let mut on_plane = vec![false; points.len()];
    for &i in fit.iter().flat_map(|f| &f.inliers) {
        on_plane[i] = true;
    }
    let rest = points
        .iter()
        .zip(&on_plane)
        .filter(|&(_, &on)| !on)
        .map(|(p, _)| *p)
        .collect();
    Ok((rest, fit))
}

/// Median distance from a point of `subset` to its nearest other point; `None` when the
/// points all coincide.
fn median_spacing(subset: &[Point]) -> Result<Option<f64>, PlaneError> {
    let index = NearestIndex::new(subset)?;
    // Indices 0.. of the prefix are those of the indexed cloud, as `self_spacing` needs.
    let mut d = index.self_spacing(&subset[..subset.len().min(SPACING_QUERIES)]);
    let mid = d.len() / 2;
    let median = f64::from(*d.select_nth_unstable_by(mid, f32::total_cmp).1);
    if median > 0.0 {
        return Ok(Some(median));
    }
    // Mostly duplicates: fall back to a millionth of the extent, unless there is none.
    let (lo, hi) = subset.iter().fold(
        ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
        |(lo, hi), p| {
            (
                [0, 1, 2].map(|k| lo[k].min(f64::from(p[k]))),
                [0, 1, 2].map(|k| hi[k].max(f64::from(p[k]))),
            )
        },
    );
    let extent = norm(sub(hi, lo));
    Ok((extent > 0.0).then_some(1e-6 * extent))
}

/// A plane `normal · p = offset` with a unit normal.
#[derive(Debug, Clone, Copy)]
struct Plane {
    normal: V3,
    offset: f64,
}

impl Plane {
    /// The plane through three points; `None` when they are (nearly) on a line.
    fn through([a, b, c]: [V3; 3]) -> Option<Self> {
        let (u, v) = (sub(b, a), sub(c, a));
        let n = cross(u, v);
        let len = norm(n);
        if len <= 1e-12 * norm(u) * norm(v) {
            return None;
        }
        let normal = n.map(|c| c / len);
        Some(Self {
            normal,
            offset: dot(normal, a),
        })
    }

    /// Signed distance of `p`, positive on the normal's side.
    fn distance(&self, p: V3) -> f64 {
        dot(self.normal, p) - self.offset
    }

    fn flipped(self) -> Self {
        Self {
            normal: self.normal.map(|c| -c),
            offset: -self.offset,
        }
    }

    /// The fit, with the inliers of the whole cloud.
    fn fit(self, points: &[Point], threshold: f64) -> PlaneFit {
        let inliers = (0..points.len())
            .into_par_iter()
            .filter(|&i| self.distance(points[i].map(f64::from)).abs() <= threshold)
            .collect();
        PlaneFit {
            normal: self.normal.map(|c| c as f32),
            offset: self.offset as f32,
            inliers,
        }
    }
}

/// How a plane divides the subsample.
#[derive(Debug, Clone, Copy)]
struct Tally {
    inliers: usize,
    /// Points beyond the band on the normal's side.
    above: usize,
    /// Points beyond the band on the other side.
    below: usize,
}

/// Judges planes against the subsample.
struct Scorer<'a> {
    points: &'a [V3],
    threshold: f64,
    band: f64,
    min_inliers: usize,
    one_side: f64,
}

impl Scorer<'_> {
    fn tally(&self, plane: &Plane) -> Tally {
        // Branch-free counts (the band is wider than the threshold), which vectorise.
        let (inliers, above, below) =
            self.points
                .iter()
                .fold((0usize, 0usize, 0usize), |(i, a, b), &p| {
                    let d = plane.distance(p);
                    (
                        i + usize::from(d.abs() <= self.threshold),
                        a + usize::from(d > self.band),
                        b + usize::from(d < -self.band),
                    )
                });
        Tally {
            inliers,
            above,
            below,
        }
    }

    /// Enough inliers, and the rest beyond the band on one side.
    fn qualifies(&self, t: &Tally) -> bool {
        let off = t.above + t.below;
        t.inliers >= self.min_inliers && t.above.max(t.below) as f64 >= self.one_side * off as f64
    }

    fn on_band(&self, plane: &Plane, p: V3) -> bool {
        plane.distance(p).abs() <= self.band
    }

    /// The least-squares plane of `plane`'s inliers (itself when they are fewer than three).
    fn refine(&self, plane: &Plane) -> Plane {
        let inliers: Vec<V3> = self
            .points
            .iter()
            .copied()
            .filter(|&p| plane.distance(p).abs() <= self.threshold)
            .collect();
        if inliers.len() < 3 {
            return *plane;
        }
        let count = inliers.len() as f64;
        let sum = inliers.iter().fold([0.0; 3], |s, p| add(s, *p));
        let centre = sum.map(|s| s / count);
        let mut cov = [[0.0; 3]; 3];
        for p in &inliers {
            let d = sub(*p, centre);
            for (row, &di) in cov.iter_mut().zip(&d) {
                for (c, &dj) in row.iter_mut().zip(&d) {
                    *c += di * dj;
                }
            }
        }
        let normal = smallest_eigenvector(cov);
        if !normal.iter().all(|c| c.is_finite()) {
            return *plane;
        }
        // Keep the hypothesis's orientation, so the tally's sides stay comparable.
        let normal = if dot(normal, plane.normal) < 0.0 {
            normal.map(|c| -c)
        } else {
            normal
        };
        Plane {
            normal,
            offset: dot(normal, centre),
        }
    }

    /// Share of `plane`'s inliers outside the shadow of the points beyond the band.
    fn outside_shadow(&self, plane: &Plane, cell: f64) -> f64 {
        let helper = if plane.normal[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let e1 = normalize(cross(plane.normal, helper));
        let e2 = cross(plane.normal, e1);
        let key = |p: V3| {
            (
                (dot(p, e1) / cell).floor() as i64,
                (dot(p, e2) / cell).floor() as i64,
            )
        };
        let shadow: HashSet<(i64, i64)> = self
            .points
            .iter()
            .filter(|&&p| !self.on_band(plane, p))
            .map(|&p| key(p))
            .collect();
        let (inliers, outside) = self
            .points
            .iter()
            .filter(|&&p| plane.distance(p).abs() <= self.threshold)
            .fold((0usize, 0usize), |(n, out), &p| {
                (n + 1, out + usize::from(!shadow.contains(&key(p))))
            });
        if inliers == 0 {
            0.0
        } else {
            outside as f64 / inliers as f64
        }
    }
}

/// Eigenvector of the smallest eigenvalue of a symmetric 3 × 3 matrix, by cyclic Jacobi
/// rotations.
fn smallest_eigenvector(mut a: [[f64; 3]; 3]) -> V3 {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..JACOBI_SWEEPS {
        let off = a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2);
        let diagonal = a[0][0].powi(2) + a[1][1].powi(2) + a[2][2].powi(2);
        if off <= 1e-30 * diagonal {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            // The rotation in the (p, q) plane that zeroes a[p][q]: A ← Jᵀ A J, V ← V J.
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            let rotate = |x: f64, y: f64| (c * x - s * y, s * x + c * y);
            for row in &mut a {
                (row[p], row[q]) = rotate(row[p], row[q]);
            }
            let (rp, rq) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| rotate(rp[k], rq[k]).0);
            a[q] = std::array::from_fn(|k| rotate(rp[k], rq[k]).1);
            for row in &mut v {
                (row[p], row[q]) = rotate(row[p], row[q]);
            }
        }
    }
    let k = (0..3)
        .min_by(|&i, &j| a[i][i].total_cmp(&a[j][j]))
        .unwrap_or(0);
    [v[0][k], v[1][k], v[2][k]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal, UnitSphere};

    /// Points per unit area of the synthetic scans.
    const DENSITY: f64 = 2500.0;

    fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    /// Uniform random points on the rectangle `lo`–`hi` of the plane `axis = at`, with Gaussian
    /// noise of `sigma` along the axis.
    fn face(
        lo: [f64; 2],
        hi: [f64; 2],
        axis: usize,
        at: f64,
        sigma: f64,
        r: &mut ChaCha8Rng,
    ) -> Vec<Point> {
        let n = (DENSITY * (hi[0] - lo[0]) * (hi[1] - lo[1])).round() as usize;
        let noise = Normal::new(0.0, sigma).unwrap();
        (0..n)
            .map(|_| {
                let (u, v) = (r.random_range(lo[0]..hi[0]), r.random_range(lo[1]..hi[1]));
                let mut p = [0.0; 3];
                let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
                p[axis] = at + noise.sample(r);
                p[a] = u;
                p[b] = v;
                p.map(|c| c as f32)
            })
            .collect()
    }

    /// The faces of the box `lo`–`hi`, the bottom one only when `bottom`.
    fn boxed(lo: V3, hi: V3, bottom: bool, r: &mut ChaCha8Rng) -> Vec<Point> {
        let mut points = Vec::new();
        for axis in 0..3 {
            let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
            for (at, keep) in [(lo[axis], axis != 2 || bottom), (hi[axis], true)] {
                if keep {
                    points.extend(face([lo[a], lo[b]], [hi[a], hi[b]], axis, at, 0.0, r));
                }
            }
        }
        points
    }

    /// A 6 × 6 table at z = 0 (noise σ 0.002, a fifth of the spacing) and a 2 × 2 × 2 box on it.
    fn box_on_table(r: &mut ChaCha8Rng) -> (Vec<Point>, Vec<Point>) {
        let table = face([-3.0, -3.0], [3.0, 3.0], 2, 0.0, 0.002, r);
        let part = boxed([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0], false, r);
        (table, part)
    }

    /// How many of `points` are in `rest`, assuming both keep their order.
    fn kept(points: &[Point], rest: &[Point]) -> usize {
        let rest: HashSet<[u32; 3]> = rest.iter().map(|p| p.map(f32::to_bits)).collect();
        points
            .iter()
            .filter(|p| rest.contains(&p.map(f32::to_bits)))
            .count()
    }

    fn angle_deg(a: [f32; 3], b: V3) -> f64 {
        dot(a.map(f64::from), b)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    }

    #[test]
    fn plane_under_a_box_is_found_and_removed() {
        let mut r = rng(1);
        let (table, part) = box_on_table(&mut r);
        let cloud = [table.clone(), part.clone()].concat();
        let (rest, fit) = remove_support_plane(&cloud, &PlaneOptions::default(), &mut r).unwrap();
        let fit = fit.expect("the table is found");
        assert!(
            angle_deg(fit.normal, [0.0, 0.0, 1.0]) < 2.0,
            "{:?}",
            fit.normal
        );
        assert!(fit.offset.abs() < 0.005, "{}", fit.offset);
        assert_eq!(rest.len() + fit.inliers.len(), cloud.len());
        let table_left = kept(&table, &rest) as f64 / table.len() as f64;
        let part_lost = 1.0 - kept(&part, &rest) as f64 / part.len() as f64;
        assert!(table_left <= 0.05, "{table_left} of the table left");
        assert!(part_lost <= 0.01, "{part_lost} of the part lost");
    }

    #[test]
    fn plane_tilted_and_moved_is_found() {
        let mut r = rng(2);
        let (table, part) = box_on_table(&mut r);
        let axis = normalize([1.0, 2.0, 0.5]);
        let (c, s) = (35f64.to_radians().cos(), 35f64.to_radians().sin());
        // Rodrigues' rotation about `axis`, then a shift.
        let turn = |p: V3| {
            let k = cross(axis, p);
            let along = dot(axis, p) * (1.0 - c);
            [0, 1, 2].map(|i| p[i] * c + k[i] * s + axis[i] * along)
        };
        let moved = |pts: &[Point]| -> Vec<Point> {
            pts.iter()
                .map(|p| {
                    let q = turn(p.map(f64::from));
                    [q[0] + 100.0, q[1] - 50.0, q[2] + 20.0].map(|c| c as f32)
                })
                .collect()
        };
        let (table, part) = (moved(&table), moved(&part));
        let cloud = [table.clone(), part.clone()].concat();
        let (rest, fit) = remove_support_plane(&cloud, &PlaneOptions::default(), &mut r).unwrap();
        let fit = fit.expect("the tilted table is found");
        assert!(
            angle_deg(fit.normal, turn([0.0, 0.0, 1.0])) < 2.0,
            "{:?}",
            fit.normal
        );
        assert!(kept(&table, &rest) as f64 <= 0.05 * table.len() as f64);
        assert!(kept(&part, &rest) as f64 >= 0.99 * part.len() as f64);
    }

    #[test]
    fn plane_is_absent_from_a_sphere() {
        let mut r = rng(3);
        let sphere: Vec<Point> = (0..30_000)
            .map(|_| {
                let p: [f64; 3] = UnitSphere.sample(&mut r);
                p.map(|c| c as f32)
            })
            .collect();
        let (rest, fit) = remove_support_plane(&sphere, &PlaneOptions::default(), &mut r).unwrap();
        assert_eq!((rest.len(), fit), (sphere.len(), None));
    }

    #[test]
    fn plane_pierced_by_the_part_is_not_its_support() {
        // A sheet with a box on it is a table; with a box below it too, the sheet cuts through
        // the part (a plate with material on both faces) and is refused.
        let mut r = rng(4);
        let sheet = face([-3.0, -3.0], [3.0, 3.0], 2, 0.0, 0.0, &mut r);
        let above = boxed([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0], false, &mut r);
        let below = boxed([-1.0, -1.0, -2.0], [1.0, 1.0, 0.0], true, &mut r);
        let options = PlaneOptions::default();
        let on_top = [sheet.clone(), above.clone()].concat();
        assert!(support_plane(&on_top, &options, &mut r).unwrap().is_some());
        let through = [sheet, above, below].concat();
        assert_eq!(support_plane(&through, &options, &mut r).unwrap(), None);
    }

    #[test]
    fn plane_of_a_lone_part_is_none() {
        // Every face of a box or a plate has the rest of the part on one side of its plane, so
        // one-sidedness alone takes the largest as support; the shadow test refuses it, for the
        // rest of the part lies over it.
        let mut r = rng(5);
        let plate = boxed([-2.0, -2.0, 0.0], [2.0, 2.0, 0.1], true, &mut r);
        let cube = boxed([0.0; 3], [2.0, 1.5, 1.0], true, &mut r);
        let options = PlaneOptions::default();
        for part in [&plate, &cube] {
            assert_eq!(support_plane(part, &options, &mut r).unwrap(), None);
        }
        let one_sided_only = PlaneOptions {
            min_outside: 0.0,
            ..options
        };
        let face = support_plane(&cube, &one_sided_only, &mut r)
            .unwrap()
            .unwrap();
        // The top or the bottom, its normal into the box.
        let up = angle_deg(face.normal, [0.0, 0.0, 1.0]);
        assert!(
            !(2.0..=178.0).contains(&up),
            "{:?} is not a 2 × 1.5 face",
            face.normal
        );
    }

    #[test]
    fn plane_search_rejects_bad_input_without_panicking() {
        let mut r = rng(6);
        let options = PlaneOptions::default();
        assert_eq!(
            support_plane(&[], &options, &mut r),
            Err(PlaneError::Cloud(CloudError::Empty))
        );
        let nan = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, f32::NAN, 0.0]];
        assert_eq!(
            remove_support_plane(&nan, &options, &mut r).err(),
            Some(PlaneError::Cloud(CloudError::NonFinite { index: 2 }))
        );
        assert_eq!(support_plane(&nan[..2], &options, &mut r), Ok(None));
        assert_eq!(support_plane(&[[1.0; 3]; 100], &options, &mut r), Ok(None));
        let line: Vec<Point> = (0..500)
            .map(|i| [i as f32, 2.0 * i as f32, -(i as f32)])
            .collect();
        assert!(support_plane(&line, &options, &mut r).is_ok());
        let d = PlaneOptions::default;
        for bad in [
            PlaneOptions {
                iterations: 0,
                ..d()
            },
            PlaneOptions {
                threshold: f64::NAN,
                ..d()
            },
            PlaneOptions {
                threshold: 0.0,
                ..d()
            },
            PlaneOptions {
                one_side: 0.3,
                ..d()
            },
            PlaneOptions {
                one_side: f64::NAN,
                ..d()
            },
            PlaneOptions {
                side_band: 0.5,
                ..d()
            },
            PlaneOptions {
                min_inliers: 0.0,
                ..d()
            },
            PlaneOptions {
                min_inliers: 1.5,
                ..d()
            },
            PlaneOptions {
                min_outside: -0.1,
                ..d()
            },
            PlaneOptions {
                max_sample: 2,
                ..d()
            },
        ] {
            assert!(
                matches!(
                    support_plane(&line, &bad, &mut r),
                    Err(PlaneError::InvalidOption(_))
                ),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn plane_fit_repeats_for_a_seed() {
        let (table, part) = box_on_table(&mut rng(7));
        let cloud = [table, part].concat();
        let options = PlaneOptions {
            max_sample: 20_000,
            ..PlaneOptions::default()
        };
        let a = support_plane(&cloud, &options, &mut rng(8)).unwrap();
        assert!(a.is_some());
        assert_eq!(a, support_plane(&cloud, &options, &mut rng(8)).unwrap());
    }

    #[test]
    fn plane_normal_is_the_smallest_eigenvector() {
        // R diag(3, 2, 0.5) Rᵀ for a rotation R: the smallest eigenvalue's vector is R's third
        // column.
        let (c, s) = (0.6f64, 0.8f64);
        let rot = [
            [c, -s, 0.0],
            [s * 0.6, c * 0.6, -0.8],
            [s * 0.8, c * 0.8, 0.6],
        ];
        let lambda = [3.0, 2.0, 0.5];
        let m: [[f64; 3]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..3).map(|k| rot[i][k] * lambda[k] * rot[j][k]).sum())
        });
        let v = smallest_eigenvector(m);
        let want = [rot[0][2], rot[1][2], rot[2][2]];
        assert!(
            (dot(v, want).abs() - 1.0).abs() < 1e-12,
            "{v:?} vs {want:?}"
        );
        assert_eq!(
            smallest_eigenvector([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 5.0]]),
            [0.0, 1.0, 0.0]
        );
    }

    #[test]
    fn plane_options_round_trip_through_json() {
        let options = PlaneOptions {
            iterations: 100,
            ..PlaneOptions::default()
        };
        let json = serde_json::to_string(&options).unwrap();
        assert_eq!(
            serde_json::from_str::<PlaneOptions>(&json).unwrap(),
            options
        );
        assert_eq!(
            serde_json::from_str::<PlaneOptions>("{}").unwrap(),
            PlaneOptions::default()
        );
    }
}
