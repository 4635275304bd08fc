//! Spatial queries: a surface model over a triangle mesh, exact closest points on one triangle,
//! and the narrow band that finds the closest triangle in constant time.

pub mod band;
pub mod surface;
pub mod triangle;
