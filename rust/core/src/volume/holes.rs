//! Hole filling after compounding, as PLUS's vtkFillHolesInVolume: every voxel that no pixel
//! reached (accumulation 0) is estimated from the reached voxels around it by the first of a
//! list of methods that succeeds. Every estimate reads only the unfilled volume, so the result
//! does not depend on the visiting order, and planes are filled in parallel.

use super::pixel::Pixel;
use crate::error::{CoreError, Result};
use rayon::prelude::*;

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
                if length_limit < 2 || sticks < 1 {
                    return Err(CoreError::new(format!(
                        "STICK needs a length limit >= 2 and at least one stick, got {length_limit} and {sticks}"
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

const STICKS: [[i32; 3]; 13] = [
    [1, 0, 0], [0, 1, 0], [0, 0, 1],
    [1, 1, 0], [1, 0, 1], [0, 1, 1],
    [1, -1, 0], [1, 0, -1], [0, 1, -1],
    [1, 1, 1],
    [-1, 1, 1], [1, -1, 1], [-1, -1, 1],
];

/// For one stick length limit L and each of the 13 directions d, the number of steps (1..L-1)
/// from every voxel to the first reached voxel along +d (`fwd`) and along -d (`rvs`), 0 when
/// there is none before the limit or the volume's edge: exactly what PLUS's stick walks find,
/// computed by one scan per direction and orientation instead of a walk per hole.
struct StickTable {
    fwd: Vec<Vec<u8>>,
    rvs: Vec<Vec<u8>>,
}

impl StickTable {
    fn new(filled: &[u8], dims: [usize; 3], limit: usize) -> Self {
        let max_steps = limit.saturating_sub(1).min(u8::MAX as usize - 1) as u8;
        let scans: Vec<Vec<u8>> = (0..26)
            .into_par_iter()
            .map(|k| {
                let d = STICKS[k / 2];
                let sign = if k % 2 == 0 { 1 } else { -1 };
                steps_to_filled(filled, dims, [sign * d[0], sign * d[1], sign * d[2]], max_steps)
            })
            .collect();
        let mut fwd = Vec::with_capacity(13);
        let mut rvs = Vec::with_capacity(13);
        for (k, scan) in scans.into_iter().enumerate() {
            if k % 2 == 0 { fwd.push(scan) } else { rvs.push(scan) }
        }
        StickTable { fwd, rvs }
    }
}

/// Steps from each voxel to the first filled voxel along `d` (within `max_steps`, inside the
/// volume), 0 for none: `s[v] = 1` if `v + d` is filled, else `s[v + d] + 1` when that is
/// nonzero and within the limit. Voxels are visited so that `v + d` comes before `v`.
fn steps_to_filled(filled: &[u8], dims: [usize; 3], d: [i32; 3], max_steps: u8) -> Vec<u8> {
    let [nx, ny, nz] = dims.map(|v| v as i32);
    let mut s = vec![0u8; filled.len()];
    let order = |n: i32, step: i32| -> Vec<i32> { if step > 0 { (0..n).rev().collect() } else { (0..n).collect() } };
    let (zs, ys, xs) = (order(nz, d[2]), order(ny, d[1]), order(nx, d[0]));
    for &z in &zs {
        for &y in &ys {
            for &x in &xs {
                let (x2, y2, z2) = (x + d[0], y + d[1], z + d[2]);
                if x2 < 0 || y2 < 0 || z2 < 0 || x2 >= nx || y2 >= ny || z2 >= nz {
                    continue;
                }
                let v2 = ((z2 * ny + y2) * nx + x2) as usize;
                let v = ((z * ny + y) * nx + x) as usize;
                s[v] = if filled[v2] != 0 {
                    if max_steps >= 1 { 1 } else { 0 }
                } else if s[v2] != 0 && s[v2] < max_steps {
                    s[v2] + 1
                } else {
                    0
                };
            }
        }
    }
    s
}

struct Volume<'a, T> {
    data: &'a [T],
    acc: &'a [f32],
    /// 1 where a pixel reached the voxel (acc != 0)
    filled: &'a [u8],
    dims: [i32; 3],
    comps: usize,
}

/// 1 where some voxel of `mask` lies within `r` voxels along every axis (a cube dilation, by
/// running counts along x, y and z). A hole outside it cannot be filled by a method that looks
/// no further than `r`, so it is skipped at once.
fn dilate(mask: &[u8], dims: [usize; 3], r: usize) -> Vec<u8> {
    let [nx, ny, nz] = dims;
    let mut cur = mask.to_vec();
    let strides = [1, nx, nx * ny];
    for (axis, &n) in [nx, ny, nz].iter().enumerate() {
        let stride = strides[axis];
        let mut next = vec![0u8; cur.len()];
        let lines: Vec<usize> = (0..cur.len()).filter(|&i| (i / stride) % n == 0).collect();
        for start in lines {
            let mut count = 0usize;
            // window [k - r, k + r]: add k + r as k advances, drop k - r - 1
            for k in 0..n.min(r) {
                count += cur[start + k * stride] as usize;
            }
            for k in 0..n {
                if k + r < n {
                    count += cur[start + (k + r) * stride] as usize;
                }
                if k > r {
                    count -= cur[start + (k - r - 1) * stride] as usize;
                }
                next[start + k * stride] = (count > 0) as u8;
            }
        }
        cur = next;
    }
    cur
}

impl<T: Pixel> Volume<'_, T> {
    #[inline]
    fn inside(&self, x: i32, y: i32, z: i32) -> bool {
        x >= 0 && y >= 0 && z >= 0 && x < self.dims[0] && y < self.dims[1] && z < self.dims[2]
    }
    #[inline]
    fn index(&self, x: i32, y: i32, z: i32) -> usize {
        ((z * self.dims[1] + y) * self.dims[0] + x) as usize
    }
}

/// Fills the holes of `data` (voxels with `acc == 0`) with the first method of `methods` that
/// succeeds for each; holes no method fills stay 0. Returns the filled volume and the number
/// of holes left.
pub fn fill_holes<T: Pixel>(data: &[T], acc: &[f32], dims: [usize; 3], comps: usize, methods: &[HoleFill]) -> Result<(Vec<T>, usize)> {
    for m in methods {
        m.check()?;
    }
    let n = dims[0] * dims[1] * dims[2];
    if data.len() != n * comps || acc.len() != n {
        return Err(CoreError::new("data and accumulation must match the volume dimensions"));
    }
    let filled: Vec<u8> = acc.iter().map(|a| (*a != 0.0) as u8).collect();
    let vol = Volume { data, acc, filled: &filled, dims: dims.map(|d| d as i32), comps };
    let kernels: Vec<Vec<f32>> = methods.iter().map(|m| m.kernel()).collect();
    let sticks: Vec<Option<StickTable>> = methods
        .iter()
        .map(|m| match *m {
            HoleFill::Stick { length_limit, .. } => Some(StickTable::new(&filled, dims, length_limit)),
            _ => None,
        })
        .collect();
    let reach: Vec<Vec<u8>> = methods
        .iter()
        .map(|m| {
            let r = match *m {
                HoleFill::Stick { length_limit, .. } => length_limit.saturating_sub(1),
                HoleFill::Gaussian { size, .. }
                | HoleFill::GaussianAccumulation { size, .. }
                | HoleFill::DistanceWeightInverse { size, .. }
                | HoleFill::NearestNeighbor { size, .. } => (size - 1) / 2,
            };
            dilate(&filled, dims, r)
        })
        .collect();
    let plane = dims[0] * dims[1];
    let mut out = vec![T::default(); n * comps];
    let left: usize = out
        .par_chunks_mut(plane * comps)
        .enumerate()
        .map(|(z, slice)| {
            let mut left = 0;
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let v = (z * dims[1] + y) * dims[0] + x;
                    let o = &mut slice[(y * dims[0] + x) * comps..(y * dims[0] + x + 1) * comps];
                    if acc[v] != 0.0 {
                        o.copy_from_slice(&data[v * comps..(v + 1) * comps]);
                        continue;
                    }
                    let pos = [x as i32, y as i32, z as i32];
                    let mut all = true;
                    for (c, oc) in o.iter_mut().enumerate() {
                        let got = methods.iter().zip(&kernels).zip(&reach).zip(&sticks).find_map(|(((m, k), near), table)| {
                            if near[v] == 0 {
                                None
                            } else if let (HoleFill::Stick { length_limit, sticks }, Some(t)) = (m, table) {
                                stick_from_table(&vol, t, *length_limit as i32, *sticks, v, c)
                            } else {
                                estimate(&vol, m, k, pos, c)
                            }
                        });
                        match got {
                            Some(val) => *oc = val,
                            None => all = false,
                        }
                    }
                    if !all {
                        left += 1;
                    }
                }
            }
            left
        })
        .sum();
    Ok((out, left))
}

fn estimate<T: Pixel>(vol: &Volume<'_, T>, method: &HoleFill, kernel: &[f32], p: [i32; 3], c: usize) -> Option<T> {
    match *method {
        HoleFill::Gaussian { size, min_ratio, .. } | HoleFill::DistanceWeightInverse { size, min_ratio } => {
            weighted(vol, kernel, size, min_ratio, p, c, false)
        }
        HoleFill::GaussianAccumulation { size, min_ratio, .. } => weighted(vol, kernel, size, min_ratio, p, c, true),
        HoleFill::NearestNeighbor { size, min_ratio } => nearest(vol, size, min_ratio, p, c),
        HoleFill::Stick { length_limit, sticks } => stick(vol, length_limit as i32, sticks, p, c),
    }
}

fn weighted<T: Pixel>(vol: &Volume<'_, T>, kernel: &[f32], size: usize, min_ratio: f32, p: [i32; 3], c: usize, by_acc: bool) -> Option<T> {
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
                let a = vol.acc[v];
                if a == 0.0 {
                    continue;
                }
                let k = (size as i32 * size as i32 * (z - p[2] + r) + size as i32 * (y - p[1] + r) + (x - p[0] + r)) as usize;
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

fn nearest<T: Pixel>(vol: &Volume<'_, T>, size: usize, min_ratio: f32, p: [i32; 3], c: usize) -> Option<T> {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for r in 1..=(size as i32 - 1) / 2 {
        for x in p[0] - r..=p[0] + r {
            for y in p[1] - r..=p[1] + r {
                for z in p[2] - r..=p[2] + r {
                    if vol.inside(x, y, z) {
                        let v = vol.index(x, y, z);
                        if vol.acc[v] != 0.0 {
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

/// PLUS's stick estimate (see `stick`) from the precomputed step tables.
fn stick_from_table<T: Pixel>(vol: &Volume<'_, T>, t: &StickTable, limit: i32, use_sticks: usize, v: usize, c: usize) -> Option<T> {
    let (nx, ny) = (vol.dims[0] as isize, vol.dims[1] as isize);
    let mut values = [T::default(); 13];
    let mut weights = [0.0f64; 13];
    for (i, d) in STICKS.iter().enumerate() {
        let (fwd, rvs) = (t.fwd[i][v] as i32, t.rvs[i][v] as i32);
        if fwd == 0 || rvs == 0 || rvs > limit - fwd - 1 {
            continue;
        }
        let off = d[0] as isize + d[1] as isize * nx + d[2] as isize * nx * ny;
        let fv = vol.data[(v as isize + fwd as isize * off) as usize * vol.comps + c];
        let rv = vol.data[(v as isize - rvs as isize * off) as usize * vol.comps + c];
        (weights[i], values[i]) = stick_estimate(d, fwd, rvs, fv, rv);
    }
    pick_sticks(&mut weights, &values, use_sticks)
}

/// PLUS's score and value of one stick through a hole, found `fwd` steps ahead (value `fv`) and
/// `rvs` steps back (`rv`): weight 1 / ((fwd + rvs + 1) |d|), value the two ends blended by
/// (rvs + 1) / (fwd + rvs + 1), truncated to the pixel type.
#[inline]
fn stick_estimate<T: Pixel>(d: &[i32; 3], fwd: i32, rvs: i32, fv: T, rv: T) -> (f64, T) {
    let total = (fwd + rvs + 1) as f64;
    let w_fwd = (rvs + 1) as f64 / total;
    let w_rvs = 1.0 - w_fwd;
    let len = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f64).sqrt();
    (1.0 / (total * len), T::from_f64_trunc(w_rvs * rv.to_f64() + w_fwd * fv.to_f64()))
}

/// PLUS's selection: repeatedly take every stick of the highest remaining weight until
/// `use_sticks` are taken, and average their values by weight.
fn pick_sticks<T: Pixel>(weights: &mut [f64; 13], values: &[T; 13], use_sticks: usize) -> Option<T> {
    let (mut used, mut sum, mut wsum) = (0usize, 0.0f64, 0.0f64);
    while used < use_sticks {
        let best = weights.iter().cloned().fold(0.0f64, f64::max);
        if best == 0.0 {
            break;
        }
        for i in 0..13 {
            if weights[i] == best {
                sum += values[i].to_f64() * weights[i];
                wsum += weights[i];
                used += 1;
                weights[i] = 0.0;
            }
        }
    }
    (wsum != 0.0).then(|| T::from_f64_trunc(sum / wsum))
}

/// PLUS's stick walk for one hole (the reference form; `stick_from_table` is what runs).
#[cfg_attr(not(test), allow(dead_code))]
fn stick<T: Pixel>(vol: &Volume<'_, T>, limit: i32, use_sticks: usize, p: [i32; 3], c: usize) -> Option<T> {
    let mut values = [T::default(); 13];
    let mut weights = [0.0f64; 13];
    for (i, d) in STICKS.iter().enumerate() {
        let walk = |sign: i32, max_steps: i32| -> Option<(i32, T)> {
            let (mut x, mut y, mut z) = (p[0], p[1], p[2]);
            let mut j = 1;
            while j <= max_steps {
                x += sign * d[0];
                y += sign * d[1];
                z += sign * d[2];
                if !vol.inside(x, y, z) {
                    return None;
                }
                let v = vol.index(x, y, z);
                if vol.filled[v] != 0 {
                    return Some((j, vol.data[v * vol.comps + c]));
                }
                j += 1;
            }
            None
        };
        let Some((fwd, fv)) = walk(1, limit - 1) else { continue };
        let Some((rvs, rv)) = walk(-1, limit - fwd - 1) else { continue };
        (weights[i], values[i]) = stick_estimate(d, fwd, rvs, fv, rv);
    }
    pick_sticks(&mut weights, &values, use_sticks)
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
        let (out, left) = fill_holes(&data, &acc, [5, 1, 1], 1, &[HoleFill::Stick { length_limit: 9, sticks: 1 }]).unwrap();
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
        let methods = [HoleFill::Stick { length_limit: 5, sticks: 1 }, HoleFill::NearestNeighbor { size: 3, min_ratio: 0.0 }];
        let (out, left) = fill_holes(&data, &acc, [3, 3, 3], 1, &methods).unwrap();
        assert_eq!(out[1], 90); // (1,0,0) sees (0,0,0) at radius 1
        assert_eq!(out[26], 0); // (2,2,2) is two voxels away along every axis
        // only the 7 holes in the 2x2x2 corner cube see the filled voxel within radius 1
        assert_eq!(left, 26 - 7);
    }

    #[test]
    fn stick_tables_equal_the_walks() {
        let dims = [13usize, 11, 9];
        let n = dims[0] * dims[1] * dims[2];
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        for density in [3u32, 10, 40] {
            let data: Vec<u8> = (0..n).map(|_| (next() % 256) as u8).collect();
            let acc: Vec<f32> = (0..n).map(|_| if next() % 100 < density { 1.0 } else { 0.0 }).collect();
            let filled: Vec<u8> = acc.iter().map(|a| (*a != 0.0) as u8).collect();
            let vol = Volume { data: &data, acc: &acc, filled: &filled, dims: dims.map(|d| d as i32), comps: 1 };
            for (limit, sticks) in [(2, 1), (5, 1), (9, 2), (9, 13)] {
                let t = StickTable::new(&filled, dims, limit);
                for v in 0..n {
                    if filled[v] != 0 {
                        continue;
                    }
                    let p = [(v % dims[0]) as i32, ((v / dims[0]) % dims[1]) as i32, (v / (dims[0] * dims[1])) as i32];
                    assert_eq!(stick_from_table(&vol, &t, limit as i32, sticks, v, 0), stick(&vol, limit as i32, sticks, p, 0), "{v} {limit}");
                }
            }
        }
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
