//! The geometry of one answer, computed once: a scan (the model's input points) and the
//! prediction made for it, each point's distance to the nearest point of the other cloud and
//! of its own. Every question the service asks of an answer reads it — the surface filter
//! (which predicted points repeat the scan), the hole gate's shares, the reference-free
//! signals (seam gap, density, coverage) — so no nearest-neighbour pass runs twice.
//!
//! A predicted point is *on the surface* at factor `k` when an observed point lies within `k`
//! times the scan's spacing (its points' median distance to their nearest other point). It is a
//! *stray* at factor `f` when its [`STRAY_NEIGHBOURS`]-th nearest other predicted point lies
//! farther than `f` times the median of that distance over the prediction: a point the network
//! left alone, away from the surface it drew.

use super::Point;
use super::knn::{KnnError, NearestIndex, mutual_nearest_dist_sq};

/// The neighbour whose distance tells a stray from the prediction's surface.
pub const STRAY_NEIGHBOURS: usize = 8;

/// A scan and its prediction with the nearest distances between and within them.
#[derive(Debug, Clone, PartialEq)]
pub struct AnswerGeometry {
    observed: Vec<Point>,
    predicted: Vec<Point>,
    /// The observed points' median neighbour spacing.
    spacing: f32,
    /// Each observed point's distance to its nearest other observed point.
    observed_spacing: Vec<f32>,
    /// Each predicted point's distance to its nearest other predicted point.
    predicted_spacing: Vec<f32>,
    /// Each predicted point's squared distance to the nearest observed point.
    predicted_to_scan_sq: Vec<f32>,
    /// Each observed point's squared distance to the nearest predicted point.
    scan_to_predicted_sq: Vec<f32>,
}

impl AnswerGeometry {
    /// Measures `observed` against `predicted`: one index of each cloud for its own spacing,
    /// one two-way pass between them. Fails on an empty or non-finite cloud.
    pub fn new(observed: &[Point], predicted: &[Point]) -> Result<Self, KnnError> {
        let (predicted_to_scan_sq, scan_to_predicted_sq) =
            mutual_nearest_dist_sq(predicted, observed)?;
        let observed_spacing = NearestIndex::new(observed)?.self_spacing(observed);
        let predicted_spacing = NearestIndex::new(predicted)?.self_spacing(predicted);
        let mut sorted = observed_spacing.clone();
        let mid = sorted.len() / 2;
        let (_, median, _) = sorted.select_nth_unstable_by(mid, f32::total_cmp);
        Ok(Self {
            observed: observed.to_vec(),
            predicted: predicted.to_vec(),
            spacing: *median,
            observed_spacing,
            predicted_spacing,
            predicted_to_scan_sq,
            scan_to_predicted_sq,
        })
    }

    /// The observed points.
    pub fn observed(&self) -> &[Point] {
        &self.observed
    }

    /// The predicted points.
    pub fn predicted(&self) -> &[Point] {
        &self.predicted
    }

    /// The observed points' median neighbour spacing.
    pub fn spacing(&self) -> f32 {
        self.spacing
    }

    /// Each predicted point's squared distance to the nearest observed point.
    pub fn predicted_to_scan_sq(&self) -> &[f32] {
        &self.predicted_to_scan_sq
    }

    /// For each predicted point, whether it lies off the surface (farther than `k` × the
    /// spacing from every observed point); `k ≤ 0` keeps every point.
    pub fn off(&self, k: f32) -> Vec<bool> {
        if k <= 0.0 {
            return vec![true; self.predicted.len()];
        }
        let limit = k * self.spacing;
        self.predicted_to_scan_sq
            .iter()
            .map(|&d| d > limit * limit)
            .collect()
    }

    /// For each predicted point, whether it is a stray at factor `f` (see the module docs);
    /// `f ≤ 0`, or a prediction of at most [`STRAY_NEIGHBOURS`] points, has none.
    pub fn strays(&self, f: f32) -> Vec<bool> {
        let n = self.predicted.len();
        if f <= 0.0 || n <= STRAY_NEIGHBOURS {
            return vec![false; n];
        }
        // The cloud passed `new`'s checks, so its index builds.
        let Ok(index) = NearestIndex::new(&self.predicted) else {
            return vec![false; n];
        };
        // The query's own point comes back first (distance 0), so k + 1 neighbours.
        let kth: Vec<f32> = self
            .predicted
            .iter()
            .map(|p| {
                index
                    .k_nearest(p, STRAY_NEIGHBOURS + 1)
                    .last()
                    .map_or(0.0, |&(_, d)| d.sqrt())
            })
            .collect();
        let mut sorted = kth.clone();
        let (_, median, _) = sorted.select_nth_unstable_by(n / 2, f32::total_cmp);
        let limit = f * *median;
        kth.iter().map(|&d| d > limit).collect()
    }

    /// Share of the prediction on the surface at factor `k` (0 for `k ≤ 0`).
    pub fn share_on(&self, k: f32) -> f32 {
        if k <= 0.0 {
            return 0.0;
        }
        let on = self.off(k).iter().filter(|&&o| !o).count();
        on as f32 / self.predicted.len() as f32
    }

    /// Share of the observed points within `k` × the spacing of a predicted point: how much
    /// of the scan the prediction covers (0 for `k ≤ 0`).
    pub fn covered_by(&self, k: f32) -> f32 {
        if k <= 0.0 {
            return 0.0;
        }
        let limit = k * self.spacing;
        let covered = self
            .scan_to_predicted_sq
            .iter()
            .filter(|&&d| d <= limit * limit)
            .count();
        covered as f32 / self.observed.len() as f32
    }

    /// Each point's distance to its nearest other point in the completed cloud (the observed
    /// points, then the predicted ones): the nearer of its own cloud's and the other's.
    pub fn completed_spacing(&self) -> Vec<f32> {
        // A cloud of one point has no other point of its own (its own spacing reads 0).
        let nearer = |own: &[f32], other_sq: &[f32]| -> Vec<f32> {
            let alone = own.len() == 1;
            own.iter()
                .zip(other_sq)
                .map(|(&s, &d)| if alone { d.sqrt() } else { s.min(d.sqrt()) })
                .collect::<Vec<f32>>()
        };
        let mut spacing = nearer(&self.observed_spacing, &self.scan_to_predicted_sq);
        spacing.extend(nearer(&self.predicted_spacing, &self.predicted_to_scan_sq));
        spacing
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 20 × 20 grid of spacing 0.1 in the plane z = 0.
    fn plane() -> Vec<Point> {
        (0..400)
            .map(|i| [(i % 20) as f32 * 0.1, (i / 20) as f32 * 0.1, 0.0])
            .collect()
    }

    #[test]
    fn points_near_the_scan_are_on_its_surface() {
        // On a grid point, between grid points (0.07 away), 0.15 and 0.5 above the plane.
        let predicted = [
            [0.5, 0.5, 0.0],
            [0.55, 0.55, 0.0],
            [0.5, 0.5, 0.15],
            [1.0, 1.0, 0.5],
        ];
        let g = AnswerGeometry::new(&plane(), &predicted).unwrap();
        assert_eq!(g.off(1.0), [false, false, true, true]);
        // Twice the spacing reaches 0.15 above the plane.
        assert_eq!(g.off(2.0), [false, false, false, true]);
        // k = 0 keeps everything.
        assert_eq!(g.off(0.0), [true; 4]);
        assert!(AnswerGeometry::new(&[], &predicted).is_err());
        assert!(AnswerGeometry::new(&plane(), &[]).is_err());
        assert!(AnswerGeometry::new(&plane(), &[[f32::NAN; 3]]).is_err());
    }

    #[test]
    fn a_point_far_from_the_rest_of_the_prediction_is_a_stray() {
        // A 6 × 6 grid of spacing 0.1 above the plane, one point 1.0 away from it, one beside it.
        let mut predicted: Vec<Point> = (0..36)
            .map(|i| [(i % 6) as f32 * 0.1, (i / 6) as f32 * 0.1, 1.0])
            .collect();
        predicted.push([0.25, 0.25, 2.0]);
        predicted.push([0.6, 0.25, 1.0]);
        let g = AnswerGeometry::new(&plane(), &predicted).unwrap();
        let strays = g.strays(2.0);
        assert!(strays[36], "the far point");
        assert_eq!(strays.iter().filter(|&&s| s).count(), 1, "{strays:?}");
        assert_eq!(g.strays(0.0), vec![false; 38]);
        // Too few points to tell a stray.
        let few = AnswerGeometry::new(&plane(), &predicted[30..]).unwrap();
        assert_eq!(few.strays(2.0), vec![false; 8]);
    }

    #[test]
    fn shares_read_the_prediction_against_the_scan_both_ways() {
        let observed = plane();
        // Half the prediction on the plane, half far above it.
        let predicted: Vec<Point> = (0..10)
            .map(|i| [0.1 * i as f32, 0.0, if i % 2 == 0 { 0.0 } else { 5.0 }])
            .collect();
        let g = AnswerGeometry::new(&observed, &predicted).unwrap();
        assert!((g.spacing() - 0.1).abs() < 1e-6);
        assert_eq!(g.share_on(1.0), 0.5);
        assert_eq!(g.share_on(0.0), 0.0);
        // The observed points within 1.5 spacings of a predicted point, counted by brute force.
        let covered = g.covered_by(1.5);
        let expected = observed
            .iter()
            .filter(|o| {
                predicted
                    .iter()
                    .any(|p| (0..3).map(|i| (o[i] - p[i]).powi(2)).sum::<f32>() <= 0.15f32.powi(2))
            })
            .count() as f32
            / 400.0;
        assert_eq!(covered, expected);
        assert!(covered > 0.0 && covered < 0.1, "{covered}");
        assert_eq!(g.covered_by(0.0), 0.0);
    }

    /// The completed cloud's spacing from the parts is the spacing an index of the whole
    /// completed cloud gives, bit for bit, duplicates included.
    #[test]
    fn the_completed_spacing_is_the_spacing_of_the_union() {
        let observed = plane();
        let mut predicted: Vec<Point> = (0..50)
            .map(|i| {
                [
                    0.037 * i as f32,
                    0.5 + 0.011 * i as f32,
                    0.02 * (i % 7) as f32,
                ]
            })
            .collect();
        predicted.push(observed[7]);
        predicted.push(predicted[3]);
        let g = AnswerGeometry::new(&observed, &predicted).unwrap();
        let completed: Vec<Point> = observed.iter().chain(&predicted).copied().collect();
        let whole = NearestIndex::new(&completed)
            .unwrap()
            .self_spacing(&completed);
        assert_eq!(g.completed_spacing(), whole);
        assert_eq!(
            g.completed_spacing()[7],
            0.0,
            "a predicted point repeats it"
        );
        // A single predicted point's nearest other point is observed.
        let one = AnswerGeometry::new(&observed, &predicted[..1]).unwrap();
        let completed: Vec<Point> = observed.iter().chain(&predicted[..1]).copied().collect();
        let whole = NearestIndex::new(&completed).unwrap();
        assert_eq!(one.completed_spacing(), whole.self_spacing(&completed));
    }
}
