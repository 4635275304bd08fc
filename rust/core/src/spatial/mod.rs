//! Spatial queries: a surface model over a triangle mesh, exact closest points on one triangle,
//! the narrow band that finds the closest triangle in constant time, and depth maps of posed
//! models through a camera.

pub mod band;
pub mod render;
pub mod surface;
pub mod triangle;
