//! Spatial queries: a surface model over a triangle mesh.

pub mod surface;
