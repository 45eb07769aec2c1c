//! PF-Net's viewpoint crop: the benchmark's way of making a partial scan.
//!
//! PF-Net (Train_PFNet.py) picks one of five fixed viewpoints and removes the points of the
//! (unit-sphere) shape nearest to it: 512 of 2048 for the benchmark. The removed points are the
//! ground truth of the missing region; the network sees the rest.

use super::{Point, PointCloud, dist_sq};

/// The five viewpoints of PF-Net's training and test protocol.
pub const PFNET_VIEWPOINTS: [Point; 5] = [
    [1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 1.0],
    [-1.0, 0.0, 0.0],
    [-1.0, 1.0, 0.0],
];

/// A cloud split into what the scanner kept and what the crop removed.
#[derive(Debug, Clone, PartialEq)]
pub struct Crop {
    /// Points kept (the partial scan), in their original order.
    pub partial: PointCloud,
    /// Points removed (the missing region), nearest to the viewpoint first.
    pub missing: PointCloud,
}

impl Crop {
    /// Share of the original points that were removed.
    pub fn missing_ratio(&self) -> f64 {
        let total = self.partial.len() + self.missing.len();
        if total == 0 {
            0.0
        } else {
            self.missing.len() as f64 / total as f64
        }
    }
}

/// Removes the `remove` points nearest to `viewpoint` (all of them when `remove` exceeds the
/// cloud). Ties are broken by index, so the crop is deterministic.
pub fn viewpoint_crop(cloud: &PointCloud, viewpoint: Point, remove: usize) -> Crop {
    let mut order: Vec<usize> = (0..cloud.len()).collect();
    let remove = remove.min(cloud.len());
    let d: Vec<f32> = cloud
        .points
        .iter()
        .map(|p| dist_sq(p, &viewpoint))
        .collect();
    let by_distance = |a: &usize, b: &usize| d[*a].total_cmp(&d[*b]).then(a.cmp(b));
    if remove < order.len() && remove > 0 {
        order.select_nth_unstable_by(remove, by_distance);
    }
    let (removed, kept) = order.split_at_mut(remove);
    removed.sort_unstable_by(by_distance);
    kept.sort_unstable();
    Crop {
        partial: cloud.select(kept),
        missing: cloud.select(removed),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn removes_the_nearest_points_to_the_viewpoint() {
        let pts: Vec<Point> = (0..100).map(|i| [i as f32 / 100.0, 0.0, 0.0]).collect();
        let cloud = PointCloud::from_points(pts);
        let crop = viewpoint_crop(&cloud, [1.0, 0.0, 0.0], 25);
        assert_eq!(crop.missing.len(), 25);
        assert_eq!(crop.partial.len(), 75);
        assert_eq!(crop.missing.points[0], [0.99, 0.0, 0.0]);
        assert!(crop.missing.points.iter().all(|p| p[0] >= 0.75));
        assert!(crop.partial.points.iter().all(|p| p[0] < 0.75));
        assert!((crop.missing_ratio() - 0.25).abs() < 1e-12);
    }

    #[test]
    fn removing_more_than_exists_takes_everything() {
        let cloud = PointCloud::from_points(vec![[0.0; 3], [1.0; 3]]);
        let crop = viewpoint_crop(&cloud, PFNET_VIEWPOINTS[0], 10);
        assert!(crop.partial.is_empty());
        assert_eq!(crop.missing.len(), 2);
    }
}
