//! Trilinear splatting of one row segment of a single-component frame (double-precision path).
//!
//! Consecutive pixels of a row usually share the cube of eight voxels they splat into (about
//! six pixels per cube at PLUS's usual spacings). The positions, cube corners and fractions of
//! the whole segment are computed first in one straight-line pass (vectorised), then each run
//! of pixels with the same cube accumulates its eight corner contributions in registers,
//! without branches per corner, and touches the volume once per run. The arithmetic is that of
//! the per-pixel loop in `clean_insert`, in the same order, so the results are the same bits.

use super::options::mode::{IMPORTANCE, MAXIMUM, MEAN};
use super::pixel::Pixel;
use super::slab::{Segment, Slab};
use super::span::position_span;

/// Buffers reused across the rows of a frame: per pixel the cube (floor of the position) and
/// the fractions, one array per axis.
pub struct Scratch {
    cube: [Vec<i32>; 3],
    frac: [Vec<f64>; 3],
}

impl Scratch {
    pub fn new(width: usize) -> Self {
        Scratch {
            cube: [vec![0; width], vec![0; width], vec![0; width]],
            frac: [vec![0.0; width], vec![0.0; width], vec![0.0; width]],
        }
    }
}

/// The cube (floor of the position) and the fraction along one axis of pixels `a..a + n`.
#[inline(always)]
fn positions(base: f64, step: f64, a: i32, cube: &mut [i32], frac: &mut [f64]) {
    for (k, (c, t)) in cube.iter_mut().zip(frac.iter_mut()).enumerate() {
        let p = base + step * (a + k as i32) as f64;
        let f = p.floor();
        *c = f as i32;
        *t = p - f;
    }
}

/// The eight corner contributions of a run: weighted sums and total weights (MEAN,
/// IMPORTANCE) or the largest / last value and the total fraction (MAXIMUM, LATEST).
///
/// A corner is reached when its weight is positive: for MAXIMUM and LATEST every contribution
/// it takes is at least 1/8. MAXIMUM keeps the largest value that is not NaN (starting from
/// -inf, so that no "first value" test lies on the dependency chain from pixel to pixel) and
/// whether the first value the corner took was NaN, which then stays, as in the per-pixel rule
/// "take the first value, then any larger one".
struct Corners {
    value: [f64; 8],
    weight: [f64; 8],
    nan_first: [bool; 8],
}

impl Corners {
    #[inline(always)]
    fn empty<const MODE: u8>() -> Self {
        let start = if MODE == MAXIMUM { f64::NEG_INFINITY } else { 0.0 };
        Corners { value: [start; 8], weight: [0.0; 8], nan_first: [false; 8] }
    }

    /// Adds one pixel `v` entering with `weight` (0 when rejected) at fractions `t`. Written
    /// lane by lane over the eight corners (corner j = (j >> 2, (j >> 1) & 1, j & 1)) so
    /// that the compiler keeps them in vector registers.
    #[inline(always)]
    fn add<const MODE: u8>(&mut self, v: f64, weight: f32, t: &[f64; 3]) {
        let (wx, wy, wz) = ([1.0 - t[0], t[0]], [1.0 - t[1], t[1]], [1.0 - t[2], t[2]]);
        let xy = [wx[0] * wy[0], wx[0] * wy[1], wx[1] * wy[0], wx[1] * wy[1]];
        let frac = [
            xy[0] * wz[0],
            xy[0] * wz[1],
            xy[1] * wz[0],
            xy[1] * wz[1],
            xy[2] * wz[0],
            xy[2] * wz[1],
            xy[3] * wz[0],
            xy[3] * wz[1],
        ];
        match MODE {
            MEAN | IMPORTANCE => {
                // a zero weight (a rejected pixel, or a corner the pixel does not reach) adds
                // nothing: corners are applied only when their weight is positive
                let w0 = weight as f64;
                for j in 0..8 {
                    let w = w0 * frac[j];
                    self.value[j] += w * v;
                    self.weight[j] += w;
                }
            }
            MAXIMUM => {
                if weight == 0.0 {
                    return;
                }
                if v.is_nan() {
                    for j in 0..8 {
                        let take = frac[j] >= 0.125;
                        self.nan_first[j] |= take & (self.weight[j] == 0.0);
                        self.weight[j] += if take { frac[j] } else { 0.0 };
                    }
                    return;
                }
                for j in 0..8 {
                    let take = frac[j] >= 0.125;
                    self.value[j] = if take & (v > self.value[j]) { v } else { self.value[j] };
                    self.weight[j] += if take { frac[j] } else { 0.0 };
                }
            }
            _ => {
                if weight == 0.0 {
                    return;
                }
                for j in 0..8 {
                    let take = frac[j] >= 0.125;
                    self.value[j] = if take { v } else { self.value[j] };
                    self.weight[j] += if take { frac[j] } else { 0.0 };
                }
            }
        }
    }

    /// The value corner `j` contributes.
    #[inline(always)]
    fn value(&self, j: usize) -> f64 {
        if self.nan_first[j] {
            f64::NAN
        } else {
            self.value[j]
        }
    }

    /// Applies the corners of the cube at `base` that lie inside the slab.
    #[inline(always)]
    fn flush<T: Pixel, const MODE: u8>(&self, slab: &mut Slab<'_, T, f32>, base: [i32; 3], max: &[i32; 3]) {
        if base[0] >= 0
            && base[1] >= 0
            && base[0] < max[0]
            && base[1] < max[1]
            && base[2] >= slab.z0
            && base[2] + 1 < slab.z1
        {
            // the whole cube is inside: every corner is updated without a branch (a corner
            // of weight 0 gets 0 added, and keeps its value)
            let v0 = slab.voxel(base[0], base[1], base[2]);
            let (sx, sy, sz) = (1, slab.nx as usize, slab.nx as usize * slab.ny as usize);
            let offsets = [0, sz, sy, sy + sz, sx, sx + sz, sx + sy, sx + sy + sz];
            for j in 0..8 {
                let v = v0 + offsets[j];
                match MODE {
                    MEAN | IMPORTANCE => slab.sum[v] += self.value[j] as f32,
                    _ => {
                        let old = slab.data[v];
                        let value = self.value(j);
                        let replace =
                            self.weight[j] > 0.0 && (MODE != MAXIMUM || slab.acc[v] == 0.0 || old.to_f64() < value);
                        slab.data[v] = if replace { T::from_f64_trunc(value) } else { old };
                    }
                }
                slab.acc[v] += self.weight[j] as f32;
            }
            return;
        }
        for j in 0..8 {
            if !(self.weight[j] > 0.0) {
                continue;
            }
            let (x, y, z) =
                (base[0] + ((j as i32 >> 2) & 1), base[1] + ((j as i32 >> 1) & 1), base[2] + (j as i32 & 1));
            if x < 0 || y < 0 || x > max[0] || y > max[1] || !slab.owns(z) {
                continue;
            }
            let v = slab.voxel(x, y, z);
            match MODE {
                MEAN | IMPORTANCE => slab.sum[v] += self.value[j] as f32,
                MAXIMUM => {
                    if slab.acc[v] == 0.0 || slab.data[v].to_f64() < self.value(j) {
                        slab.data[v] = T::from_f64_trunc(self.value(j));
                    }
                }
                _ => slab.data[v] = T::from_f64_trunc(self.value[j]),
            }
            slab.acc[v] += self.weight[j] as f32;
        }
    }
}

/// Splats the pixels of `seg` into the slab.
pub fn insert_segment<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, f32>,
    seg: &Segment<'_, T>,
    max: &[i32; 3],
    scratch: &mut Scratch,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512f() {
        // SAFETY: the CPU supports AVX-512F (checked just above)
        return unsafe { insert_segment_avx512::<T, MODE>(slab, seg, max, scratch) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU supports AVX2 (checked just above)
        return unsafe { insert_segment_avx2::<T, MODE>(slab, seg, max, scratch) };
    }
    insert_segment_body::<T, MODE>(slab, seg, max, scratch)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn insert_segment_avx512<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, f32>,
    seg: &Segment<'_, T>,
    max: &[i32; 3],
    scratch: &mut Scratch,
) {
    insert_segment_body::<T, MODE>(slab, seg, max, scratch)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn insert_segment_avx2<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, f32>,
    seg: &Segment<'_, T>,
    max: &[i32; 3],
    scratch: &mut Scratch,
) {
    insert_segment_body::<T, MODE>(slab, seg, max, scratch)
}

#[inline(always)]
fn insert_segment_body<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, f32>,
    seg: &Segment<'_, T>,
    max: &[i32; 3],
    scratch: &mut Scratch,
) {
    let Segment { line, importance, base, step, a, b, reject } = *seg;
    // only pixels whose cube reaches the slab: cube corners at floor(p) and floor(p) + 1
    let (a, b) = position_span(base[0], step[0], -1.0, (max[0] + 1) as f64, a, b);
    let (a, b) = position_span(base[1], step[1], -1.0, (max[1] + 1) as f64, a, b);
    let (a, b) = position_span(base[2], step[2], (slab.z0 - 1) as f64, slab.z1 as f64, a, b);
    if a > b {
        return;
    }
    let (s, e) = (a as usize, b as usize + 1);
    for d in 0..3 {
        positions(base[d], step[d], a, &mut scratch.cube[d][..e - s], &mut scratch.frac[d][..e - s]);
    }
    let [cx, cy, cz] = &scratch.cube;
    let [tx, ty, tz] = &scratch.frac;
    // one run of pixels with the same cube at a time: its corners stay in registers
    let n = e - s;
    let mut k = 0;
    while k < n {
        let cube = [cx[k], cy[k], cz[k]];
        let mut end = k + 1;
        while end < n && cx[end] == cube[0] && cy[end] == cube[1] && cz[end] == cube[2] {
            end += 1;
        }
        let mut corners = Corners::empty::<MODE>();
        for j in k..end {
            let px = line[s + j];
            let mut weight = 1.0f32;
            if let Some(t) = reject {
                weight = if px.to_f64() < t { 0.0 } else { weight };
            }
            if MODE == IMPORTANCE {
                let w = importance.map_or(0, |im| im[s + j]);
                weight = if w == 0 { 0.0 } else { weight * w as f32 };
            }
            corners.add::<MODE>(px.to_f64(), weight, &[tx[j], ty[j], tz[j]]);
        }
        corners.flush::<T, MODE>(slab, cube, max);
        k = end;
    }
}
