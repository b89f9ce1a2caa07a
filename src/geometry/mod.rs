//! Geometry: triangle meshes (and, later, cameras and ray casting), at the bottom of the
//! data flow beside the TCF.

pub mod bvh;
pub mod camera;
pub mod mesh;
