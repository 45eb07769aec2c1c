//! Loaders for public benchmark layouts: ShapeNet-Part, PCN and ModelNet40.

pub mod modelnet40;
pub mod pcn;
pub mod shapenet_part;
