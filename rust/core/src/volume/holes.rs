//! Hole filling after compounding, as PLUS's vtkFillHolesInVolume: every voxel that no pixel
//! reached (accumulation 0) is estimated from the reached voxels around it by the first of a
//! list of methods that succeeds. Every estimate reads only the unfilled volume, so the result
//! does not depend on the visiting order, and planes are filled in parallel.

use super::pixel::Pixel;
use super::stick::{StickChunk, StickSetup};
use super::volume_view::Volume;
use crate::error::{CoreError, Result};
use crate::{cancel, progress};
use rayon::prelude::*;
use std::sync::Mutex;

#[derive(Clone, Debug, PartialEq)]
pub enum HoleFill {
    /// Gaussian-weighted mean of the reached voxels in a size^3 cube.
    Gaussian { size: usize, stdev: f32, min_ratio: f32 },
    /// As Gaussian, each voxel's weight also multiplied by its accumulation.
    GaussianAccumulation { size: usize, stdev: f32, min_ratio: f32 },
    /// Inverse-distance-weighted mean in a size^3 cube.
    DistanceWeightInverse { size: usize, min_ratio: f32 },
    /// Mean of the reached voxels in the smallest cube (radius up to (size-1)/2) holding any.
    NearestNeighbor { size: usize, min_ratio: f32 },
    /// Linear interpolation along the best of 13 directions ("sticks") through the hole.
    Stick { length_limit: usize, sticks: usize },
}

impl HoleFill {
    pub fn check(&self) -> Result<()> {
        let size_ok = |s: usize| s >= 1 && s % 2 == 1 && s <= 31;
        match *self {
            HoleFill::Gaussian { size, stdev, .. } | HoleFill::GaussianAccumulation { size, stdev, .. } => {
                if !size_ok(size) {
                    return Err(CoreError::new(format!("hole filling size must be odd, 1..31, got {size}")));
                }
                if !(stdev.is_finite() && stdev > 0.0) {
                    return Err(CoreError::new(format!("hole filling stdev must be > 0, got {stdev}")));
                }
            }
            HoleFill::DistanceWeightInverse { size, .. } | HoleFill::NearestNeighbor { size, .. } => {
                if !size_ok(size) {
                    return Err(CoreError::new(format!("hole filling size must be odd, 1..31, got {size}")));
                }
            }
            HoleFill::Stick { length_limit, sticks } => {
                if !(2..=255).contains(&length_limit) || sticks < 1 {
                    return Err(CoreError::new(format!(
                        "STICK needs a length limit of 2..255 and at least one stick, got {length_limit} and {sticks}"
                    )));
                }
            }
        }
        Ok(())
    }

    fn kernel(&self) -> Vec<f32> {
        match *self {
            HoleFill::Gaussian { size, stdev, .. } | HoleFill::GaussianAccumulation { size, stdev, .. } => {
                let range = (size as f32 - 1.0) / 2.0;
                let divisor = (stdev as f64 * stdev as f64 * 2.0) as f32;
                let term = ((2.0 * std::f64::consts::PI).powf(1.5) * (stdev as f64).powi(3)) as f32;
                let mut k = Vec::with_capacity(size * size * size);
                for z in 0..size {
                    for y in 0..size {
                        for x in 0..size {
                            let e = -((x as f64 - range as f64).powi(2) / divisor as f64
                                + (y as f64 - range as f64).powi(2) / divisor as f64
                                + (z as f64 - range as f64).powi(2) / divisor as f64);
                            k.push(((1.0f32 / term) as f64 * e.exp()) as f32);
                        }
                    }
                }
                k
            }
            HoleFill::DistanceWeightInverse { size, .. } => {
                let range = (size as f32 - 1.0) / 2.0;
                let mut k = Vec::with_capacity(size * size * size);
                for z in 0..size {
                    for y in 0..size {
                        for x in 0..size {
                            let (dx, dy, dz) = (x as f32 - range, y as f32 - range, z as f32 - range);
                            let d = (dx * dx + dy * dy + dz * dz).sqrt();
                            k.push(if d != 0.0 { (1.0f32 / d).abs() } else { 0.0 });
                        }
                    }
                }
                k
            }
            _ => Vec::new(),
        }
    }
}

/// An accumulation value: f32 weights (double path) or PLUS's u16 counts.
pub trait Weight: Copy + Send + Sync {
    fn to_f32(self) -> f32;
}

impl Weight for f32 {
    #[inline]
    fn to_f32(self) -> f32 {
        self
    }
}

impl Weight for u16 {
    #[inline]
    fn to_f32(self) -> f32 {
        self as f32
    }
}

/// 1 where some voxel of `mask` lies within `r` voxels along every axis (a cube dilation, by
/// running counts along x, y and z). A hole outside it cannot be filled by a method that looks
/// no further than `r`, so it is skipped at once.
fn dilate(mask: &[u8], dims: [usize; 3], r: usize) -> Vec<u8> {
    let [nx, ny, nz] = dims;
    // along x: a running count per row, rows in parallel
    let mut along_x = vec![0u8; mask.len()];
    along_x.par_chunks_mut(nx).zip(mask.par_chunks(nx)).for_each(|(out, row)| {
        let mut count = 0usize;
        for k in 0..nx.min(r) {
            count += row[k] as usize;
        }
        for k in 0..nx {
            if k + r < nx {
                count += row[k + r] as usize;
            }
            if k > r {
                count -= row[k - r - 1] as usize;
            }
            out[k] = (count > 0) as u8;
        }
    });
    // along y (within each plane, planes in parallel) and then z: the same running count with
    // whole rows (planes) as elements, so the inner loops run over contiguous memory
    let mut along_y = vec![0u8; mask.len()];
    along_y
        .par_chunks_mut(nx * ny)
        .zip(along_x.par_chunks(nx * ny))
        .for_each(|(out, plane)| dilate_lines(plane, out, nx, ny, r));
    let mut along_z = vec![0u8; mask.len()];
    let plane = nx * ny;
    let chunk = plane.div_ceil(rayon::current_num_threads().max(1) * 4).max(1024);
    // z lines: split each plane's voxels into column blocks handled in parallel
    let blocks: Vec<(usize, usize)> = (0..plane).step_by(chunk).map(|a| (a, (a + chunk).min(plane))).collect();
    let results: Vec<Vec<u8>> = blocks
        .par_iter()
        .map(|&(a, b)| {
            let w = b - a;
            let src: Vec<u8> = (0..nz).flat_map(|z| along_y[z * plane + a..z * plane + b].iter().copied()).collect();
            let mut out = vec![0u8; w * nz];
            dilate_lines(&src, &mut out, w, nz, r);
            out
        })
        .collect();
    for (&(a, b), out) in blocks.iter().zip(&results) {
        let w = b - a;
        for z in 0..nz {
            along_z[z * plane + a..z * plane + b].copy_from_slice(&out[z * w..(z + 1) * w]);
        }
    }
    along_z
}

/// Cube dilation of radius `r` along the second axis of an `n` x `width` array (rows of
/// `width`): `out[k] = 1` where one of rows `k - r ..= k + r` is nonzero.
fn dilate_lines(src: &[u8], out: &mut [u8], width: usize, n: usize, r: usize) {
    let mut count = vec![0u32; width];
    let row = |k: usize| &src[k * width..(k + 1) * width];
    for k in 0..n.min(r) {
        count.iter_mut().zip(row(k)).for_each(|(c, v)| *c += *v as u32);
    }
    for k in 0..n {
        if k + r < n {
            count.iter_mut().zip(row(k + r)).for_each(|(c, v)| *c += *v as u32);
        }
        if k > r {
            count.iter_mut().zip(row(k - r - 1)).for_each(|(c, v)| *c -= *v as u32);
        }
        out[k * width..(k + 1) * width].iter_mut().zip(&count).for_each(|(o, c)| *o = (*c > 0) as u8);
    }
}

/// STICK scan buffers kept from one hole filling to the next (up to STICK_TABLE_BYTES a
/// thread: fresh pages would cost more than the scans that fill them).
#[derive(Default)]
pub struct HoleScratch(Mutex<Vec<Vec<Option<StickChunk>>>>);

/// Memory a thread's STICK scan tables may take; chunks of the volume are cut thinner beyond.
const STICK_TABLE_BYTES: usize = 128 << 20;

/// A task's scan buffers, given back to the scratch when the task ends.
struct Spare<'a> {
    sticks: Vec<Option<StickChunk>>,
    home: &'a HoleScratch,
}

impl Drop for Spare<'_> {
    fn drop(&mut self) {
        if let Ok(mut s) = self.home.0.lock() {
            s.push(std::mem::take(&mut self.sticks));
        }
    }
}

/// Fills the holes of `data` (voxels with `acc == 0`) with the first method of `methods` that
/// succeeds for each; holes no method fills stay 0. Returns the filled volume and the number
/// of holes left.
pub fn fill_holes<T: Pixel, A: Weight>(
    data: &[T],
    acc: &[A],
    dims: [usize; 3],
    comps: usize,
    methods: &[HoleFill],
) -> Result<(Vec<T>, usize)> {
    fill_holes_with(data, acc, dims, comps, methods, &HoleScratch::default())
}

/// [`fill_holes`] with scan buffers taken from and returned to `scratch`.
pub fn fill_holes_with<T: Pixel, A: Weight>(
    data: &[T],
    acc: &[A],
    dims: [usize; 3],
    comps: usize,
    methods: &[HoleFill],
    scratch: &HoleScratch,
) -> Result<(Vec<T>, usize)> {
    for m in methods {
        m.check()?;
    }
    let n = dims[0] * dims[1] * dims[2];
    if data.len() != n * comps || acc.len() != n {
        return Err(CoreError::new("data and accumulation must match the volume dimensions"));
    }
    cancel::check()?;
    let mut filled = vec![0u8; n];
    filled.par_chunks_mut(1 << 16).zip(acc.par_chunks(1 << 16)).for_each(|(f, a)| {
        if cancel::requested() {
            return;
        }
        for (f, a) in f.iter_mut().zip(a) {
            *f = (a.to_f32() != 0.0) as u8;
        }
    });
    cancel::check()?;
    let vol = Volume { data, acc, filled: &filled, dims: dims.map(|d| d as i32), comps };
    let kernels: Vec<Vec<f32>> = methods.iter().map(|m| m.kernel()).collect();
    let setups: Vec<Option<StickSetup>> = methods
        .iter()
        .map(|m| match *m {
            HoleFill::Stick { length_limit, sticks } => Some(StickSetup::new(length_limit, sticks)),
            _ => None,
        })
        .collect();
    // a hole farther than a method's reach from every filled voxel is skipped at once (STICK
    // knows that from its scans)
    let reach: Vec<Vec<u8>> = methods
        .iter()
        .map(|m| match *m {
            HoleFill::Stick { .. } => Vec::new(),
            HoleFill::Gaussian { size, .. }
            | HoleFill::GaussianAccumulation { size, .. }
            | HoleFill::DistanceWeightInverse { size, .. }
            | HoleFill::NearestNeighbor { size, .. } => dilate(&filled, dims, (size - 1) / 2),
        })
        .collect();
    let plane = dims[0] * dims[1];
    // chunks of z planes (the scans of a chunk cover the planes its sticks reach, its halo)
    let halo = methods
        .iter()
        .map(|m| if let HoleFill::Stick { length_limit, .. } = *m { length_limit - 1 } else { 0 })
        .max()
        .unwrap_or(0);
    let threads = rayon::current_num_threads().max(1);
    // a few chunks per thread, each at least two halos deep, and thin enough that a thread's
    // scan tables (26 bytes a voxel, halo included) stay within STICK_TABLE_BYTES
    let by_memory = (STICK_TABLE_BYTES / (26 * plane.max(1))).saturating_sub(halo);
    let chunk = dims[2].div_ceil(threads * 3).min(by_memory).max(2 * halo).max(8).min(dims[2]);
    // the volume as it is; the holes are written below
    cancel::check()?;
    let mut out = super::copy_cancellable(data)?;
    progress::begin(dims[2] as u64);
    let left: usize = out
        .par_chunks_mut(chunk * plane * comps)
        .enumerate()
        .map_init(
            || {
                let spare = scratch
                    .0
                    .lock()
                    .ok()
                    .and_then(|mut s| s.pop())
                    .filter(|s: &Vec<Option<StickChunk>>| s.len() == setups.len());
                Spare {
                    sticks: spare
                        .unwrap_or_else(|| setups.iter().map(|s| s.as_ref().map(|_| StickChunk::new())).collect()),
                    home: scratch,
                }
            },
            |spare, (ci, slice)| {
                if cancel::requested() {
                    return 0;
                }
                let sticks = &mut spare.sticks;
                let (z0, z1) = (ci * chunk, ((ci + 1) * chunk).min(dims[2]));

                for (st, setup) in sticks.iter_mut().zip(&setups) {
                    if let (Some(st), Some(setup)) = (st, setup) {
                        st.prepare(setup, &filled, dims, z0, z1);
                    }
                }
                let mut left = 0;
                if let ([Some(st)], [Some(setup)]) = (&mut sticks[..], &setups[..]) {
                    // the usual single STICK element: a plane at a time, and only the holes
                    // that have a stick are visited
                    for z in z0..z1 {
                        if cancel::requested() {
                            return left;
                        }
                        progress::advance(1);
                        let local = (z - z0) * plane;
                        let fplane = &filled[z * plane..(z + 1) * plane];
                        left += st.prepare_rows(setup, dims, z, 0..dims[1], fplane);
                        // holes without a stick stay 0, as below
                        let out = &mut slice[local * comps..(local + plane) * comps];
                        if comps == 1 {
                            for (o, &f) in out.iter_mut().zip(fplane) {
                                *o = if f == 0 { T::default() } else { *o };
                            }
                        } else {
                            for (o, &f) in out.chunks_exact_mut(comps).zip(fplane) {
                                if f == 0 {
                                    o.fill(T::default());
                                }
                            }
                        }
                        for &x in st.holes() {
                            let x = x as usize;
                            for c in 0..comps {
                                // a hole that has a stick has an estimate for every component
                                out[x * comps + c] = st.estimate(setup, &vol, z * plane + x, x, c).unwrap_or_default();
                            }
                        }
                    }

                    return left;
                }
                for z in z0..z1 {
                    if cancel::requested() {
                        return left;
                    }
                    progress::advance(1);
                    for y in 0..dims[1] {
                        let row = (z * dims[1] + y) * dims[0];
                        let local = row - z0 * plane;
                        if filled[row..row + dims[0]].iter().all(|&f| f != 0) {
                            continue;
                        }
                        for (st, setup) in sticks.iter_mut().zip(&setups) {
                            if let (Some(st), Some(setup)) = (st, setup) {
                                st.prepare_rows(setup, dims, z, y..y + 1, &filled[row..row + dims[0]]);
                            }
                        }
                        for x in 0..dims[0] {
                            let v = row + x;
                            if filled[v] != 0 {
                                continue;
                            }
                            let o = &mut slice[(local + x) * comps..(local + x + 1) * comps];
                            let pos = [x as i32, y as i32, z as i32];
                            let mut all = true;
                            for (c, oc) in o.iter_mut().enumerate() {
                                let got =
                                    methods.iter().enumerate().find_map(|(k, m)| match (&sticks[k], &setups[k]) {
                                        (Some(st), Some(setup)) => st.estimate(setup, &vol, v, x, c),
                                        _ if reach[k][v] == 0 => None,
                                        _ => estimate(&vol, m, &kernels[k], pos, c),
                                    });
                                *oc = got.unwrap_or_default();
                                all &= got.is_some();
                            }
                            if !all {
                                left += 1;
                            }
                        }
                    }
                }
                left
            },
        )
        .sum();
    // a chunk that saw a stop request ended early: its planes are not filled
    cancel::check()?;
    Ok((out, left))
}

fn estimate<T: Pixel, A: Weight>(
    vol: &Volume<'_, T, A>,
    method: &HoleFill,
    kernel: &[f32],
    p: [i32; 3],
    c: usize,
) -> Option<T> {
    match *method {
        HoleFill::Gaussian { size, min_ratio, .. } | HoleFill::DistanceWeightInverse { size, min_ratio } => {
            weighted(vol, kernel, size, min_ratio, p, c, false)
        }
        HoleFill::GaussianAccumulation { size, min_ratio, .. } => weighted(vol, kernel, size, min_ratio, p, c, true),
        HoleFill::NearestNeighbor { size, min_ratio } => nearest(vol, size, min_ratio, p, c),
        HoleFill::Stick { length_limit, sticks } => super::stick::stick(vol, length_limit as i32, sticks, p, c),
    }
}

fn weighted<T: Pixel, A: Weight>(
    vol: &Volume<'_, T, A>,
    kernel: &[f32],
    size: usize,
    min_ratio: f32,
    p: [i32; 3],
    c: usize,
    by_acc: bool,
) -> Option<T> {
    let r = (size as i32 - 1) / 2;
    let (mut sum, mut wsum, mut known) = (0.0f64, 0.0f64, 0usize);
    // x outermost, z innermost: PLUS's summation order
    for x in p[0] - r..=p[0] + r {
        for y in p[1] - r..=p[1] + r {
            for z in p[2] - r..=p[2] + r {
                if !vol.inside(x, y, z) {
                    continue;
                }
                let v = vol.index(x, y, z);
                let a = vol.acc[v].to_f32();
                if a == 0.0 {
                    continue;
                }
                let k = (size as i32 * size as i32 * (z - p[2] + r) + size as i32 * (y - p[1] + r) + (x - p[0] + r))
                    as usize;
                let w = if by_acc { a as f64 * kernel[k] as f64 } else { kernel[k] as f64 };
                sum += vol.data[v * vol.comps + c].to_f64() * w;
                wsum += w;
                known += 1;
            }
        }
    }
    if wsum == 0.0 || (known as f64 / (size * size * size) as f64) <= min_ratio as f64 {
        return None;
    }
    Some(T::from_f64_trunc(sum / wsum))
}

fn nearest<T: Pixel, A: Weight>(
    vol: &Volume<'_, T, A>,
    size: usize,
    min_ratio: f32,
    p: [i32; 3],
    c: usize,
) -> Option<T> {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for r in 1..=(size as i32 - 1) / 2 {
        for x in p[0] - r..=p[0] + r {
            for y in p[1] - r..=p[1] + r {
                for z in p[2] - r..=p[2] + r {
                    if vol.inside(x, y, z) {
                        let v = vol.index(x, y, z);
                        if vol.filled[v] != 0 {
                            sum += vol.data[v * vol.comps + c].to_f64();
                            count += 1;
                        }
                    }
                }
            }
        }
        if count > 0 {
            break;
        }
    }
    if count == 0 || (count as f64 / (size * size * size) as f64) <= min_ratio as f64 {
        return None;
    }
    Some(T::from_f64_trunc(sum / count as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stick_interpolates_a_gap_as_plus_does() {
        // a 5x1x1 line: 10, hole, hole, 40, 50. PLUS weighs the far end by (near steps + 1) /
        // (steps forward + steps back + 1), then truncates: x=1 gets 10/2 + 40/2 = 25 and
        // x=2 gets 10/4 + 40 * 3/4 = 32.5 -> 32
        let data: Vec<u8> = vec![10, 0, 0, 40, 50];
        let acc = vec![1.0, 0.0, 0.0, 1.0, 1.0];
        let (out, left) =
            fill_holes(&data, &acc, [5, 1, 1], 1, &[HoleFill::Stick { length_limit: 9, sticks: 1 }]).unwrap();
        assert_eq!(out, vec![10, 25, 32, 40, 50]);
        assert_eq!(left, 0);
    }

    #[test]
    fn methods_fall_through_in_order() {
        let mut data = vec![0u8; 27];
        let mut acc = vec![0.0f32; 27];
        data[0] = 90;
        acc[0] = 1.0;
        // a stick needs filled voxels on both sides: fails; the nearest neighbour fills
        let methods =
            [HoleFill::Stick { length_limit: 5, sticks: 1 }, HoleFill::NearestNeighbor { size: 3, min_ratio: 0.0 }];
        let (out, left) = fill_holes(&data, &acc, [3, 3, 3], 1, &methods).unwrap();
        assert_eq!(out[1], 90); // (1,0,0) sees (0,0,0) at radius 1
        assert_eq!(out[26], 0); // (2,2,2) is two voxels away along every axis
                                // only the 7 holes in the 2x2x2 corner cube see the filled voxel within radius 1
        assert_eq!(left, 26 - 7);
    }

    #[test]
    fn dilation_is_a_cube() {
        let dims = [7, 6, 5];
        let mut mask = vec![0u8; 7 * 6 * 5];
        mask[(2 * 6 + 3) * 7 + 4] = 1; // (4, 3, 2)
        let d = dilate(&mask, dims, 2);
        for z in 0..5 {
            for y in 0..6 {
                for x in 0..7 {
                    let inside = (x as i32 - 4).abs() <= 2 && (y as i32 - 3).abs() <= 2 && (z as i32 - 2).abs() <= 2;
                    assert_eq!(d[(z * 6 + y) * 7 + x] == 1, inside, "({x}, {y}, {z})");
                }
            }
        }
    }

    #[test]
    fn dilation_equals_a_brute_force_cube() {
        let dims = [23usize, 9, 14];
        let mut seed = 99u64;
        let mask: Vec<u8> = (0..dims[0] * dims[1] * dims[2])
            .map(|_| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (seed >> 33).is_multiple_of(50) as u8
            })
            .collect();
        for r in [0usize, 1, 3, 8, 30] {
            let d = dilate(&mask, dims, r);
            for z in 0..dims[2] {
                for y in 0..dims[1] {
                    for x in 0..dims[0] {
                        let near = (0..dims[2]).any(|z2| {
                            (0..dims[1]).any(|y2| {
                                (0..dims[0]).any(|x2| {
                                    mask[(z2 * dims[1] + y2) * dims[0] + x2] == 1
                                        && x.abs_diff(x2) <= r
                                        && y.abs_diff(y2) <= r
                                        && z.abs_diff(z2) <= r
                                })
                            })
                        });
                        assert_eq!(d[(z * dims[1] + y) * dims[0] + x] == 1, near, "r={r} ({x}, {y}, {z})");
                    }
                }
            }
        }
    }

    #[test]
    fn gaussian_needs_enough_known_voxels() {
        let data = vec![100u8; 27];
        let mut acc = vec![1.0f32; 27];
        acc[13] = 0.0;
        let g = HoleFill::Gaussian { size: 3, stdev: 1.0, min_ratio: 0.5 };
        let (out, _) = fill_holes(&data, &acc, [3, 3, 3], 1, &[g]).unwrap();
        assert!(out[13] >= 99); // PLUS truncates the weighted mean
        let strict = HoleFill::Gaussian { size: 3, stdev: 1.0, min_ratio: 0.99 };
        let (out, left) = fill_holes(&data, &acc, [3, 3, 3], 1, &[strict]).unwrap();
        assert_eq!((out[13], left), (0, 1));
        assert!(HoleFill::Gaussian { size: 4, stdev: 1.0, min_ratio: 0.5 }.check().is_err());
    }
}
