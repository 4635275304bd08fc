//! Spatial queries: a surface model over a triangle mesh, exact closest points on one triangle,
//! the narrow band that finds the closest triangle in constant time (and the tree behind it),
//! and depth maps of posed models through a camera.

pub mod band;
pub mod distance;
pub mod normals;
pub mod render;
pub mod surface;
pub mod tree;
pub mod triangle;
