//! PF-Net normalisation (subtract the centroid, divide by the largest norm) as an invertible
//! [`Transform`], so every answer can go back to the caller's units; optionally turned into the
//! cloud's principal frame ([`Transform::principal`]), which is the same for every pose of the
//! cloud.

use super::{CloudError, Point, PointCloud};
use serde::{Deserialize, Serialize};

/// A similarity transform `p ↦ axes · (p − centroid) / scale`, with its inverse.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Centroid of the fitted cloud, in its original units.
    pub centroid: [f64; 3],
    /// Largest distance from the centroid, in the original units (> 0).
    pub scale: f64,
    /// The normalised frame's axes in the original coordinates, one per row (a proper
    /// rotation; the identity for PF-Net's normalisation).
    #[serde(default = "identity_axes")]
    pub axes: [[f64; 3]; 3],
}

/// The identity rotation's rows.
const IDENTITY_AXES: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn identity_axes() -> [[f64; 3]; 3] {
    IDENTITY_AXES
}

/// What the caller knows of a scan's pose, which picks the frame a principal-frame model reads
/// the scan in ([`Transform::hinted`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseHint {
    /// Nothing: the scan's principal frame ([`Transform::principal`]).
    #[default]
    None,
    /// A fixture holds the part in its canonical pose (z up, x along the part): the scan's own
    /// axes ([`Transform::fit`]).
    Canonical,
    /// The upward direction (against gravity) in the scan's coordinates: the upright frame
    /// ([`Transform::upright`]).
    Up([f64; 3]),
}

impl Transform {
    /// The identity transform.
    pub const IDENTITY: Transform = Transform {
        centroid: [0.0; 3],
        scale: 1.0,
        axes: IDENTITY_AXES,
    };

    /// Fits PF-Net's `pc_normalize` to `points`: afterwards they lie in the unit sphere with
    /// their centroid at the origin and at least one point on the sphere.
    pub fn fit(points: &[Point]) -> Result<Transform, CloudError> {
        if points.is_empty() {
            return Err(CloudError::Empty);
        }
        let mut sum = [0.0f64; 3];
        for (index, p) in points.iter().enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(CloudError::NonFinite { index });
            }
            for k in 0..3 {
                sum[k] += f64::from(p[k]);
            }
        }
        let n = points.len() as f64;
        let centroid = sum.map(|s| s / n);
        let scale = points
            .iter()
            .map(|p| {
                (0..3)
                    .map(|k| (f64::from(p[k]) - centroid[k]).powi(2))
                    .sum::<f64>()
            })
            .fold(0.0f64, f64::max)
            .sqrt();
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(CloudError::Degenerate);
        }
        Ok(Transform {
            centroid,
            scale,
            axes: IDENTITY_AXES,
        })
    }

    /// [`Transform::fit`] turned into the cloud's principal frame: the axes are the
    /// eigenvectors of the points' covariance, largest variance first, each pointing to the
    /// side its third moment is positive on (the side that holds the far points); when that
    /// makes a reflection, the axis with the weakest standardised third moment is turned
    /// round. Turning the cloud turns the frame with it, so the normalised points are the
    /// same for every pose of the cloud (up to the sign of an axis without a third moment).
    pub fn principal(points: &[Point]) -> Result<Transform, CloudError> {
        let base = Transform::fit(points)?;
        let centred: Vec<[f64; 3]> = points.iter().map(|p| base.centred(p)).collect();
        let (variances, mut axes) = symmetric_eigen(covariance(&centred));
        // Standardised: the third moment over the variance's 3/2 power.
        let skew: [f64; 3] = std::array::from_fn(|k| {
            orient(&mut axes[k], &centred).abs() / variances[k].max(f64::MIN_POSITIVE).powf(1.5)
        });
        if dot(cross(axes[0], axes[1]), axes[2]) < 0.0 {
            let weakest = (0..3)
                .min_by(|&a, &b| skew[a].total_cmp(&skew[b]))
                .unwrap_or(2);
            axes[weakest] = axes[weakest].map(|x| -x);
        }
        Ok(Transform { axes, ..base })
    }

    /// [`Transform::fit`] turned into the cloud's upright frame: z along `up` (in the cloud's
    /// coordinates), x the principal axis of the points' spread across it, pointing to the side
    /// of its positive third moment, y completing a right-handed frame. Turning the cloud about
    /// `up` (a part on a turntable) turns the frame with it.
    pub fn upright(points: &[Point], up: [f64; 3]) -> Result<Transform, CloudError> {
        let length = dot(up, up).sqrt();
        if !(length > 0.0 && length.is_finite()) {
            return Err(CloudError::BadDirection);
        }
        let z = up.map(|c| c / length);
        let base = Transform::fit(points)?;
        let across: Vec<[f64; 3]> = points
            .iter()
            .map(|p| {
                let d = base.centred(p);
                let h = dot(d, z);
                [d[0] - h * z[0], d[1] - h * z[1], d[2] - h * z[2]]
            })
            .collect();
        let (_, horizontal) = symmetric_eigen(covariance(&across));
        let mut x = horizontal[0];
        orient(&mut x, &across);
        Ok(Transform {
            axes: [x, cross(z, x), z],
            ..base
        })
    }

    /// The frame `hint` picks for a principal-frame model: the principal frame without a hint,
    /// the scan's axes for a canonical pose, the upright frame for a known `up`.
    pub fn hinted(points: &[Point], hint: PoseHint) -> Result<Transform, CloudError> {
        match hint {
            PoseHint::None => Transform::principal(points),
            PoseHint::Canonical => Transform::fit(points),
            PoseHint::Up(up) => Transform::upright(points, up),
        }
    }

    /// `p` less the centroid, in the original units.
    fn centred(&self, p: &Point) -> [f64; 3] {
        [0, 1, 2].map(|k| f64::from(p[k]) - self.centroid[k])
    }

    /// Maps a point from the original units into the normalised frame.
    #[inline]
    pub fn apply(&self, p: Point) -> Point {
        let d = [0, 1, 2].map(|k| (f64::from(p[k]) - self.centroid[k]) / self.scale);
        self.axes.map(|row| dot(row, d) as f32)
    }

    /// Maps a normalised point back to the original units.
    #[inline]
    pub fn invert(&self, p: Point) -> Point {
        let q = p.map(f64::from);
        let a = self.axes;
        [0, 1, 2].map(|k| {
            let turned = a[0][k] * q[0] + a[1][k] * q[1] + a[2][k] * q[2];
            (turned * self.scale + self.centroid[k]) as f32
        })
    }

    /// Maps every point of a cloud into the normalised frame (attributes are kept).
    pub fn apply_cloud(&self, cloud: &PointCloud) -> PointCloud {
        PointCloud {
            points: cloud.points.iter().map(|&p| self.apply(p)).collect(),
            attributes: cloud.attributes.clone(),
        }
    }
}

/// The (unnormalised) covariance of centred points.
fn covariance(centred: &[[f64; 3]]) -> [[f64; 3]; 3] {
    let mut m = [[0.0f64; 3]; 3];
    for d in centred {
        for (r, row) in m.iter_mut().enumerate() {
            for (c, cell) in row.iter_mut().enumerate() {
                *cell += d[r] * d[c];
            }
        }
    }
    m
}

/// Turns `axis` to the side where the points' third moment along it is positive; returns that
/// (signed, before the turn) third moment.
fn orient(axis: &mut [f64; 3], centred: &[[f64; 3]]) -> f64 {
    let moment: f64 = centred.iter().map(|&d| dot(*axis, d).powi(3)).sum();
    if moment < 0.0 {
        *axis = axis.map(|x| -x);
    }
    moment
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Eigenvalues (descending) and unit eigenvectors (one per row, in the same order) of a
/// symmetric 3×3 matrix, by cyclic Jacobi rotations.
fn symmetric_eigen(mut m: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    // Columns of `v` collect the rotations: m = v · diag · vᵀ at the end.
    let mut v = IDENTITY_AXES;
    for _sweep in 0..64 {
        let off = m[0][1].powi(2) + m[0][2].powi(2) + m[1][2].powi(2);
        let diagonal = m[0][0].powi(2) + m[1][1].powi(2) + m[2][2].powi(2);
        if off <= 1e-30 * diagonal || off == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if m[p][q] == 0.0 {
                continue;
            }
            let theta = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // m ← Jᵀ m J with J the rotation in the (p, q) plane.
            for row in m.iter_mut() {
                let (mkp, mkq) = (row[p], row[q]);
                row[p] = c * mkp - s * mkq;
                row[q] = s * mkp + c * mkq;
            }
            let (rp, rq) = (m[p], m[q]);
            m[p] = std::array::from_fn(|k| c * rp[k] - s * rq[k]);
            m[q] = std::array::from_fn(|k| s * rp[k] + c * rq[k]);
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| m[b][b].total_cmp(&m[a][a]));
    (
        order.map(|k| m[k][k]),
        order.map(|k| [v[0][k], v[1][k], v[2][k]]),
    )
}

/// Fits a [`Transform`] to a cloud and returns the normalised cloud with it.
pub fn normalize(cloud: &PointCloud) -> Result<(PointCloud, Transform), CloudError> {
    let t = Transform::fit(&cloud.points)?;
    Ok((t.apply_cloud(cloud), t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<Point> {
        vec![
            [1000.0, 2000.0, -50.0],
            [1200.0, 2100.0, -40.0],
            [1100.0, 1900.0, 10.0],
            [900.0, 2050.0, -80.0],
        ]
    }

    #[test]
    fn normalised_cloud_is_centred_in_the_unit_sphere() {
        let (n, t) = normalize(&PointCloud::from_points(sample())).unwrap();
        let norms: Vec<f64> = n
            .points
            .iter()
            .map(|p| p.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt())
            .collect();
        let max = norms.iter().cloned().fold(0.0, f64::max);
        assert!((max - 1.0).abs() < 1e-6, "max norm {max}");
        for k in 0..3 {
            let mean: f64 = n.points.iter().map(|p| f64::from(p[k])).sum::<f64>() / 4.0;
            assert!(mean.abs() < 1e-6);
        }
        assert!((t.centroid[0] - 1050.0).abs() < 1e-9);
    }

    #[test]
    fn inverse_restores_original_units() {
        let pts = sample();
        let t = Transform::fit(&pts).unwrap();
        for p in pts {
            let back = t.invert(t.apply(p));
            for k in 0..3 {
                assert!((back[k] - p[k]).abs() < 1e-3, "{back:?} vs {p:?}");
            }
        }
    }

    /// An asymmetric cloud: a dense long bar with a short spur, so every axis has a third moment.
    fn lopsided() -> Vec<Point> {
        let mut pts: Vec<Point> = (0..200)
            .map(|i| {
                let t = i as f32 / 200.0;
                [4.0 * t * t, 0.3 * (t * 9.0).sin(), 0.1 * t]
            })
            .collect();
        pts.extend((0..40).map(|i| [0.5, 0.02 * i as f32, 0.01 * (i * i) as f32 / 40.0]));
        pts
    }

    #[test]
    fn the_principal_frame_is_a_rotation_that_keeps_distances() {
        let pts = lopsided();
        let t = Transform::principal(&pts).unwrap();
        let a = t.axes;
        for r in 0..3 {
            for c in 0..3 {
                let d = dot(a[r], a[c]);
                assert!((d - f64::from(u8::from(r == c))).abs() < 1e-9, "{a:?}");
            }
        }
        assert!((dot(cross(a[0], a[1]), a[2]) - 1.0).abs() < 1e-9);
        let plain = Transform::fit(&pts).unwrap();
        for (p, q) in pts.iter().zip(&pts[1..]) {
            let turned = crate::cloud::dist_sq(&t.apply(*p), &t.apply(*q));
            let straight = crate::cloud::dist_sq(&plain.apply(*p), &plain.apply(*q));
            assert!((turned - straight).abs() < 1e-5, "{turned} vs {straight}");
            let back = t.invert(t.apply(*p));
            assert!(
                (0..3).all(|k| (back[k] - p[k]).abs() < 1e-5),
                "{back:?} vs {p:?}"
            );
        }
        // Largest variance first.
        let var = |k: usize| {
            pts.iter()
                .map(|p| f64::from(t.apply(*p)[k]).powi(2))
                .sum::<f64>()
        };
        assert!(var(0) > var(1) && var(1) > var(2));
    }

    #[test]
    fn a_turned_cloud_has_the_same_principal_coordinates() {
        let pts = lopsided();
        let reference: Vec<Point> = {
            let t = Transform::principal(&pts).unwrap();
            pts.iter().map(|&p| t.apply(p)).collect()
        };
        // Three rotations about different axes (row-major), applied about an offset origin.
        let (s, c) = (0.6f64.sin(), 0.6f64.cos());
        let turns = [
            [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        ];
        for r in turns {
            let turned: Vec<Point> = pts
                .iter()
                .map(|p| {
                    let q = p.map(f64::from);
                    r.map(|row| (dot(row, q) + 100.0) as f32)
                })
                .collect();
            let t = Transform::principal(&turned).unwrap();
            for (p, want) in turned.iter().zip(&reference) {
                let got = t.apply(*p);
                assert!(
                    (0..3).all(|k| (got[k] - want[k]).abs() < 1e-4),
                    "{got:?} vs {want:?}"
                );
            }
        }
    }

    #[test]
    fn the_upright_frame_keeps_up_and_follows_a_turn_about_it() {
        let pts = lopsided();
        let up = [0.0, 0.0, 2.0];
        let t = Transform::upright(&pts, up).unwrap();
        assert_eq!(t.axes[2], [0.0, 0.0, 1.0]);
        assert!((dot(cross(t.axes[0], t.axes[1]), t.axes[2]) - 1.0).abs() < 1e-9);
        let reference: Vec<Point> = pts.iter().map(|&p| t.apply(p)).collect();
        // A turn about z and a shift: the same upright coordinates.
        let (s, c) = (1.1f64.sin(), 1.1f64.cos());
        let turned: Vec<Point> = pts
            .iter()
            .map(|p| {
                let q = p.map(f64::from);
                [c * q[0] - s * q[1] + 7.0, s * q[0] + c * q[1], q[2] - 3.0].map(|x| x as f32)
            })
            .collect();
        let t2 = Transform::upright(&turned, up).unwrap();
        for (p, want) in turned.iter().zip(&reference) {
            let got = t2.apply(*p);
            assert!(
                (0..3).all(|k| (got[k] - want[k]).abs() < 1e-4),
                "{got:?} vs {want:?}"
            );
        }
        for bad in [[0.0; 3], [f64::NAN, 0.0, 1.0]] {
            assert_eq!(Transform::upright(&pts, bad), Err(CloudError::BadDirection));
        }
    }

    #[test]
    fn eigenvectors_of_a_diagonal_and_a_full_matrix() {
        let (values, vectors) =
            symmetric_eigen([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 2.0]]);
        assert_eq!(values, [3.0, 2.0, 1.0]);
        assert_eq!(vectors[0].map(f64::abs), [0.0, 1.0, 0.0]);
        let m = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 1.0]];
        let (values, vectors) = symmetric_eigen(m);
        for (lambda, v) in values.iter().zip(vectors) {
            let mv = m.map(|row| dot(row, v));
            assert!(
                (0..3).all(|k| (mv[k] - lambda * v[k]).abs() < 1e-12),
                "{mv:?}"
            );
        }
        let trace: f64 = values.iter().sum();
        assert!((trace - 8.0).abs() < 1e-12);
    }

    #[test]
    fn bad_clouds_are_errors() {
        assert_eq!(Transform::fit(&[]), Err(CloudError::Empty));
        assert_eq!(
            Transform::fit(&[[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]]),
            Err(CloudError::Degenerate)
        );
        assert_eq!(
            Transform::fit(&[[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0]]),
            Err(CloudError::NonFinite { index: 1 })
        );
    }
}
