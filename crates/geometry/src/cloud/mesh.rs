//! Triangle meshes and area-weighted uniform surface sampling.
//!
//! Synthetic parts are built as meshes and public mesh datasets (ModelNet40 `.off`) load as
//! meshes; both become clouds through [`TriangleMesh::sample_surface`].

use super::{Point, PointCloud};
use rand::Rng;

/// An indexed triangle mesh.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions.
    pub vertices: Vec<Point>,
    /// Triangles as indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

impl TriangleMesh {
    /// Appends another mesh, re-indexing its triangles.
    pub fn append(&mut self, other: &TriangleMesh) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }

    /// Area of triangle `t`.
    pub fn triangle_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.corners(t);
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let cx = u[1] * v[2] - u[2] * v[1];
        let cy = u[2] * v[0] - u[0] * v[2];
        let cz = u[0] * v[1] - u[1] * v[0];
        0.5 * (cx * cx + cy * cy + cz * cz).sqrt()
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| self.triangle_area(t))
            .sum()
    }

    /// Samples `n` points uniformly by area over the surface; empty when the mesh has no area.
    ///
    /// Triangles are chosen with probability proportional to their area, and a point inside
    /// each with the square-root barycentric rule, so density is uniform per unit area.
    pub fn sample_surface<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> PointCloud {
        let mut cumulative = Vec::with_capacity(self.triangles.len());
        let mut total = 0.0f64;
        for t in 0..self.triangles.len() {
            let a = self.triangle_area(t);
            total += if a.is_finite() { a } else { 0.0 };
            cumulative.push(total);
        }
        if self.triangles.is_empty() || total <= 0.0 {
            return PointCloud::default();
        }
        let points = (0..n)
            .map(|_| {
                let target = rng.random::<f64>() * total;
                let t = cumulative
                    .partition_point(|&c| c <= target)
                    .min(cumulative.len() - 1);
                let [a, b, c] = self.corners(t);
                let r1 = rng.random::<f64>().sqrt();
                let r2 = rng.random::<f64>();
                let (wa, wb, wc) = (1.0 - r1, r1 * (1.0 - r2), r1 * r2);
                [0, 1, 2].map(|k| (wa * a[k] + wb * b[k] + wc * c[k]) as f32)
            })
            .collect();
        PointCloud::from_points(points)
    }

    fn corners(&self, t: usize) -> [[f64; 3]; 3] {
        self.triangles[t].map(|i| self.vertices[i as usize].map(f64::from))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn two_squares() -> TriangleMesh {
        // A unit square at z=0 and a 2×2 square at z=1: areas 1 and 4.
        let mut m = TriangleMesh {
            vertices: vec![[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        m.append(&TriangleMesh {
            vertices: vec![[0., 0., 1.], [2., 0., 1.], [2., 2., 1.], [0., 2., 1.]],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        });
        m
    }

    #[test]
    fn area_sums_triangles() {
        assert!((two_squares().area() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn sampling_is_proportional_to_area_and_on_the_surface() {
        let m = two_squares();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let cloud = m.sample_surface(20_000, &mut rng);
        assert_eq!(cloud.len(), 20_000);
        let upper = cloud.points.iter().filter(|p| p[2] == 1.0).count();
        let lower = cloud.points.iter().filter(|p| p[2] == 0.0).count();
        assert_eq!(upper + lower, 20_000, "every sample lies on a face");
        let share = upper as f64 / 20_000.0;
        assert!((share - 0.8).abs() < 0.02, "upper share {share}");
        // Uniform within the 2×2 square: a quarter of its samples in x,y < 1.
        let quarter = cloud
            .points
            .iter()
            .filter(|p| p[2] == 1.0 && p[0] < 1.0 && p[1] < 1.0)
            .count() as f64
            / upper as f64;
        assert!((quarter - 0.25).abs() < 0.02, "quarter share {quarter}");
    }

    #[test]
    fn degenerate_mesh_gives_no_points() {
        let m = TriangleMesh {
            vertices: vec![[0., 0., 0.], [1., 0., 0.], [2., 0., 0.]],
            triangles: vec![[0, 1, 2]],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert!(m.sample_surface(10, &mut rng).is_empty());
    }
}
