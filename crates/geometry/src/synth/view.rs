//! Single-view scans of a mesh, as PCN makes its partial views: the part seen from one camera
//! outside it, only the surface visible from there kept.
//!
//! Every triangle of the mesh is rasterised into a perspective depth buffer whose field of view
//! just holds the mesh's bounding sphere; each pixel keeps the nearest triangle. The surface is
//! then sampled densely by area ([`TriangleMesh::sample_surface`]) and a sample is hidden when
//! its own ray from the camera meets one of the triangles seen at the 4 × 4 pixel centres around
//! it more than a depth tolerance before reaching it. The buffer names the candidate occluders
//! and an exact ray–triangle test decides, rather than comparing depths at pixel centres: that
//! keeps slanted faces whole however coarse the buffer, hides what lies just behind a
//! silhouette edge, and lets any wall thicker than the tolerance hide the one behind it. Samples
//! outside the image or behind the camera are hidden too. The hidden samples are the truth of
//! the missing surface.
//!
//! Scanner effects are optional ([`ViewScanConfig`]): a density falling with distance (and
//! incidence), Gaussian noise on what is seen, and a support plane — the table the part lies
//! on — that is rasterised with the part, so each can hide the other.

use super::{Span, SynthError};
use crate::cloud::mesh::TriangleMesh;
use crate::cloud::{CloudError, Point};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::vec3::{V3, add, cross, dot, norm, normalize, sub};

/// Largest half-angle of the field of view; a camera that needs more is too close to the mesh.
const MAX_HALF_FOV_DEG: f64 = 85.0;
/// Rows of the depth buffer rasterised by one task.
const BAND_ROWS: usize = 8;
/// Largest depth-buffer side accepted.
const MAX_RESOLUTION: usize = 16_384;
/// Owner of a depth-buffer pixel that no triangle covers.
const EMPTY: u32 = u32::MAX;

/// A pinhole camera looking from `position` at `target` (world units).
///
/// The image's up is the world's z projected into the image plane, or its x when the camera
/// looks within about 25° of vertical.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// The eye.
    pub position: [f64; 3],
    /// The point the optical axis passes through.
    pub target: [f64; 3],
}

/// The table or fixture a part lies on: a horizontal rectangle at the mesh's lowest z (less
/// twice the depth tolerance, so that the part's own bottom face never ties with it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SupportPlane {
    /// How far the rectangle reaches beyond the part's xy footprint on every side, as a share
    /// of the footprint's longer side.
    pub margin: f64,
}

impl Default for SupportPlane {
    fn default() -> Self {
        Self { margin: 0.5 }
    }
}

/// How a single-view scan is made; lengths are in units of the mesh's bounding radius unless
/// said otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViewScanConfig {
    /// Dense surface samples drawn over the part before the visibility test.
    pub samples: usize,
    /// Width and height of the depth buffer in pixels.
    pub resolution: usize,
    /// How far before a sample, along its ray, a triangle may be met without hiding it (the
    /// sample's own and coplanar neighbours are met at the sample itself); walls thinner than
    /// this are see-through.
    pub depth_tolerance: f64,
    /// Range of a random camera's distance from the bounding-sphere centre (at least 1.1).
    pub distance: Span,
    /// Lowest z component of the unit direction from the centre to a random camera: −1 any
    /// direction (uniform on the sphere), 0 the upper half, sin 15° at least 15° above the
    /// horizon. Use ≥ 0 with a support plane for a camera above the table.
    pub min_direction_z: f64,
    /// Standard deviation of the Gaussian noise added to each coordinate of every scanned
    /// point, in units of the scan's radius: the RMS distance of the visible part points from
    /// their centroid (before the density falloff). 0: no noise.
    pub noise: f64,
    /// Keep each visible point with probability (d_min / d)², d its distance to the camera and
    /// d_min the nearest visible distance.
    pub distance_falloff: bool,
    /// Keep each visible point with probability |cos| of the angle between its ray and the
    /// normal of the triangle it is seen on (times the distance factor when both are on).
    pub incidence_falloff: bool,
    /// A support plane scanned with the part (`None`: the part floats). The part of its
    /// rectangle inside the field of view is sampled at the part's area density; its visible
    /// points end the scan.
    pub support_plane: Option<SupportPlane>,
}

impl Default for ViewScanConfig {
    fn default() -> Self {
        Self {
            samples: 200_000,
            resolution: 512,
            depth_tolerance: 0.001,
            distance: Span(1.5, 3.0),
            min_direction_z: -1.0,
            noise: 0.0,
            distance_falloff: false,
            incidence_falloff: false,
            support_plane: None,
        }
    }
}

/// Noise of [`ViewScanConfig::scanner`], σ in scan radii (the visible points' RMS radius).
pub const SCANNER_NOISE: f64 = 0.002;

impl ViewScanConfig {
    /// A hand-held or arm-mounted scanner's single view of a part alone: `samples` dense
    /// surface samples, a camera from any direction, density falling with distance and
    /// incidence, noise σ = [`SCANNER_NOISE`] scan radii. Evaluation's single views and the
    /// training stream's [`Hole::SingleView`](super::stream::Hole::SingleView) both scan so.
    pub fn scanner(samples: usize) -> Self {
        Self {
            samples,
            noise: SCANNER_NOISE,
            distance_falloff: true,
            incidence_falloff: true,
            ..Self::default()
        }
    }

    /// Checks every field: [`SynthError::ZeroPoints`] for no samples,
    /// [`SynthError::InvalidParameter`] for any other value out of its domain (NaN included).
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |what: &str| Err(SynthError::InvalidParameter(what.to_string()));
        if self.samples == 0 {
            return Err(SynthError::ZeroPoints);
        }
        if !(1..=MAX_RESOLUTION).contains(&self.resolution) {
            return bad("depth-buffer resolution must be in 1..=16384");
        }
        if !(self.depth_tolerance > 0.0 && self.depth_tolerance < 1.0) {
            return bad("depth tolerance must be in (0, 1) bounding radii");
        }
        let Span(lo, hi) = self.distance;
        if !(lo >= 1.1 && lo <= hi && hi.is_finite()) {
            return bad("camera distance must be a finite range starting at ≥ 1.1 bounding radii");
        }
        if !(-1.0..=1.0).contains(&self.min_direction_z) {
            return bad("lowest camera direction z must be in [-1, 1]");
        }
        if !(self.noise.is_finite() && self.noise >= 0.0) {
            return bad("noise sigma must be finite and ≥ 0");
        }
        if let Some(p) = self.support_plane
            && !(p.margin.is_finite() && p.margin >= 0.0)
        {
            return bad("support-plane margin must be finite and ≥ 0");
        }
        Ok(())
    }
}

/// A single-view scan and the surface it missed.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewScan {
    /// What the scanner delivers, falloff and noise applied: the visible part points in sample
    /// order, then the visible support-plane points (the last `plane_points`).
    pub scan: Vec<Point>,
    /// How many points at the end of `scan` lie on the support plane.
    pub plane_points: usize,
    /// Part samples the camera cannot see, noise-free: the truth of the missing surface (never
    /// a support-plane point).
    pub hidden: Vec<Point>,
    /// Visible part samples the density falloff dropped, so that
    /// `scan.len() - plane_points + dropped + hidden.len()` is the number of samples.
    pub dropped: usize,
    /// The camera the scan was made from.
    pub camera: Camera,
}

impl ViewScan {
    /// The part's points of the scan (without the support plane).
    pub fn part(&self) -> &[Point] {
        &self.scan[..self.scan.len() - self.plane_points]
    }

    /// The support plane's points of the scan.
    pub fn plane(&self) -> &[Point] {
        &self.scan[self.scan.len() - self.plane_points..]
    }
}

/// Draws a camera looking at the mesh's bounding-sphere centre from a direction uniform on the
/// sphere (above `min_direction_z`), at a distance drawn from `config.distance` bounding radii.
pub fn random_camera<R: Rng + ?Sized>(
    mesh: &TriangleMesh,
    config: &ViewScanConfig,
    rng: &mut R,
) -> Result<Camera, SynthError> {
    config.validate()?;
    let bounds = Bounds::of(mesh)?;
    Ok(draw_camera(&bounds, config, rng))
}

/// Scans `mesh` from a random camera ([`random_camera`]), as [`scan_from`].
pub fn scan_view<R: Rng + ?Sized>(
    mesh: &TriangleMesh,
    config: &ViewScanConfig,
    rng: &mut R,
) -> Result<ViewScan, SynthError> {
    config.validate()?;
    let bounds = Bounds::of(mesh)?;
    let camera = draw_camera(&bounds, config, rng);
    scan_with(mesh, &bounds, camera, config, rng)
}

/// Scans `mesh` from `camera`, which must see the whole bounding sphere within a 170° field
/// of view; the same rng state gives the same scan.
pub fn scan_from<R: Rng + ?Sized>(
    mesh: &TriangleMesh,
    camera: Camera,
    config: &ViewScanConfig,
    rng: &mut R,
) -> Result<ViewScan, SynthError> {
    config.validate()?;
    let bounds = Bounds::of(mesh)?;
    scan_with(mesh, &bounds, camera, config, rng)
}

/// The mesh's extent: bounding sphere (about the box centre), lowest z, xy footprint and area.
struct Bounds {
    centre: V3,
    radius: f64,
    min: V3,
    max: V3,
    area: f64,
}

impl Bounds {
    /// Rejects meshes without triangles, with out-of-range indices, non-finite vertices or no
    /// area, which the sampler and rasteriser cannot handle.
    fn of(mesh: &TriangleMesh) -> Result<Self, SynthError> {
        if mesh.triangles.is_empty() {
            return Err(CloudError::Empty.into());
        }
        let n = mesh.vertices.len();
        if let Some((t, tri)) = mesh
            .triangles
            .iter()
            .enumerate()
            .find(|(_, tri)| tri.iter().any(|&i| i as usize >= n))
        {
            return Err(SynthError::InvalidParameter(format!(
                "mesh triangle {t} {tri:?} indexes past its {n} vertices"
            )));
        }
        if let Some(index) = mesh
            .vertices
            .iter()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(CloudError::NonFinite { index }.into());
        }
        let (min, max) = mesh.vertices.iter().fold(
            ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
            |(lo, hi), v| {
                (
                    [0, 1, 2].map(|k| lo[k].min(f64::from(v[k]))),
                    [0, 1, 2].map(|k| hi[k].max(f64::from(v[k]))),
                )
            },
        );
        let centre = [0, 1, 2].map(|k| 0.5 * (min[k] + max[k]));
        let radius = mesh
            .vertices
            .iter()
            .map(|v| norm(sub(v.map(f64::from), centre)))
            .fold(0.0, f64::max);
        let area = mesh.area();
        if !(radius > 0.0 && area > 0.0) {
            return Err(CloudError::Degenerate.into());
        }
        Ok(Self {
            centre,
            radius,
            min,
            max,
            area,
        })
    }
}

fn draw_camera<R: Rng + ?Sized>(bounds: &Bounds, config: &ViewScanConfig, rng: &mut R) -> Camera {
    // z uniform in [z_min, 1] with a uniform azimuth is uniform on that part of the sphere.
    let z = config.min_direction_z + (1.0 - config.min_direction_z) * rng.random::<f64>();
    let azimuth = std::f64::consts::TAU * rng.random::<f64>();
    let r = (1.0 - z * z).max(0.0).sqrt();
    let dir = [r * azimuth.cos(), r * azimuth.sin(), z];
    let distance = config.distance.sample(rng) * bounds.radius;
    Camera {
        position: [0, 1, 2].map(|k| bounds.centre[k] + distance * dir[k]),
        target: bounds.centre,
    }
}

fn scan_with<R: Rng + ?Sized>(
    mesh: &TriangleMesh,
    bounds: &Bounds,
    camera: Camera,
    config: &ViewScanConfig,
    rng: &mut R,
) -> Result<ViewScan, SynthError> {
    let view = View::new(camera, bounds, config.resolution)?;
    let tolerance = config.depth_tolerance * bounds.radius;
    let mut triangles = corners(mesh);
    let mut samples = mesh.sample_surface(config.samples, rng).points;
    let part_samples = samples.len();
    if let Some(plane) = config.support_plane {
        // Lowered by twice the tolerance, so the part's own bottom face never ties with it.
        let support = view.clip_to_frustum(support_rectangle(bounds, plane, 2.0 * tolerance));
        let fan = TriangleMesh {
            vertices: support.iter().map(|p| p.map(|c| c as f32)).collect(),
            triangles: (1..support.len().saturating_sub(1) as u32)
                .map(|k| [0, k, k + 1])
                .collect(),
        };
        let n = (config.samples as f64 * fan.area() / bounds.area).round() as usize;
        samples.extend(fan.sample_surface(n, rng).points);
        triangles.extend(corners(&fan));
    }
    let buffer = DepthBuffer::rasterise(&view, &triangles);
    let seen: Vec<Option<Sighting>> = samples
        .par_iter()
        .map(|p| buffer.sighting(&view, &triangles, p.map(f64::from), tolerance))
        .collect();

    let mut hidden = Vec::new();
    let mut part = Vec::new();
    let mut plane = Vec::new();
    for (i, (p, s)) in samples.iter().zip(&seen).enumerate() {
        match (s, i < part_samples) {
            (Some(s), true) => part.push((*p, *s)),
            (Some(s), false) => plane.push((*p, *s)),
            (None, true) => hidden.push(*p),
            (None, false) => {}
        }
    }
    let sigma = config.noise * rms_radius(part.iter().map(|(p, _)| p));
    let near = part
        .iter()
        .chain(&plane)
        .map(|(_, s)| s.distance)
        .fold(f64::INFINITY, f64::min);
    let falloff = |s: &Sighting| {
        let d = if config.distance_falloff {
            (near / s.distance).powi(2)
        } else {
            1.0
        };
        d * if config.incidence_falloff { s.cos } else { 1.0 }
    };
    let thinning = config.distance_falloff || config.incidence_falloff;
    let mut keep = |list: Vec<(Point, Sighting)>| -> Vec<Point> {
        list.into_iter()
            .filter(|(_, s)| !thinning || rng.random::<f64>() < falloff(s))
            .map(|(p, _)| p)
            .collect()
    };
    let visible_part = part.len();
    let mut scan = keep(part);
    let dropped = visible_part - scan.len();
    let plane = keep(plane);
    let plane_points = plane.len();
    scan.extend(plane);
    if sigma > 0.0 {
        let normal =
            Normal::new(0.0, sigma).map_err(|e| SynthError::InvalidParameter(e.to_string()))?;
        for p in &mut scan {
            for c in p.iter_mut() {
                *c = (f64::from(*c) + normal.sample(rng)) as f32;
            }
        }
    }
    Ok(ViewScan {
        scan,
        plane_points,
        hidden,
        dropped,
        camera,
    })
}

/// Every triangle's corners.
fn corners(mesh: &TriangleMesh) -> Vec<[V3; 3]> {
    mesh.triangles
        .iter()
        .map(|t| t.map(|i| mesh.vertices[i as usize].map(f64::from)))
        .collect()
}

/// The support rectangle `lower` below the mesh's lowest z, corners in order.
fn support_rectangle(bounds: &Bounds, plane: SupportPlane, lower: f64) -> Vec<V3> {
    let size = (bounds.max[0] - bounds.min[0]).max(bounds.max[1] - bounds.min[1]);
    let m = plane.margin * size;
    let (x0, x1) = (bounds.min[0] - m, bounds.max[0] + m);
    let (y0, y1) = (bounds.min[1] - m, bounds.max[1] + m);
    let z = bounds.min[2] - lower;
    vec![[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]
}

/// RMS distance of points from their centroid (0 for none).
fn rms_radius<'a>(points: impl Iterator<Item = &'a Point> + Clone) -> f64 {
    let (sum, n) = points.clone().fold(([0.0; 3], 0usize), |(s, n), p| {
        ([0, 1, 2].map(|k| s[k] + f64::from(p[k])), n + 1)
    });
    if n == 0 {
        return 0.0;
    }
    let c = sum.map(|s| s / n as f64);
    let ss: f64 = points
        .map(|p| {
            let d = sub(p.map(f64::from), c);
            dot(d, d)
        })
        .sum();
    (ss / n as f64).sqrt()
}

/// The camera's frame and its square image, fitted to the bounding sphere.
struct View {
    eye: V3,
    forward: V3,
    right: V3,
    up: V3,
    /// Half the image side in tangent units (x / z at the image's edge).
    half: f64,
    res: usize,
    /// Depth of the near clipping plane: a thousandth of the way to the bounding sphere.
    near: f64,
}

impl View {
    fn new(camera: Camera, bounds: &Bounds, res: usize) -> Result<Self, SynthError> {
        let bad = |what: &str| Err(SynthError::InvalidParameter(what.to_string()));
        let eye = camera.position;
        if !eye.iter().chain(&camera.target).all(|c| c.is_finite()) {
            return bad("camera position and target must be finite");
        }
        let axis = sub(camera.target, eye);
        let to_centre = sub(bounds.centre, eye);
        let (axis_len, centre_dist) = (norm(axis), norm(to_centre));
        if axis_len == 0.0 {
            return bad("camera target must differ from its position");
        }
        if centre_dist <= bounds.radius {
            return bad("camera must lie outside the mesh's bounding sphere");
        }
        let forward = axis.map(|c| c / axis_len);
        let off_axis = (dot(forward, to_centre) / centre_dist)
            .clamp(-1.0, 1.0)
            .acos();
        let half_angle = off_axis + (bounds.radius / centre_dist).asin();
        if half_angle >= MAX_HALF_FOV_DEG.to_radians() {
            return bad("camera must see the mesh's bounding sphere within a 170° field of view");
        }
        let helper = if forward[2].abs() < 0.9 {
            [0.0, 0.0, 1.0]
        } else {
            [1.0, 0.0, 0.0]
        };
        let right = normalize(cross(forward, helper));
        let up = cross(right, forward);
        Ok(Self {
            eye,
            forward,
            right,
            up,
            // A hair wider, so the sphere's rim never falls on the image border.
            half: half_angle.tan() * (1.0 + 1e-6),
            res,
            near: 1e-3 * (centre_dist - bounds.radius),
        })
    }

    /// Continuous pixel coordinates (pixel `i` spans [i, i + 1)) and depth along the optical
    /// axis of a world point; `None` on or behind the eye's plane.
    fn project(&self, p: V3) -> Option<(f64, f64, f64)> {
        let d = sub(p, self.eye);
        let z = dot(d, self.forward);
        if z <= 0.0 {
            return None;
        }
        let scale = self.res as f64 / (2.0 * self.half);
        Some((
            (dot(d, self.right) / z + self.half) * scale,
            (dot(d, self.up) / z + self.half) * scale,
            z,
        ))
    }

    /// The part of a convex polygon inside the field of view and in front of the eye.
    fn clip_to_frustum(&self, mut polygon: Vec<V3>) -> Vec<V3> {
        let f = self.forward.map(|c| c * self.half);
        let sides = [
            sub(f, self.right),
            add(f, self.right),
            sub(f, self.up),
            add(f, self.up),
        ];
        for (n, c) in sides
            .iter()
            .map(|&n| (n, 0.0))
            .chain([(self.forward, self.near)])
        {
            polygon = clip_polygon(&polygon, |p| dot(n, sub(p, self.eye)) - c);
        }
        polygon
    }
}

/// Sutherland–Hodgman: the part of a convex polygon where `side(p) ≥ 0`.
fn clip_polygon(polygon: &[V3], side: impl Fn(V3) -> f64) -> Vec<V3> {
    let mut out = Vec::with_capacity(polygon.len() + 1);
    for (i, &a) in polygon.iter().enumerate() {
        let b = polygon[(i + 1) % polygon.len()];
        let (sa, sb) = (side(a), side(b));
        if sa >= 0.0 {
            out.push(a);
        }
        if (sa >= 0.0) != (sb >= 0.0) {
            let t = sa / (sa - sb);
            out.push([0, 1, 2].map(|k| a[k] + t * (b[k] - a[k])));
        }
    }
    out
}

/// A seen sample: its distance from the eye and |cos| of its incidence angle.
#[derive(Debug, Clone, Copy)]
struct Sighting {
    distance: f64,
    cos: f64,
}

/// Per pixel, the index of the nearest triangle covering the pixel's centre, and the
/// triangles' planes.
struct DepthBuffer {
    res: usize,
    owner: Vec<u32>,
    /// Unit normal and offset (`normal·p` on the plane) of each triangle's plane.
    planes: Vec<(V3, f64)>,
}

/// A triangle in screen space: pixel x, pixel y and 1 / depth of each corner, and its rows.
struct ScreenTriangle {
    corners: [[f64; 3]; 3],
    rows: (usize, usize),
    index: u32,
}

impl DepthBuffer {
    /// Rasterises the triangles in bands of rows, in parallel; within a pixel the nearest
    /// wins, the lowest index on a tie, so the result does not depend on the thread count.
    fn rasterise(view: &View, triangles: &[[V3; 3]]) -> Self {
        let res = view.res;
        let screen: Vec<ScreenTriangle> = triangles
            .par_iter()
            .enumerate()
            .filter_map(|(index, t)| {
                let c = [0, 1, 2].map(|k| view.project(t[k]));
                let corners = [c[0]?, c[1]?, c[2]?].map(|(x, y, z)| [x, y, 1.0 / z]);
                let (lo, hi) = corners
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
                        (lo.min(c[1]), hi.max(c[1]))
                    });
                let rows = pixel_span(lo, hi, res)?;
                Some(ScreenTriangle {
                    corners,
                    rows,
                    index: index as u32,
                })
            })
            .collect();
        let bands = res.div_ceil(BAND_ROWS);
        let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); bands];
        for (k, t) in screen.iter().enumerate() {
            for bucket in &mut buckets[t.rows.0 / BAND_ROWS..=t.rows.1 / BAND_ROWS] {
                bucket.push(k);
            }
        }
        let mut depth = vec![f32::INFINITY; res * res];
        let mut owner = vec![EMPTY; res * res];
        depth
            .par_chunks_mut(BAND_ROWS * res)
            .zip(owner.par_chunks_mut(BAND_ROWS * res))
            .zip(&buckets)
            .enumerate()
            .for_each(|(band, ((depth, owner), bucket))| {
                let first = band * BAND_ROWS;
                let last = (first + BAND_ROWS).min(res) - 1;
                for &k in bucket {
                    let t = &screen[k];
                    let rows = (t.rows.0.max(first), t.rows.1.min(last));
                    fill(t, rows, res, first, depth, owner);
                }
            });
        let planes = triangles
            .par_iter()
            .map(|t| {
                let n = normalize(cross(sub(t[1], t[0]), sub(t[2], t[0])));
                (n, dot(n, t[0]))
            })
            .collect();
        Self { res, owner, planes }
    }

    /// Whether a world point is seen, and how: it is hidden when its own ray from the eye meets
    /// one of the triangles seen at the sixteen pixel centres around it more than `tolerance`
    /// before reaching it. The buffer only names the candidate occluders; the exact ray test
    /// keeps slanted and grazing faces whole and hides what lies behind a silhouette edge
    /// within a pixel of it.
    fn sighting(
        &self,
        view: &View,
        triangles: &[[V3; 3]],
        p: V3,
        tolerance: f64,
    ) -> Option<Sighting> {
        let (x, y, _) = view.project(p)?;
        let res = self.res as f64;
        if !(x >= 0.0 && x < res && y >= 0.0 && y < res) {
            return None;
        }
        // The 4 × 4 pixel centres nearest p: the 2 × 2 around it and a ring, for occluders
        // thinner than a pixel (faces seen edge-on along a silhouette).
        let around = |u: f64| {
            let first = (u - 0.5).floor() as isize - 1;
            (first.max(0) as usize)..=((first + 3).min(self.res as isize - 1) as usize)
        };
        let (rows, cols) = (around(y), around(x));
        let (mut found, mut n) = ([0usize; 16], 0);
        for k in rows.flat_map(|r| cols.clone().map(move |c| r * self.res + c)) {
            let t = self.owner[k] as usize;
            if self.owner[k] != EMPTY && !found[..n].contains(&t) {
                found[n] = t;
                n += 1;
            }
        }
        let seen = &found[..n];
        let ray = sub(p, view.eye);
        let distance = norm(ray);
        let stop = 1.0 - tolerance / distance;
        if seen
            .iter()
            .any(|&t| crosses(&triangles[t], view.eye, ray, stop))
        {
            return None;
        }
        // The incidence on the seen plane p lies nearest to (its own); edge-on when none.
        let cos = seen
            .iter()
            .map(|&t| {
                let (normal, offset) = self.planes[t];
                (
                    (dot(normal, p) - offset).abs(),
                    dot(normal, ray).abs() / distance,
                )
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map_or(0.0, |(_, cos)| cos);
        Some(Sighting { distance, cos })
    }
}

/// Whether the segment `eye + s·ray`, 0 < s < `stop`, crosses triangle `t` (Möller–Trumbore).
fn crosses(t: &[V3; 3], eye: V3, ray: V3, stop: f64) -> bool {
    let (e1, e2) = (sub(t[1], t[0]), sub(t[2], t[0]));
    let h = cross(ray, e2);
    let det = dot(e1, h);
    if det == 0.0 {
        return false;
    }
    let inv = 1.0 / det;
    let from = sub(eye, t[0]);
    let u = dot(from, h) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = cross(from, e1);
    let v = dot(ray, q) * inv;
    let s = dot(e2, q) * inv;
    v >= 0.0 && u + v <= 1.0 && s > 0.0 && s < stop
}

/// Pixels whose centres (i + 0.5) lie in [lo, hi], clamped to the image; `None` when none do.
fn pixel_span(lo: f64, hi: f64, res: usize) -> Option<(usize, usize)> {
    let first = (lo - 0.5).ceil().max(0.0);
    let last = (hi - 0.5).floor().min(res as f64 - 1.0);
    (first <= last).then_some((first as usize, last as usize))
}

/// Depth-tests one screen triangle into the rows `rows` of a band starting at row `first`.
fn fill(
    t: &ScreenTriangle,
    rows: (usize, usize),
    res: usize,
    first: usize,
    depth: &mut [f32],
    owner: &mut [u32],
) {
    let [a, b, c] = t.corners;
    let edge = |p: [f64; 3], q: [f64; 3], x: f64, y: f64| {
        (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
    };
    let area = edge(a, b, c[0], c[1]);
    if area.abs() < 1e-12 {
        return;
    }
    let (lo, hi) = t
        .corners
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
            (lo.min(c[0]), hi.max(c[0]))
        });
    let Some((x0, x1)) = pixel_span(lo, hi, res) else {
        return;
    };
    for row in rows.0..=rows.1 {
        let y = row as f64 + 0.5;
        for col in x0..=x1 {
            let x = col as f64 + 0.5;
            let w = [edge(b, c, x, y), edge(c, a, x, y), edge(a, b, x, y)].map(|e| e / area);
            if w.iter().any(|&w| w < 0.0) {
                continue;
            }
            // 1 / depth is linear in screen space.
            let d = (1.0 / (w[0] * a[2] + w[1] * b[2] + w[2] * c[2])) as f32;
            let k = (row - first) * res + col;
            if d < depth[k] {
                depth[k] = d;
                owner[k] = t.index;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::collections::HashMap;

    pub(super) fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    pub(super) fn config(samples: usize) -> ViewScanConfig {
        ViewScanConfig {
            samples,
            ..ViewScanConfig::default()
        }
    }

    /// An axis-aligned box of 12 triangles between two corners.
    pub(super) fn cube(lo: Point, hi: Point) -> TriangleMesh {
        let vertices = (0..8)
            .map(|i| [0, 1, 2].map(|k| if i >> k & 1 == 0 { lo[k] } else { hi[k] }))
            .collect();
        let quads = [
            [0, 2, 6, 4],
            [1, 3, 7, 5],
            [0, 1, 5, 4],
            [2, 3, 7, 6],
            [0, 1, 3, 2],
            [4, 5, 7, 6],
        ];
        let triangles = quads
            .iter()
            .flat_map(|&[a, b, c, d]| [[a, b, c], [a, c, d]])
            .collect();
        TriangleMesh {
            vertices,
            triangles,
        }
    }

    /// A unit sphere: an icosahedron subdivided `levels` times (20·4^levels triangles).
    pub(super) fn icosphere(levels: usize) -> TriangleMesh {
        let t = (1.0 + 5f64.sqrt()) / 2.0;
        let mut vertices: Vec<V3> = [
            [-1., t, 0.],
            [1., t, 0.],
            [-1., -t, 0.],
            [1., -t, 0.],
            [0., -1., t],
            [0., 1., t],
            [0., -1., -t],
            [0., 1., -t],
            [t, 0., -1.],
            [t, 0., 1.],
            [-t, 0., -1.],
            [-t, 0., 1.],
        ]
        .map(normalize)
        .to_vec();
        let mut faces: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..levels {
            let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
            let mut split = |a: u32, b: u32, v: &mut Vec<V3>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    v.push(normalize(add(v[a as usize], v[b as usize])));
                    v.len() as u32 - 1
                })
            };
            faces = faces
                .iter()
                .flat_map(|&[a, b, c]| {
                    let ab = split(a, b, &mut vertices);
                    let bc = split(b, c, &mut vertices);
                    let ca = split(c, a, &mut vertices);
                    [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
                })
                .collect();
        }
        TriangleMesh {
            vertices: vertices.iter().map(|v| v.map(|c| c as f32)).collect(),
            triangles: faces,
        }
    }

    fn share(scan: &ViewScan, samples: usize) -> f64 {
        scan.part().len() as f64 / samples as f64
    }

    #[test]
    fn view_of_a_cube_from_far_along_x_is_its_front_face() {
        let mesh = cube([-0.5; 3], [0.5; 3]);
        let camera = Camera {
            position: [20.0, 0.0, 0.0],
            target: [0.0; 3],
        };
        let s = scan_from(&mesh, camera, &config(60_000), &mut rng(1)).unwrap();
        assert_eq!((s.plane_points, s.dropped), (0, 0));
        assert_eq!(s.scan.len() + s.hidden.len(), 60_000);
        let front = s.scan.iter().filter(|p| p[0] > 0.49).count();
        assert!(front as f64 >= 0.99 * s.scan.len() as f64, "{front}");
        let share = share(&s, 60_000);
        assert!((share - 1.0 / 6.0).abs() < 0.01, "visible share {share}");
        assert!(
            s.hidden.iter().all(|p| p[0] < 0.4999),
            "no front-face point is hidden"
        );
    }

    #[test]
    fn view_straight_down_the_z_axis_is_the_top_face() {
        let mesh = cube([-0.5; 3], [0.5; 3]);
        let camera = Camera {
            position: [0.0, 0.0, 20.0],
            target: [0.0; 3],
        };
        let s = scan_from(&mesh, camera, &config(30_000), &mut rng(2)).unwrap();
        let top = s.scan.iter().filter(|p| p[2] > 0.49).count();
        assert!(top as f64 >= 0.99 * s.scan.len() as f64, "{top}");
        let share = share(&s, 30_000);
        assert!((share - 1.0 / 6.0).abs() < 0.01, "visible share {share}");
    }

    #[test]
    fn view_of_a_convex_mesh_is_at_most_half_its_surface() {
        let mut r = rng(3);
        for mesh in [cube([0.0; 3], [2.0, 1.0, 0.5]), icosphere(3)] {
            for _ in 0..6 {
                let s = scan_view(&mesh, &config(20_000), &mut r).unwrap();
                assert_eq!(s.scan.len() + s.hidden.len(), 20_000);
                let share = share(&s, 20_000);
                // At most half (a box shows one face of each opposite pair), up to the
                // silhouette's rim.
                assert!(share > 0.05 && share <= 0.505, "visible share {share}");
            }
        }
    }

    #[test]
    fn view_of_a_sphere_is_the_spherical_cap_seen_from_the_camera() {
        // From distance d a unit sphere shows the cap beyond the tangent circle, (1 - 1/d) / 2
        // of its area; the icosphere's flat faces show 1–2 % more.
        let mesh = icosphere(4);
        let dir = normalize([1.0, -2.0, 0.5]);
        for d in [1.5, 2.0, 4.0] {
            let camera = Camera {
                position: dir.map(|c| c * d),
                target: [0.0; 3],
            };
            let s = scan_from(&mesh, camera, &config(100_000), &mut rng(4)).unwrap();
            let want = (1.0 - 1.0 / d) / 2.0;
            let got = share(&s, 100_000);
            assert!((got / want - 1.0).abs() < 0.04, "d {d}: {got} vs {want}");
        }
    }

    #[test]
    fn view_agrees_with_ray_casting_against_every_triangle() {
        // A sphere half hidden behind a slab, and the slab's own faces.
        let mut mesh = icosphere(3);
        mesh.append(&cube([1.3, -0.2, -1.0], [1.4, 1.2, 1.0]));
        let triangles = corners(&mesh);
        let mut r = rng(12);
        let behind_slab = Camera {
            position: [5.0, 0.8, 0.3],
            target: [0.0; 3],
        };
        for camera in [
            behind_slab,
            random_camera(&mesh, &config(1), &mut r).unwrap(),
        ] {
            let s = scan_from(&mesh, camera, &config(20_000), &mut r).unwrap();
            let eye = camera.position;
            let seen = |p: &Point| {
                let ray = sub(p.map(f64::from), eye);
                let stop = 1.0 - 1e-4 / norm(ray);
                !triangles.iter().any(|t| crosses(t, eye, ray, stop))
            };
            let false_seen = s.scan.par_iter().filter(|p| !seen(p)).count();
            let false_hidden = s.hidden.par_iter().filter(|p| seen(p)).count();
            assert!(
                false_seen < 200,
                "{false_seen} of {} wrongly seen",
                s.scan.len()
            );
            assert!(false_hidden < 20, "{false_hidden} wrongly hidden");
        }
    }

    #[test]
    fn view_random_cameras_keep_their_distance_and_elevation() {
        let mesh = cube([0.0; 3], [4.0, 2.0, 2.0]);
        let radius = 6f64.sqrt();
        let centre = [2.0, 1.0, 1.0];
        let cfg = ViewScanConfig {
            min_direction_z: 0.25,
            distance: Span(2.0, 2.5),
            ..ViewScanConfig::default()
        };
        let mut r = rng(5);
        let mut lowest = f64::INFINITY;
        for _ in 0..200 {
            let c = random_camera(&mesh, &cfg, &mut r).unwrap();
            assert_eq!(c.target, centre);
            let d = sub(c.position, centre);
            let dist = norm(d) / radius;
            assert!((2.0 - 1e-9..=2.5 + 1e-9).contains(&dist), "{dist}");
            assert!(d[2] / norm(d) >= 0.25 - 1e-9);
            lowest = lowest.min(d[2] / norm(d));
        }
        assert!(lowest < 0.3, "directions reach down to the limit: {lowest}");
    }

    fn on_box(p: &Point, lo: Point, hi: Point) -> bool {
        let inside = (0..3).all(|k| p[k] >= lo[k] - 1e-4 && p[k] <= hi[k] + 1e-4);
        let on_face = (0..3).any(|k| (p[k] - lo[k]).abs() < 1e-4 || (p[k] - hi[k]).abs() < 1e-4);
        inside && on_face
    }

    #[test]
    fn view_support_plane_is_scanned_flagged_and_never_hidden() {
        let (lo, hi) = ([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0]);
        let mesh = cube(lo, hi);
        let above = Camera {
            position: [2.0, 1.0, 1.5],
            target: [0.0, 0.0, 0.5],
        };
        let floating = config(40_000);
        let standing = ViewScanConfig {
            support_plane: Some(SupportPlane::default()),
            ..floating.clone()
        };
        let s = scan_from(&mesh, above, &standing, &mut rng(6)).unwrap();
        assert!(s.plane_points > 1000, "{} plane points", s.plane_points);
        let tolerance = 3.0 * standing.depth_tolerance * 0.75f64.sqrt();
        for p in s.plane() {
            assert!(p[2] <= 0.0 && f64::from(p[2]) > -tolerance, "{p:?}");
            // The part hides the plane where it stands, and the plane ends at the margin.
            assert!(p[0].abs().max(p[1].abs()) > 0.49, "{p:?} under the part");
            assert!(
                p[0].abs().max(p[1].abs()) <= 1.0 + 1e-4,
                "{p:?} past the margin"
            );
        }
        assert!(s.part().iter().chain(&s.hidden).all(|p| on_box(p, lo, hi)));
        assert_eq!(s.part().len() + s.hidden.len(), 40_000);
        // Seen from above the plane hides nothing of the part.
        let bare = scan_from(&mesh, above, &floating, &mut rng(6)).unwrap();
        assert_eq!((bare.scan.as_slice(), &bare.hidden), (s.part(), &s.hidden));
        // Seen from below the plane hides all of it.
        let below = Camera {
            position: [0.2, 0.1, -3.0],
            target: [0.0, 0.0, 0.5],
        };
        let s = scan_from(&mesh, below, &standing, &mut rng(6)).unwrap();
        assert!(s.plane_points > 1000 && s.part().is_empty());
        assert_eq!(s.hidden.len(), 40_000);
    }

    #[test]
    fn view_support_plane_is_sampled_at_the_part_density() {
        // A unit square seen from far straight above: the image just holds its bounding circle,
        // so the plane in view is a √2 × √2 square less the unit square the part hides, as much
        // area as the part's.
        let square = TriangleMesh {
            vertices: vec![
                [-0.5, -0.5, 0.],
                [0.5, -0.5, 0.],
                [0.5, 0.5, 0.],
                [-0.5, 0.5, 0.],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let camera = Camera {
            position: [0.0, 0.0, 50.0],
            target: [0.0; 3],
        };
        let cfg = ViewScanConfig {
            support_plane: Some(SupportPlane::default()),
            ..config(40_000)
        };
        let s = scan_from(&square, camera, &cfg, &mut rng(13)).unwrap();
        let ratio = s.plane_points as f64 / s.part().len() as f64;
        assert!((ratio - 1.0).abs() < 0.03, "plane / part points {ratio}");
    }

    #[test]
    fn view_noise_moves_scanned_points_by_sigma() {
        let mesh = cube([0.0; 3], [2.0, 1.0, 0.5]);
        let camera = Camera {
            position: [4.0, 3.0, 2.5],
            target: [1.0, 0.5, 0.25],
        };
        let clean = scan_from(&mesh, camera, &config(40_000), &mut rng(7)).unwrap();
        let noisy_cfg = ViewScanConfig {
            noise: 0.01,
            ..config(40_000)
        };
        let noisy = scan_from(&mesh, camera, &noisy_cfg, &mut rng(7)).unwrap();
        assert_eq!(clean.hidden, noisy.hidden, "the truth stays noise-free");
        assert_eq!(clean.scan.len(), noisy.scan.len());
        let sigma = 0.01 * rms_radius(clean.scan.iter());
        let ms = clean
            .scan
            .iter()
            .zip(&noisy.scan)
            .map(|(a, b)| f64::from(crate::cloud::dist_sq(a, b)))
            .sum::<f64>()
            / (3.0 * clean.scan.len() as f64);
        assert!(
            (ms.sqrt() / sigma - 1.0).abs() < 0.03,
            "{} vs {sigma}",
            ms.sqrt()
        );
    }

    #[test]
    fn view_density_falls_off_with_distance_and_incidence() {
        // A 10 × 2 strip seen from near one end, at a slant.
        let strip = TriangleMesh {
            vertices: vec![[0., -1., 0.], [10., -1., 0.], [10., 1., 0.], [0., 1., 0.]],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let camera = Camera {
            position: [-1.0, 0.0, 1.0],
            target: [5.0, 0.0, 0.0],
        };
        let eye = camera.position;
        let dist = |p: &Point| norm(sub(p.map(f64::from), eye));
        let all = scan_from(&strip, camera, &config(60_000), &mut rng(8)).unwrap();
        assert!(
            all.hidden.len() < 600,
            "only the rim is lost: {}",
            all.hidden.len()
        );
        let near = all.scan.iter().map(dist).fold(f64::INFINITY, f64::min);
        let mut d: Vec<f64> = all.scan.iter().map(dist).collect();
        d.sort_by(f64::total_cmp);
        let median = d[d.len() / 2];
        let run = |distance_falloff, incidence_falloff| {
            let cfg = ViewScanConfig {
                distance_falloff,
                incidence_falloff,
                ..config(60_000)
            };
            scan_from(&strip, camera, &cfg, &mut rng(8)).unwrap()
        };
        for by_distance in [true, false] {
            let s = run(by_distance, !by_distance);
            // (d_min / d)², or |cos| = height / distance for a horizontal strip.
            let p = |q: &Point| {
                if by_distance {
                    (near / dist(q)).powi(2)
                } else {
                    1.0 / dist(q)
                }
            };
            assert_eq!(s.dropped + s.scan.len(), all.scan.len());
            let want: f64 = all.scan.iter().map(p).sum();
            let got = s.scan.len() as f64;
            assert!(
                (got / want - 1.0).abs() < 0.03,
                "{got} kept, {want} expected"
            );
            let close = s.scan.iter().filter(|q| dist(q) < median).count();
            assert!(
                close as f64 > 1.5 * (s.scan.len() - close) as f64,
                "{close}"
            );
        }
    }

    #[test]
    fn view_bad_configs_meshes_and_cameras_are_errors() {
        let mesh = cube([0.0; 3], [1.0; 3]);
        let invalid = |cfg: ViewScanConfig| {
            matches!(
                scan_view(&mesh, &cfg, &mut rng(9)),
                Err(SynthError::InvalidParameter(_))
            )
        };
        let d = ViewScanConfig::default;
        assert!(matches!(d().validate(), Ok(())));
        assert!(matches!(
            ViewScanConfig { samples: 0, ..d() }.validate(),
            Err(SynthError::ZeroPoints)
        ));
        for cfg in [
            ViewScanConfig {
                resolution: 0,
                ..d()
            },
            ViewScanConfig {
                depth_tolerance: f64::NAN,
                ..d()
            },
            ViewScanConfig {
                depth_tolerance: 0.0,
                ..d()
            },
            ViewScanConfig {
                distance: Span(1.0, 2.0),
                ..d()
            },
            ViewScanConfig {
                distance: Span(2.0, 1.5),
                ..d()
            },
            ViewScanConfig {
                distance: Span(2.0, f64::INFINITY),
                ..d()
            },
            ViewScanConfig {
                min_direction_z: 1.5,
                ..d()
            },
            ViewScanConfig {
                min_direction_z: f64::NAN,
                ..d()
            },
            ViewScanConfig { noise: -0.1, ..d() },
            ViewScanConfig {
                noise: f64::NAN,
                ..d()
            },
            ViewScanConfig {
                support_plane: Some(SupportPlane { margin: -1.0 }),
                ..d()
            },
        ] {
            assert!(invalid(cfg.clone()), "{cfg:?}");
        }
        let cfg = config(100);
        let scan = |m: &TriangleMesh| scan_view(m, &cfg, &mut rng(9)).err();
        assert!(matches!(
            scan(&TriangleMesh::default()),
            Some(SynthError::Cloud(CloudError::Empty))
        ));
        let mut nan = mesh.clone();
        nan.vertices[3][1] = f32::NAN;
        assert!(matches!(
            scan(&nan),
            Some(SynthError::Cloud(CloudError::NonFinite { index: 3 }))
        ));
        let mut past = mesh.clone();
        past.triangles[5][2] = 8;
        assert!(matches!(scan(&past), Some(SynthError::InvalidParameter(_))));
        let point = TriangleMesh {
            vertices: vec![[1.0; 3]; 3],
            triangles: vec![[0, 1, 2]],
        };
        assert!(matches!(
            scan(&point),
            Some(SynthError::Cloud(CloudError::Degenerate))
        ));
        for (position, target) in [
            ([0.6, 0.5, 0.5], [0.0; 3]),
            ([3.0; 3], [3.0; 3]),
            ([f64::NAN, 0.0, 0.0], [0.0; 3]),
            ([3.0, 0.5, 0.5], [3.0, 0.5, 10.0]),
        ] {
            let camera = Camera { position, target };
            assert!(
                matches!(
                    scan_from(&mesh, camera, &cfg, &mut rng(9)),
                    Err(SynthError::InvalidParameter(_))
                ),
                "{camera:?}"
            );
        }
    }

    #[test]
    fn view_scans_repeat_for_a_seed_and_configs_round_trip() {
        let mesh = icosphere(2);
        let cfg = ViewScanConfig {
            samples: 20_000,
            noise: 0.005,
            distance_falloff: true,
            incidence_falloff: true,
            min_direction_z: 0.2,
            support_plane: Some(SupportPlane { margin: 0.3 }),
            ..ViewScanConfig::default()
        };
        let a = scan_view(&mesh, &cfg, &mut rng(10)).unwrap();
        assert_eq!(a, scan_view(&mesh, &cfg, &mut rng(10)).unwrap());
        assert_ne!(a.scan, scan_view(&mesh, &cfg, &mut rng(11)).unwrap().scan);
        assert!(a.plane_points > 0 && a.dropped > 0);
        let json = serde_json::to_string(&cfg).unwrap();
        assert_eq!(serde_json::from_str::<ViewScanConfig>(&json).unwrap(), cfg);
        assert_eq!(
            serde_json::from_str::<ViewScanConfig>(r#"{"noise": 0.01}"#).unwrap(),
            ViewScanConfig {
                noise: 0.01,
                ..ViewScanConfig::default()
            }
        );
    }
}
