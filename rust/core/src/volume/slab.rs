//! A z-range of the output volume owned by one thread while a frame is inserted.
//!
//! Frames are inserted one after another; within a frame the volume is cut into slabs along z
//! and each slab is updated by one task, visiting the frame's pixels in the same order as a
//! single thread would. Every voxel therefore sees the same sequence of updates whatever the
//! number of threads, and the result is bit for bit the same.

use super::pixel::Pixel;

pub struct Slab<'a, T, A> {
    /// first and one-past-last z index owned
    pub z0: i32,
    pub z1: i32,
    pub nx: i32,
    pub ny: i32,
    pub comps: usize,
    /// voxel values of z0..z1, x fastest, components interleaved
    pub data: &'a mut [T],
    /// accumulation of z0..z1
    pub acc: &'a mut [A],
    /// clean MEAN / IMPORTANCE: weighted sums of z0..z1 (empty otherwise)
    pub sum: &'a mut [f32],
    /// voxels whose PLUS accumulation saturated
    pub overflow: u64,
}

impl<T: Pixel, A> Slab<'_, T, A> {
    /// Offset of voxel (x, y, z), z inside the slab.
    #[inline]
    pub fn voxel(&self, x: i32, y: i32, z: i32) -> usize {
        ((z - self.z0) as usize * self.ny as usize + y as usize) * self.nx as usize + x as usize
    }

    #[inline]
    pub fn owns(&self, z: i32) -> bool {
        z >= self.z0 && z < self.z1
    }
}

/// Pixels `a..=b` of one row of a single-component frame on the double-precision path: the
/// row, its importance weights, its voxel position `base + step * u` at pixel `u`, and the
/// rejection threshold.
pub struct Segment<'a, T> {
    pub line: &'a [T],
    pub importance: Option<&'a [u8]>,
    pub base: [f64; 3],
    pub step: [f64; 3],
    pub a: i32,
    pub b: i32,
    pub reject: Option<f64>,
}

/// Pixel sub-range `[a, b]` of `start..=end` whose position along z, `pz0 + (i - start) * dz`
/// (in voxel units), can land in `z0..z1`: nearest neighbour rounds, so `z0 - 1/2 <= pz <
/// z1 - 1/2`; trilinear splatting reaches `floor(pz) + 1`, so `z0 - 1 <= pz < z1`. A superset
/// (one pixel and a little rounding slack either side): callers still check each pixel.
pub fn row_range(pz_start: f64, dz: f64, start: i32, end: i32, z0: i32, z1: i32, linear: bool) -> (i32, i32) {
    const SLACK: f64 = 1e-3;
    let (lo, hi) = if linear {
        (z0 as f64 - 1.0 - SLACK, z1 as f64 + SLACK)
    } else {
        (z0 as f64 - 0.5 - SLACK, z1 as f64 - 0.5 + SLACK)
    };
    if dz.abs() < 1e-12 {
        return if pz_start >= lo && pz_start <= hi { (start, end) } else { (start, start - 1) };
    }
    let ta = (lo - pz_start) / dz;
    let tb = (hi - pz_start) / dz;
    let (t0, t1) = if ta < tb { (ta, tb) } else { (tb, ta) };
    let a = (start as f64 + t0.floor() - 1.0).max(start as f64);
    let b = (start as f64 + t1.ceil() + 1.0).min(end as f64);
    if a > b {
        (start, start - 1)
    } else {
        (a as i32, b as i32)
    }
}
