//! Point clouds and the geometry every other part builds on: the [`PointCloud`] type,
//! PF-Net normalisation as an invertible [`Transform`], farthest point sampling,
//! nearest-neighbour queries, triangle-mesh surface sampling and PF-Net's viewpoint crop.

pub mod answer;
pub mod crop;
pub mod fps;
pub mod knn;
pub mod mesh;
pub mod normalize;
pub mod plane;

pub(crate) mod vec3;

use thiserror::Error;

/// One point: x, y, z in the cloud's units (millimetres from a scanner, unit sphere once normalised).
pub type Point = [f32; 3];

/// Scalar type a per-point attribute had in its source file, kept so a writer can restore it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScalarKind {
    /// Signed 8-bit integer.
    I8,
    /// Unsigned 8-bit integer.
    U8,
    /// Signed 16-bit integer.
    I16,
    /// Unsigned 16-bit integer.
    U16,
    /// Signed 32-bit integer.
    I32,
    /// Unsigned 32-bit integer.
    U32,
    /// 32-bit float.
    F32,
    /// 64-bit float (stored here as f32).
    F64,
}

impl ScalarKind {
    /// Every kind, narrowest integers first.
    pub const ALL: [ScalarKind; 8] = [
        ScalarKind::I8,
        ScalarKind::U8,
        ScalarKind::I16,
        ScalarKind::U16,
        ScalarKind::I32,
        ScalarKind::U32,
        ScalarKind::F32,
        ScalarKind::F64,
    ];
}

/// A named per-point scalar (colour channel, intensity, normal component, source mask, …).
///
/// Values are held as `f32`: exact for every integer kind up to 2²⁴, which covers the
/// attributes scanners write; `kind` remembers the source type for writing back.
#[derive(Debug, Clone, PartialEq)]
pub struct Attribute {
    /// Property name as in the file (`red`, `intensity`, `nx`, `source`, …).
    pub name: String,
    /// Scalar type in the source file.
    pub kind: ScalarKind,
    /// One value per point.
    pub values: Vec<f32>,
}

/// A point cloud: positions plus optional per-point attributes of the same length.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Point positions.
    pub points: Vec<Point>,
    /// Per-point attributes; each has exactly `points.len()` values.
    pub attributes: Vec<Attribute>,
}

/// Geometry errors: clouds that cannot be processed as asked.
#[derive(Debug, Error, PartialEq)]
pub enum CloudError {
    /// The operation needs at least one point.
    #[error("the point cloud is empty")]
    Empty,
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Index of the first offending point.
        index: usize,
    },
    /// All points coincide, so the cloud has no extent to normalise by.
    #[error("all points coincide: the cloud has zero extent")]
    Degenerate,
    /// A direction (the `up` of an upright frame) that is zero or not finite.
    #[error("the up direction must be a finite vector of non-zero length")]
    BadDirection,
    /// An attribute's length differs from the number of points.
    #[error("attribute `{name}` has {got} values for {expected} points")]
    AttributeLength {
        /// Attribute name.
        name: String,
        /// Values present.
        got: usize,
        /// Points in the cloud.
        expected: usize,
    },
}

impl PointCloud {
    /// A cloud of bare positions.
    pub fn from_points(points: Vec<Point>) -> Self {
        Self {
            points,
            attributes: Vec::new(),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The attribute called `name`, if present.
    pub fn attribute(&self, name: &str) -> Option<&Attribute> {
        self.attributes.iter().find(|a| a.name == name)
    }

    /// Checks that every coordinate is finite and every attribute has one value per point.
    pub fn validate(&self) -> Result<(), CloudError> {
        if let Some(index) = self
            .points
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(CloudError::NonFinite { index });
        }
        for a in &self.attributes {
            if a.values.len() != self.points.len() {
                return Err(CloudError::AttributeLength {
                    name: a.name.clone(),
                    got: a.values.len(),
                    expected: self.points.len(),
                });
            }
        }
        Ok(())
    }

    /// The sub-cloud at `indices` (in that order, repeats allowed), attributes included.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        PointCloud {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            attributes: self
                .attributes
                .iter()
                .map(|a| Attribute {
                    name: a.name.clone(),
                    kind: a.kind,
                    values: indices.iter().map(|&i| a.values[i]).collect(),
                })
                .collect(),
        }
    }

    /// Axis-aligned bounding box as (min, max); `None` for an empty cloud.
    pub fn bounds(&self) -> Option<(Point, Point)> {
        let first = *self.points.first()?;
        Some(self.points.iter().fold((first, first), |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])],
                [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])],
            )
        }))
    }
}

/// Squared Euclidean distance between two points.
#[inline]
pub fn dist_sq(a: &Point, b: &Point) -> f32 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}
