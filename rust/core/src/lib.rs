//! echovox-core: the engine of echovox, in plain Rust (no Python types).
//!
//! Conventions (see DESIGN.md): millimetres, seconds, radians; a pose is a 4x4 homogeneous
//! matrix stored row-major as `[f64; 16]`; quaternions are scalar-last `[x, y, z, w]`.

pub mod amode;
pub mod calib;
pub mod cancel;
pub mod codec;
pub mod error;
pub mod fast_hash;
pub mod filter;
pub mod geometry;
pub mod progress;
pub mod register;
pub mod resample;
pub mod simd;
pub mod spatial;
pub mod volume;

pub use error::{CoreError, Result};
