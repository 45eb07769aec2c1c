//! Which predicted points add something to a scan: a completion of a scan with nothing
//! missing should not come back with points on the surface the scanner already saw. A
//! predicted point is *on the surface* when an observed point lies within `k` times the
//! observed points' median neighbour spacing.

use super::Point;
use super::knn::{KnnError, NearestIndex};

/// For each predicted point, whether it lies off the observed surface (farther than
/// `k` × the median spacing of `observed` from every observed point). `k ≤ 0` keeps every
/// point. Fails on an empty or non-finite `observed` cloud.
pub fn off_surface(observed: &[Point], predicted: &[Point], k: f32) -> Result<Vec<bool>, KnnError> {
    if k <= 0.0 || predicted.is_empty() {
        return Ok(vec![true; predicted.len()]);
    }
    let index = NearestIndex::new(observed)?;
    let mut spacing = index.self_spacing(observed);
    let mid = spacing.len() / 2;
    let (_, median, _) = spacing.select_nth_unstable_by(mid, f32::total_cmp);
    let limit = k * *median;
    Ok(index
        .nearest_dist_sq_batch(predicted)
        .into_iter()
        .map(|d| d > limit * limit)
        .collect())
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
        let observed = plane();
        // On a grid point, between grid points (0.07 away), 0.15 and 0.5 above the plane.
        let predicted = [
            [0.5, 0.5, 0.0],
            [0.55, 0.55, 0.0],
            [0.5, 0.5, 0.15],
            [1.0, 1.0, 0.5],
        ];
        let off = off_surface(&observed, &predicted, 1.0).unwrap();
        assert_eq!(off, [false, false, true, true]);
        // Twice the spacing reaches 0.15 above the plane.
        let off = off_surface(&observed, &predicted, 2.0).unwrap();
        assert_eq!(off, [false, false, false, true]);
        // k = 0 keeps everything; an empty prediction is fine.
        assert_eq!(off_surface(&observed, &predicted, 0.0).unwrap(), [true; 4]);
        assert!(off_surface(&observed, &[], 1.0).unwrap().is_empty());
        assert!(off_surface(&[], &predicted, 1.0).is_err());
    }
}
