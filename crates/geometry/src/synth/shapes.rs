//! Mesh-building primitives shared by every part family.
//!
//! Everything is built in a local frame and then placed with [`place`]: grids of vertices
//! ([`grid`]), surfaces of revolution ([`revolve`]), extruded polygons ([`extrude`], ear-clipped)
//! and plates with holes ([`holed_plate`]). A plate with holes is triangulated with a grid of
//! rectangles around one rectangular cell per hole; inside a cell the ring between the cell
//! border and the hole outline is joined by rays from the hole centre, so any star-shaped hole
//! (circle, slot, rounded window) triangulates exactly. Winding is not kept consistent: the
//! meshes exist to be sampled by area, not rendered.

use crate::cloud::mesh::TriangleMesh;
use std::f64::consts::TAU;

/// A 2D point or vector.
pub type V2 = [f64; 2];
/// A 3D point or vector.
pub type V3 = [f64; 3];

/// World x axis (along the track).
pub const X: V3 = [1.0, 0.0, 0.0];
/// World y axis (across the track).
pub const Y: V3 = [0.0, 1.0, 0.0];
/// World z axis (up).
pub const Z: V3 = [0.0, 0.0, 1.0];

/// Moves a mesh built in a local frame: local `(a, b, c)` goes to `origin + a·axes[0] + b·axes[1] + c·axes[2]`.
pub fn place(mut mesh: TriangleMesh, origin: V3, axes: [V3; 3]) -> TriangleMesh {
    for v in &mut mesh.vertices {
        let l = v.map(f64::from);
        *v = [0, 1, 2].map(|k| {
            (origin[k] + l[0] * axes[0][k] + l[1] * axes[1][k] + l[2] * axes[2][k]) as f32
        });
    }
    mesh
}

/// Mirrors a mesh through the plane `coordinate[axis] = 0`.
pub fn mirror(mut mesh: TriangleMesh, axis: usize) -> TriangleMesh {
    for v in &mut mesh.vertices {
        v[axis] = -v[axis];
    }
    mesh
}

/// Joins meshes into one.
pub fn union(parts: impl IntoIterator<Item = TriangleMesh>) -> TriangleMesh {
    let mut out = TriangleMesh::default();
    for p in parts {
        out.append(&p);
    }
    out
}

/// A quad-strip grid: vertex `(i, j)` at `f(i, j)` for `i in 0..=nu`, `j in 0..=nv`; with `wrap_u`
/// column `nu` is column 0 again (a closed ring). Two triangles per cell.
pub fn grid(nu: usize, nv: usize, wrap_u: bool, f: impl Fn(usize, usize) -> V3) -> TriangleMesh {
    let cols = if wrap_u { nu } else { nu + 1 };
    let mut mesh = TriangleMesh::default();
    for i in 0..cols {
        for j in 0..=nv {
            mesh.vertices.push(f(i, j).map(|c| c as f32));
        }
    }
    let id = |i: usize, j: usize| ((i % cols) * (nv + 1) + j) as u32;
    for i in 0..nu {
        for j in 0..nv {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            mesh.triangles.push([a, b, c]);
            mesh.triangles.push([a, c, d]);
        }
    }
    mesh
}

/// Revolves a polyline of `(radius, z)` points about the z axis, `segments` steps around the
/// full circle. A point with radius 0 closes the surface there (a cap).
pub fn revolve(profile: &[V2], segments: usize) -> TriangleMesh {
    revolve_arc(profile, segments, 0.0, TAU)
}

/// Like [`revolve`] but only over the angles `from..to` (radians), for bends and partial rings.
pub fn revolve_arc(profile: &[V2], segments: usize, from: f64, to: f64) -> TriangleMesh {
    if profile.len() < 2 || segments == 0 {
        return TriangleMesh::default();
    }
    let full = (to - from - TAU).abs() < 1e-12;
    grid(segments, profile.len() - 1, full, |i, j| {
        let a = from + (to - from) * i as f64 / segments as f64;
        let [r, z] = profile[j];
        [r * a.cos(), r * a.sin(), z]
    })
}

/// A closed cylinder of radius `r` along z from `z0` to `z1`.
pub fn cylinder(r: f64, z0: f64, z1: f64, segments: usize) -> TriangleMesh {
    revolve(&[[0.0, z0], [r, z0], [r, z1], [0.0, z1]], segments)
}

/// Points of a circular arc about `c` from angle `a0` to `a1` (radians), `n + 1` points, both ends included.
pub fn arc(c: V2, r: f64, a0: f64, a1: f64, n: usize) -> Vec<V2> {
    (0..=n)
        .map(|k| {
            let a = a0 + (a1 - a0) * k as f64 / n as f64;
            [c[0] + r * a.cos(), c[1] + r * a.sin()]
        })
        .collect()
}

/// A triangulated planar region with its boundary loops (outer border and holes), ready to be
/// extruded; `fills` are extra triangles covering blind holes (used only on the far face).
#[derive(Debug, Clone, Default)]
struct Region {
    vertices: Vec<V2>,
    triangles: Vec<[u32; 3]>,
    loops: Vec<(Vec<u32>, f64)>,
    fills: Vec<[u32; 3]>,
}

impl Region {
    fn push(&mut self, p: V2) -> u32 {
        self.vertices.push(p);
        (self.vertices.len() - 1) as u32
    }
}

/// Which end faces of an extrusion to build; leave out a face that rests on another part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Caps {
    /// Both end faces.
    Both,
    /// Only the end face at local z = `depth` (the one at z = 0 rests on something).
    NearOnly,
    /// Only the end face at local z = 0.
    FarOnly,
}

/// Extrudes the region along local z from 0 to `depth`: the far face (z = 0) is the region plus
/// the fills under blind holes, the near face (z = depth) the region, and each loop becomes a
/// wall of its own depth measured from the near face.
fn extrude_region(region: &Region, depth: f64, caps: Caps) -> TriangleMesh {
    let mut mesh = TriangleMesh::default();
    let at = |p: V2, z: f64| [p[0] as f32, p[1] as f32, z as f32];
    let n = region.vertices.len() as u32;
    mesh.vertices
        .extend(region.vertices.iter().map(|&p| at(p, 0.0)));
    mesh.vertices
        .extend(region.vertices.iter().map(|&p| at(p, depth)));
    if caps != Caps::NearOnly {
        mesh.triangles.extend(region.triangles.iter().copied());
        mesh.triangles.extend(region.fills.iter().copied());
    }
    if caps != Caps::FarOnly {
        mesh.triangles
            .extend(region.triangles.iter().map(|t| t.map(|i| i + n)));
    }
    for (lp, wall) in &region.loops {
        let wall = wall.min(depth);
        let ring: Vec<V2> = lp.iter().map(|&i| region.vertices[i as usize]).collect();
        mesh.append(&grid(ring.len(), 1, true, |i, j| {
            let p = ring[i];
            [p[0], p[1], if j == 0 { depth - wall } else { depth }]
        }));
    }
    mesh
}

/// Ear-clipping triangulation of a simple polygon (either orientation).
fn polygon_region(outline: &[V2]) -> Region {
    let mut region = Region::default();
    let mut pts: Vec<V2> = outline.to_vec();
    let signed: f64 = (0..pts.len())
        .map(|i| {
            let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    if signed < 0.0 {
        pts.reverse();
    }
    let ids: Vec<u32> = pts.iter().map(|&p| region.push(p)).collect();
    region.loops.push((ids.clone(), f64::INFINITY));
    let mut ring = ids;
    let cross = |o: V2, a: V2, b: V2| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    while ring.len() > 3 {
        let m = ring.len();
        let v = |k: usize| region.vertices[ring[k % m] as usize];
        let is_ear = |k: usize| {
            let (a, b, c) = (v(k + m - 1), v(k), v(k + 1));
            cross(a, b, c) > 1e-12
                && (0..m)
                    .filter(|&q| q != k && q != (k + m - 1) % m && q != (k + 1) % m)
                    .all(|q| {
                        let p = v(q);
                        !(cross(a, b, p) >= 0.0 && cross(b, c, p) >= 0.0 && cross(c, a, p) >= 0.0)
                    })
        };
        // A numerically stuck polygon falls back to its most convex corner.
        let k = (0..m).find(|&k| is_ear(k)).unwrap_or_else(|| {
            (0..m)
                .max_by(|&p, &q| {
                    cross(v(p + m - 1), v(p), v(p + 1)).total_cmp(&cross(
                        v(q + m - 1),
                        v(q),
                        v(q + 1),
                    ))
                })
                .unwrap_or(0)
        });
        region
            .triangles
            .push([ring[(k + m - 1) % m], ring[k], ring[(k + 1) % m]]);
        ring.remove(k);
    }
    if ring.len() == 3 {
        region.triangles.push([ring[0], ring[1], ring[2]]);
    }
    region
}

/// Extrudes a simple polygon (local x, y) along local z from 0 to `depth`.
pub fn extrude(outline: &[V2], depth: f64, caps: Caps) -> TriangleMesh {
    if outline.len() < 3 {
        return TriangleMesh::default();
    }
    extrude_region(&polygon_region(outline), depth, caps)
}

/// A flat triangulated polygon at local z = 0.
pub fn polygon(outline: &[V2]) -> TriangleMesh {
    if outline.len() < 3 {
        return TriangleMesh::default();
    }
    let r = polygon_region(outline);
    TriangleMesh {
        vertices: r
            .vertices
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, 0.0])
            .collect(),
        triangles: r.triangles,
    }
}

/// An open polyline swept along local z from 0 to `length` (a ruled strip, no caps).
pub fn sweep(curve: &[V2], length: f64) -> TriangleMesh {
    if curve.len() < 2 {
        return TriangleMesh::default();
    }
    grid(curve.len() - 1, 1, false, |i, j| {
        [curve[i][0], curve[i][1], j as f64 * length]
    })
}

/// An axis-aligned box between two corners; `caps` refers to the bottom (z = min) and top faces.
pub fn cuboid(min: V3, max: V3, caps: Caps) -> TriangleMesh {
    let outline = [
        [min[0], min[1]],
        [max[0], min[1]],
        [max[0], max[1]],
        [min[0], max[1]],
    ];
    place(
        extrude(&outline, max[2] - min[2], caps),
        [0.0, 0.0, min[2]],
        [X, Y, Z],
    )
}

/// A hole in a plate: a rounded rectangle (a circle when `half` = [r, r] and `corner` = r;
/// a slot when one half-length is the corner radius), optionally blind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hole {
    /// Centre in plate coordinates.
    pub center: V2,
    /// Half-width and half-height.
    pub half: V2,
    /// Corner radius (clamped to the smaller half-size).
    pub corner: f64,
    /// Depth from the front face for a blind hole; `None` goes through.
    pub depth: Option<f64>,
}

impl Hole {
    /// A through hole of radius `r`.
    pub fn circle(center: V2, r: f64) -> Self {
        Self {
            center,
            half: [r, r],
            corner: r,
            depth: None,
        }
    }

    /// Signed distance from the hole outline (negative inside).
    fn sdf(&self, p: V2) -> f64 {
        let r = self.corner.min(self.half[0]).min(self.half[1]).max(0.0);
        let q = [0, 1].map(|k| (p[k] - self.center[k]).abs() - (self.half[k] - r));
        let outside = (q[0].max(0.0).powi(2) + q[1].max(0.0).powi(2)).sqrt();
        outside + q[0].max(q[1]).min(0.0) - r
    }

    /// Where the ray from the centre towards `p` (outside the hole) crosses the outline.
    fn outline_towards(&self, p: V2) -> V2 {
        let (mut lo, mut hi) = (0.0, 1.0);
        let at = |t: f64| [0, 1].map(|k| self.center[k] + t * (p[k] - self.center[k]));
        for _ in 0..48 {
            let mid = 0.5 * (lo + hi);
            if self.sdf(at(mid)) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        at(0.5 * (lo + hi))
    }
}

/// A plate `[0, w] × [0, h]` in local x, y, `thickness` thick along local z, with holes.
///
/// Holes that do not fit inside the plate, or that come closer to another hole than a tenth
/// of their size, are left out rather than producing overlapping triangles.
pub fn holed_plate(
    w: f64,
    h: f64,
    thickness: f64,
    holes: &[Hole],
    segments: usize,
) -> TriangleMesh {
    // The cell of each hole: its bounding box grown by a margin, inside the plate, disjoint.
    let mut cells: Vec<(Hole, V2, V2)> = Vec::new();
    for hole in holes {
        let m = 0.25 * hole.half[0].min(hole.half[1]);
        let lo = [
            hole.center[0] - hole.half[0] - m,
            hole.center[1] - hole.half[1] - m,
        ];
        let hi = [
            hole.center[0] + hole.half[0] + m,
            hole.center[1] + hole.half[1] + m,
        ];
        let inside = lo[0] > 0.0 && lo[1] > 0.0 && hi[0] < w && hi[1] < h;
        let overlaps = cells
            .iter()
            .any(|(_, l, u)| lo[0] < u[0] && l[0] < hi[0] && lo[1] < u[1] && l[1] < hi[1]);
        if inside && !overlaps && hole.half[0] > 0.0 && hole.half[1] > 0.0 {
            cells.push((*hole, lo, hi));
        }
    }
    let mut region = Region::default();
    let breaks = |k: usize, extent: f64| {
        let mut b: Vec<f64> = cells.iter().flat_map(|(_, l, u)| [l[k], u[k]]).collect();
        b.extend([0.0, extent]);
        b.sort_by(f64::total_cmp);
        b.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        b
    };
    let (xs, ys) = (breaks(0, w), breaks(1, h));
    for i in 0..xs.len() - 1 {
        for j in 0..ys.len() - 1 {
            let mid = [(xs[i] + xs[i + 1]) / 2.0, (ys[j] + ys[j + 1]) / 2.0];
            let in_cell = cells
                .iter()
                .any(|(_, l, u)| mid[0] > l[0] && mid[0] < u[0] && mid[1] > l[1] && mid[1] < u[1]);
            if !in_cell {
                let q = [
                    [xs[i], ys[j]],
                    [xs[i + 1], ys[j]],
                    [xs[i + 1], ys[j + 1]],
                    [xs[i], ys[j + 1]],
                ]
                .map(|p| region.push(p));
                region.triangles.push([q[0], q[1], q[2]]);
                region.triangles.push([q[0], q[2], q[3]]);
            }
        }
    }
    let corners = [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]].map(|p| region.push(p));
    region.loops.push((corners.to_vec(), f64::INFINITY));
    let per_side = segments.div_ceil(4).max(2);
    let mut bottoms = Vec::new();
    for (hole, lo, hi) in &cells {
        let box_corners = [
            [lo[0], lo[1]],
            [hi[0], lo[1]],
            [hi[0], hi[1]],
            [lo[0], hi[1]],
        ];
        let outer: Vec<V2> = (0..4)
            .flat_map(|s| {
                let (a, b) = (box_corners[s], box_corners[(s + 1) % 4]);
                (0..per_side).map(move |k| {
                    let t = k as f64 / per_side as f64;
                    [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
                })
            })
            .collect();
        let o: Vec<u32> = outer.iter().map(|&p| region.push(p)).collect();
        let inner: Vec<u32> = outer
            .iter()
            .map(|&p| region.push(hole.outline_towards(p)))
            .collect();
        let m = o.len();
        for k in 0..m {
            let k1 = (k + 1) % m;
            region.triangles.push([o[k], o[k1], inner[k1]]);
            region.triangles.push([o[k], inner[k1], inner[k]]);
        }
        let wall = match hole.depth {
            Some(d) => {
                let d = d.min(thickness);
                let c = region.push(hole.center);
                region
                    .fills
                    .extend((0..m).map(|k| [c, inner[k], inner[(k + 1) % m]]));
                let ring: Vec<V2> = inner.iter().map(|&i| region.vertices[i as usize]).collect();
                bottoms.push(grid(m, 1, true, |i, j| {
                    let p = if j == 0 { hole.center } else { ring[i] };
                    [p[0], p[1], thickness - d]
                }));
                d
            }
            None => f64::INFINITY,
        };
        region.loops.push((inner, wall));
    }
    union(std::iter::once(extrude_region(&region, thickness, Caps::Both)).chain(bottoms))
}
