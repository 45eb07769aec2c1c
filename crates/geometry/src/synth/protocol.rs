//! Test scans as a scanner delivers them rather than as the generator draws them: the part
//! turned before it is cut ([`Pose`]), cut toward one of PF-Net's viewpoints or a random
//! direction ([`Cut`]), Gaussian noise on the scan, and the dense truth of the missing surface
//! that millimetre errors are measured against ([`missing_surface`]).
//!
//! [`SampleStream::protocol_crop`](super::stream::SampleStream::protocol_crop) draws the same
//! part for an index as [`SampleStream::pfnet_crop`](super::stream::SampleStream::pfnet_crop),
//! so the tables of every protocol score the same parts and differ only in pose, cut and
//! noise; with the canonical pose, the viewpoint cut and no noise it is PF-Net's crop exactly.

use std::fmt;

use rand::Rng;
use rand_distr::{Distribution, Normal, UnitSphere};
use serde::{Deserialize, Serialize};

use super::SynthError;
use super::corrupt::{Corrupted, Corruption};
use crate::cloud::crop::PFNET_VIEWPOINTS;
use crate::cloud::knn::NearestIndex;
use crate::cloud::mesh::TriangleMesh;
use crate::cloud::normalize::Transform;
use crate::cloud::{Point, PointCloud};

/// How the part is turned before the cut, about its centroid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pose {
    /// As the generator builds it (z up, x along the part).
    #[default]
    Canonical,
    /// Turned about the vertical (z) axis by an angle uniform in [0, 360°).
    Yaw,
    /// A rotation uniform over SO(3).
    So3,
}

impl Pose {
    /// Every pose, in table order.
    pub const ALL: [Pose; 3] = [Pose::Canonical, Pose::Yaw, Pose::So3];

    /// The name on the command line and in table names.
    pub fn name(self) -> &'static str {
        match self {
            Pose::Canonical => "canonical",
            Pose::Yaw => "yaw",
            Pose::So3 => "so3",
        }
    }

    /// Draws the rotation of this pose.
    pub fn draw<R: Rng + ?Sized>(self, rng: &mut R) -> Rotation {
        match self {
            Pose::Canonical => Rotation::IDENTITY,
            Pose::Yaw => Rotation::about_z(rng.random::<f64>() * std::f64::consts::TAU),
            Pose::So3 => Rotation::uniform(rng),
        }
    }
}

/// Where the cut removes the part's points from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cut {
    /// The share nearest to one of PF-Net's five viewpoints (cycled over the parts), in the
    /// part's unit sphere.
    Viewpoints,
    /// The share nearest to a direction uniform on the unit sphere.
    Random,
}

impl Cut {
    /// Every cut, in table order.
    pub const ALL: [Cut; 2] = [Cut::Viewpoints, Cut::Random];

    /// The name on the command line and in table names.
    pub fn name(self) -> &'static str {
        match self {
            Cut::Viewpoints => "viewpoints",
            Cut::Random => "random",
        }
    }
}

/// One test protocol: pose, cut and noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScanProtocol {
    /// How the part is turned before the cut.
    pub pose: Pose,
    /// Where the cut is.
    pub cut: Cut,
    /// Gaussian noise on every coordinate of the scan, σ in scan radii (0: none).
    pub noise: f64,
}

impl ScanProtocol {
    /// PF-Net's protocol: canonical pose, viewpoint cut, no noise.
    pub const PFNET: ScanProtocol = ScanProtocol {
        pose: Pose::Canonical,
        cut: Cut::Viewpoints,
        noise: 0.0,
    };

    /// Checks the noise.
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.noise.is_finite() && self.noise >= 0.0 {
            Ok(())
        } else {
            Err(SynthError::InvalidParameter(format!(
                "scan noise must be finite and ≥ 0 scan radii, got {}",
                self.noise
            )))
        }
    }

    /// A short name for table names: `canonical_viewpoints`, `so3_random_noise0.005`.
    pub fn slug(&self) -> String {
        let mut s = format!("{}_{}", self.pose.name(), self.cut.name());
        if self.noise > 0.0 {
            s += &format!("_noise{}", self.noise);
        }
        s
    }
}

impl fmt::Display for ScanProtocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let pose = match self.pose {
            Pose::Canonical => "canonical pose",
            Pose::Yaw => "turned about z by a random angle",
            Pose::So3 => "a random rotation in SO(3)",
        };
        let cut = match self.cut {
            Cut::Viewpoints => "cut nearest to a PF-Net viewpoint",
            Cut::Random => "cut nearest to a random direction",
        };
        write!(f, "{pose}, {cut}")?;
        if self.noise > 0.0 {
            write!(f, ", Gaussian noise σ = {} scan radii", self.noise)?;
        }
        Ok(())
    }
}

/// A proper rotation (orthonormal, determinant +1), row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotation(pub [[f64; 3]; 3]);

impl Rotation {
    /// No rotation.
    pub const IDENTITY: Rotation = Rotation([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// A rotation by `angle` radians about the z axis.
    pub fn about_z(angle: f64) -> Rotation {
        let (s, c) = angle.sin_cos();
        Rotation([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    }

    /// A rotation uniform over SO(3): a unit quaternion uniform on the 3-sphere.
    pub fn uniform<R: Rng + ?Sized>(rng: &mut R) -> Rotation {
        let q: [f64; 4] = loop {
            let v: [f64; 4] = std::array::from_fn(|_| 2.0 * rng.random::<f64>() - 1.0);
            let n = v.iter().map(|x| x * x).sum::<f64>();
            if n > 1e-6 && n <= 1.0 {
                let n = n.sqrt();
                break v.map(|x| x / n);
            }
        };
        let [w, x, y, z] = q;
        Rotation([
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ])
    }

    /// `p` turned about `centre`.
    pub fn apply_about(&self, p: Point, centre: [f64; 3]) -> Point {
        let d = [0, 1, 2].map(|k| f64::from(p[k]) - centre[k]);
        std::array::from_fn(|r| {
            let row = self.0[r];
            (centre[r] + row[0] * d[0] + row[1] * d[1] + row[2] * d[2]) as f32
        })
    }

    /// Where the rotation takes the upward direction (the z axis): the matrix's last column.
    pub fn up(&self) -> [f64; 3] {
        self.0.map(|row| row[2])
    }

    /// The inverse rotation (the transpose).
    pub fn inverse(&self) -> Rotation {
        let m = self.0;
        Rotation(std::array::from_fn(|r| std::array::from_fn(|c| m[c][r])))
    }
}

/// A part scanned under a protocol, in the part's units.
#[derive(Debug, Clone, PartialEq)]
pub struct ProtocolScan {
    /// The complete part, turned.
    pub complete: PointCloud,
    /// What is sent: the part less the cut, with the noise.
    pub partial: PointCloud,
    /// The cut points (points of `complete`).
    pub missing: PointCloud,
    /// The part's mesh, turned as `complete`.
    pub mesh: TriangleMesh,
    /// The part's upward direction (its z axis) after the turn.
    pub up: [f64; 3],
}

/// Scans a part (its mesh and a cloud sampled on it) under `protocol`: turns both about the
/// cloud's centroid by the pose drawn from `rng`, removes the `ratio` share of the cloud
/// nearest to PF-Net's viewpoint `viewpoint % 5` or to a direction drawn from `rng` (in the
/// turned part's unit sphere), and adds the protocol's noise to the rest.
pub fn protocol_scan<R: Rng + ?Sized>(
    mesh: &TriangleMesh,
    cloud: &PointCloud,
    viewpoint: u64,
    ratio: f64,
    protocol: &ScanProtocol,
    rng: &mut R,
) -> Result<ProtocolScan, SynthError> {
    protocol.validate()?;
    let rotation = protocol.pose.draw(rng);
    let centre = Transform::fit(&cloud.points)?.centroid;
    let complete = if rotation == Rotation::IDENTITY {
        cloud.clone()
    } else {
        PointCloud::from_points(
            cloud
                .points
                .iter()
                .map(|&p| rotation.apply_about(p, centre))
                .collect(),
        )
    };
    let crop = match protocol.cut {
        Cut::Viewpoints => Corruption::ViewpointCrop {
            viewpoint: (viewpoint % PFNET_VIEWPOINTS.len() as u64) as usize,
            ratio,
        },
        Cut::Random => Corruption::PointCrop {
            centre: random_direction(rng),
            ratio,
        },
    };
    // Crops draw nothing at random; the stream is passed for the signature's sake.
    let Corrupted {
        partial, missing, ..
    } = crop.apply(&complete, rng)?;
    Ok(ProtocolScan {
        partial: add_noise(&partial, protocol.noise, rng)?,
        mesh: rotate_mesh(mesh, &rotation, centre),
        complete,
        missing,
        up: rotation.up(),
    })
}

/// Adds Gaussian noise of `sigma` scan radii (the scan's largest distance from its centroid)
/// to every coordinate of `scan`.
pub fn add_noise<R: Rng + ?Sized>(
    scan: &PointCloud,
    sigma: f64,
    rng: &mut R,
) -> Result<PointCloud, SynthError> {
    if sigma <= 0.0 {
        return Ok(scan.clone());
    }
    let radius = Transform::fit(&scan.points)?.scale;
    let normal = Normal::new(0.0, sigma * radius)
        .map_err(|e| SynthError::InvalidParameter(format!("noise σ {sigma}: {e}")))?;
    Ok(PointCloud::from_points(
        scan.points
            .iter()
            .map(|p| p.map(|c| (f64::from(c) + normal.sample(rng)) as f32))
            .collect(),
    ))
}

/// A direction uniform on the unit sphere (the centre of a random cut).
pub fn random_direction<R: Rng + ?Sized>(rng: &mut R) -> [f64; 3] {
    UnitSphere.sample(rng)
}

/// Turns every vertex of `mesh` about `centre`.
pub fn rotate_mesh(mesh: &TriangleMesh, rotation: &Rotation, centre: [f64; 3]) -> TriangleMesh {
    TriangleMesh {
        vertices: mesh
            .vertices
            .iter()
            .map(|&p| rotation.apply_about(p, centre))
            .collect(),
        triangles: mesh.triangles.clone(),
    }
}

/// The dense surface samples that lie in the missing region: those whose nearest point of the
/// complete cloud is one of the `missing` points (each missing point's Voronoi cell on the
/// surface). `missing` must be points of `complete` (bit for bit).
pub fn missing_surface(
    dense: &[Point],
    complete: &[Point],
    missing: &[Point],
) -> Result<Vec<Point>, SynthError> {
    let index = NearestIndex::new(complete)
        .map_err(|e| SynthError::InvalidParameter(format!("complete cloud: {e}")))?;
    let mut is_missing = vec![false; complete.len()];
    for p in missing {
        let (i, d) = index.nearest(p);
        if d > 0.0 {
            return Err(SynthError::InvalidParameter(
                "a missing point is not a point of the complete cloud".into(),
            ));
        }
        is_missing[i] = true;
    }
    Ok(dense
        .iter()
        .filter(|p| is_missing[index.nearest(p).0])
        .copied()
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn det(m: &[[f64; 3]; 3]) -> f64 {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    }

    #[test]
    fn drawn_rotations_are_proper_and_yaw_keeps_z() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut mean_zz = 0.0;
        let n = 2000;
        for _ in 0..n {
            let r = Pose::So3.draw(&mut rng);
            assert!((det(&r.0) - 1.0).abs() < 1e-9);
            // R Rᵀ = I.
            let t = r.inverse();
            for i in 0..3 {
                for j in 0..3 {
                    let dot: f64 = (0..3).map(|k| r.0[i][k] * t.0[k][j]).sum();
                    assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-9);
                }
            }
            mean_zz += r.0[2][2];
            let y = Pose::Yaw.draw(&mut rng);
            let p = y.apply_about([1.0, 2.0, 3.0], [0.5, 0.5, 0.5]);
            assert!((p[2] - 3.0).abs() < 1e-5, "{p:?}");
        }
        // Uniform over SO(3): the image of z is uniform on the sphere, E[R_zz] = 0.
        assert!((mean_zz / n as f64).abs() < 0.05, "{}", mean_zz / n as f64);
        assert_eq!(Pose::Canonical.draw(&mut rng), Rotation::IDENTITY);
    }

    #[test]
    fn noise_has_the_requested_sigma_in_scan_radii() {
        let scan = PointCloud::from_points(
            (0..4000)
                .map(|i| {
                    let t = i as f32 * 0.01;
                    [100.0 * t.cos(), 100.0 * t.sin(), 0.0]
                })
                .collect(),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let noisy = add_noise(&scan, 0.01, &mut rng).unwrap();
        let ms: f64 = scan
            .points
            .iter()
            .zip(&noisy.points)
            .map(|(a, b)| (0..3).map(|k| f64::from(a[k] - b[k]).powi(2)).sum::<f64>())
            .sum::<f64>()
            / (3.0 * scan.len() as f64);
        // σ = 0.01 × radius 100 = 1 per coordinate.
        assert!((ms.sqrt() - 1.0).abs() < 0.05, "{}", ms.sqrt());
        assert_eq!(add_noise(&scan, 0.0, &mut rng).unwrap(), scan);
        let bad = ScanProtocol {
            noise: f64::NAN,
            ..ScanProtocol::PFNET
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn the_missing_surface_is_the_missing_points_cells() {
        // A line of complete points 0..10 (x), the last three missing; dense samples every 0.1.
        let complete: Vec<Point> = (0..10).map(|i| [i as f32, 0.0, 0.0]).collect();
        let missing = complete[7..].to_vec();
        let dense: Vec<Point> = (0..100).map(|i| [i as f32 * 0.1, 0.0, 0.0]).collect();
        let got = missing_surface(&dense, &complete, &missing).unwrap();
        assert!(got.iter().all(|p| p[0] > 6.5), "{got:?}");
        assert_eq!(got.len(), dense.iter().filter(|p| p[0] > 6.5).count());
        assert!(missing_surface(&dense, &complete, &[[0.5, 0.0, 0.0]]).is_err());
    }

    #[test]
    fn slugs_name_the_protocol() {
        assert_eq!(ScanProtocol::PFNET.slug(), "canonical_viewpoints");
        let p = ScanProtocol {
            pose: Pose::So3,
            cut: Cut::Random,
            noise: 0.005,
        };
        assert_eq!(p.slug(), "so3_random_noise0.005");
        assert!(p.to_string().contains("SO(3)"));
    }
}
