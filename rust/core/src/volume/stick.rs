//! PLUS's STICK hole filling: a hole is interpolated along the best of 13 directions
//! ("sticks") that reach a filled voxel on both sides within the length limit.
//!
//! PLUS walks every direction from every hole. Here the steps to the nearest filled voxel
//! along the three axes come from six scans of the whole volume (each a branch-free pass over
//! rows that the compiler vectorises), and the ten diagonal directions are walked only when
//! they can still matter: a stick's score is 1 / ((steps forward + steps back + 1) |d|), so
//! with a single stick to use (PLUS's configurations) a diagonal whose best possible score is
//! below the best axis stick found cannot be chosen and is not walked. The result is the same,
//! bit for bit, as walking everything (tested against the walks).

use super::holes::Volume;
use super::pixel::Pixel;
use rayon::prelude::*;

#[rustfmt::skip]
const STICKS: [[i32; 3]; 13] = [
    [1, 0, 0], [0, 1, 0], [0, 0, 1],
    [1, 1, 0], [1, 0, 1], [0, 1, 1],
    [1, -1, 0], [1, 0, -1], [0, 1, -1],
    [1, 1, 1],
    [-1, 1, 1], [1, -1, 1], [-1, -1, 1],
];

/// The scans and score tables of one STICK element.
pub(super) struct StickTable {
    /// steps (1 ..= limit - 1) from each voxel to the first filled voxel along +axis and
    /// -axis for the three axes, 0 for none within the limit and the volume
    fwd: [Vec<u8>; 3],
    rvs: [Vec<u8>; 3],
    /// PLUS's blend weight of the far end, (rvs + 1) / (fwd + rvs + 1), at `fwd * l + rvs`
    w_fwd: Vec<f64>,
    /// the three axes' stick score, at `fwd * l + rvs`; 0 where a stick is longer than the
    /// limit or an end is missing (fwd or rvs = 0)
    score: Vec<f64>,
    /// the score of a stick of each total length (fwd + rvs + 1), for |d|^2 = 1, 2, 3
    by_total: [Vec<f64>; 3],
    l: usize,
    limit: i32,
    use_sticks: usize,
}

impl StickTable {
    pub fn new(filled: &[u8], dims: [usize; 3], limit: usize, use_sticks: usize) -> Self {
        let max_steps = limit.saturating_sub(1).min(u8::MAX as usize - 1) as u8;
        let scans: Vec<Vec<u8>> = (0..6)
            .into_par_iter()
            .map(|k| {
                let d = STICKS[k / 2];
                let sign = if k % 2 == 0 { 1 } else { -1 };
                steps_to_filled(filled, dims, [sign * d[0], sign * d[1], sign * d[2]], max_steps)
            })
            .collect();
        // the scans alternate +axis, -axis
        let mut scans = scans.into_iter();
        let mut take = || scans.next().unwrap_or_default();
        let (fx, rx, fy, ry, fz, rz) = (take(), take(), take(), take(), take(), take());
        let (fwd, rvs) = ([fx, fy, fz], [rx, ry, rz]);
        let l = max_steps as usize + 1;
        let mut w_fwd = vec![0.0; l * l];
        let mut score = vec![0.0; l * l];
        for f in 1..l {
            for r in 1..l {
                // the very expressions of `stick_estimate`, evaluated once per (fwd, rvs)
                w_fwd[f * l + r] = (r + 1) as f64 / (f + r + 1) as f64;
                if f + r < limit {
                    score[f * l + r] = stick_estimate::<u8>(&STICKS[0], f as i32, r as i32, 0, 0).0;
                }
            }
        }
        let longest = limit.min(2 * max_steps as usize + 1);
        let by_total = [[1, 0, 0], [1, 1, 0], [1, 1, 1]]
            .map(|d| (0..=longest).map(|t| if t >= 3 { stick_estimate::<u8>(&d, 1, t as i32 - 2, 0, 0).0 } else { 0.0 }).collect());
        StickTable { fwd, rvs, w_fwd, score, by_total, l, limit: limit.min(i32::MAX as usize) as i32, use_sticks }
    }

    /// PLUS's stick estimate of component `c` of hole `v` at position `p`.
    pub fn estimate<T: Pixel>(&self, vol: &Volume<'_, T>, v: usize, p: [i32; 3], c: usize) -> Option<T> {
        let (nx, ny) = (vol.dims[0] as isize, vol.dims[1] as isize);
        let mut values = [T::default(); 13];
        let mut weights = [0.0f64; 13];
        // the axes from the scans, without branches on the data: a missing end (0 steps)
        // reads the hole itself and scores 0, so `pick_sticks` never takes its value
        for (i, off) in [1, nx, nx * ny].into_iter().enumerate() {
            let (fwd, rvs) = (self.fwd[i][v] as usize, self.rvs[i][v] as usize);
            let fv = vol.data[(v as isize + fwd as isize * off) as usize * vol.comps + c];
            let rv = vol.data[(v as isize - rvs as isize * off) as usize * vol.comps + c];
            let k = fwd * self.l + rvs;
            let w_fwd = self.w_fwd[k];
            weights[i] = self.score[k];
            values[i] = T::from_f64_trunc((1.0 - w_fwd) * rv.to_f64() + w_fwd * fv.to_f64());
        }
        let mut best = weights[0].max(weights[1]).max(weights[2]);
        for i in 3..13 {
            // with one stick to use, only sticks scoring at least `best` can be chosen: walk
            // no further than the longest such stick (none at all if even the shortest cannot)
            let longest = if self.use_sticks == 1 && best > 0.0 {
                let scores = &self.by_total[if i < 9 { 1 } else { 2 }];
                (3..scores.len()).take_while(|&t| scores[t] >= best).last().unwrap_or(0) as i32
            } else {
                self.limit
            };
            if longest < 3 {
                continue;
            }
            if let Some((w, value)) = walk_stick(vol, &STICKS[i], longest, p, c) {
                (weights[i], values[i]) = (w, value);
                best = best.max(w);
            }
        }
        pick_sticks(&mut weights, &values, self.use_sticks)
    }
}

/// Steps from each voxel to the first filled voxel along `d` (within `max_steps`, inside the
/// volume), 0 for none: `s[v] = 1` if `v + d` is filled, else `s[v + d] + 1` when that is
/// nonzero and within the limit. Rows of x are visited so that the row of `v + d` comes
/// first; unless `d` runs along x, a row then depends only on another, finished row, and the
/// update is one branch-free pass over the row.
fn steps_to_filled(filled: &[u8], dims: [usize; 3], d: [i32; 3], max_steps: u8) -> Vec<u8> {
    let [nx, ny, nz] = dims;
    let mut s = vec![0u8; filled.len()];
    if max_steps == 0 {
        return s;
    }
    let step = |f: u8, p: u8| -> u8 {
        let next = if p != 0 && p < max_steps { p + 1 } else { 0 };
        if f != 0 {
            1
        } else {
            next
        }
    };
    let order = |n: usize, step: i32| -> Vec<usize> { if step > 0 { (0..n).rev().collect() } else { (0..n).collect() } };
    // x range whose neighbour x + dx is inside the row
    let dx = d[0] as isize;
    let (x0, x1) = (0isize.max(-dx) as usize, (nx as isize).min(nx as isize - dx).max(0) as usize);
    if x0 >= x1 {
        return s;
    }
    for z in order(nz, d[2]) {
        for y in order(ny, d[1]) {
            let (y2, z2) = (y as isize + d[1] as isize, z as isize + d[2] as isize);
            if y2 < 0 || z2 < 0 || y2 >= ny as isize || z2 >= nz as isize {
                continue;
            }
            let (r, r2) = ((z * ny + y) * nx, (z2 as usize * ny + y2 as usize) * nx);
            let f2 = &filled[r2..r2 + nx];
            if r == r2 {
                // along x (dx = +-1): the previous result is carried in a register
                let row = &mut s[r..r + nx];
                let mut prev = 0u8;
                if dx > 0 {
                    for x in (x0..x1).rev() {
                        prev = step(f2[x + 1], prev);
                        row[x] = prev;
                    }
                } else {
                    for x in x0..x1 {
                        prev = step(f2[x - 1], prev);
                        row[x] = prev;
                    }
                }
                continue;
            }
            let (dst, src) = if r2 < r {
                let (lo, hi) = s.split_at_mut(r);
                (&mut hi[..nx], &lo[r2..r2 + nx])
            } else {
                let (lo, hi) = s.split_at_mut(r2);
                (&mut lo[r..r + nx], &hi[..nx])
            };
            let (a, b) = ((x0 as isize + dx) as usize, (x1 as isize + dx) as usize);
            for ((o, &f), &p) in dst[x0..x1].iter_mut().zip(&f2[a..b]).zip(&src[a..b]) {
                *o = step(f, p);
            }
        }
    }
    s
}

/// The first filled voxel within `max_steps` along `sign * d` from `p`: (steps, value).
fn walk<T: Pixel>(vol: &Volume<'_, T>, p: [i32; 3], d: &[i32; 3], sign: i32, max_steps: i32, c: usize) -> Option<(i32, T)> {
    let (mut x, mut y, mut z) = (p[0], p[1], p[2]);
    for j in 1..=max_steps {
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
    }
    None
}

/// PLUS's stick along `d` through `p`: forward up to the limit, then back within what is left.
fn walk_stick<T: Pixel>(vol: &Volume<'_, T>, d: &[i32; 3], limit: i32, p: [i32; 3], c: usize) -> Option<(f64, T)> {
    let (fwd, fv) = walk(vol, p, d, 1, limit - 1, c)?;
    let (rvs, rv) = walk(vol, p, d, -1, limit - fwd - 1, c)?;
    Some(stick_estimate(d, fwd, rvs, fv, rv))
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

/// PLUS's stick estimate by walking all 13 directions (the reference form; what runs is
/// [`StickTable::estimate`], which gives the same result).
pub(super) fn stick<T: Pixel>(vol: &Volume<'_, T>, limit: i32, use_sticks: usize, p: [i32; 3], c: usize) -> Option<T> {
    let mut values = [T::default(); 13];
    let mut weights = [0.0f64; 13];
    for (i, d) in STICKS.iter().enumerate() {
        if let Some((w, value)) = walk_stick(vol, d, limit, p, c) {
            (weights[i], values[i]) = (w, value);
        }
    }
    pick_sticks(&mut weights, &values, use_sticks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimate_equals_walking_every_direction() {
        let dims = [13usize, 11, 9];
        let n = dims[0] * dims[1] * dims[2];
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        for density in [3u32, 10, 40, 70] {
            let data: Vec<u8> = (0..n).map(|_| (next() % 256) as u8).collect();
            let acc: Vec<f32> = (0..n).map(|_| if next() % 100 < density { 1.0 } else { 0.0 }).collect();
            let filled: Vec<u8> = acc.iter().map(|a| (*a != 0.0) as u8).collect();
            let vol = Volume { data: &data, acc: &acc, filled: &filled, dims: dims.map(|d| d as i32), comps: 1 };
            for (limit, sticks) in [(2, 1), (3, 1), (5, 1), (9, 1), (9, 2), (9, 13), (20, 1)] {
                let t = StickTable::new(&filled, dims, limit, sticks);
                let mut found = 0;
                for v in 0..n {
                    if filled[v] != 0 {
                        continue;
                    }
                    let p = [(v % dims[0]) as i32, ((v / dims[0]) % dims[1]) as i32, (v / (dims[0] * dims[1])) as i32];
                    let got = t.estimate(&vol, v, p, 0);
                    assert_eq!(got, stick(&vol, limit as i32, sticks, p, 0), "voxel {v}, limit {limit}, sticks {sticks}");
                    found += got.is_some() as usize;
                }
                assert!(limit == 2 || found > 0, "the case must exercise some sticks");
            }
        }
    }

    #[test]
    fn axis_scans_equal_the_walks() {
        let dims = [17usize, 6, 5];
        let n = dims[0] * dims[1] * dims[2];
        let filled: Vec<u8> = (0..n).map(|i| ((i * 7919) % 11 == 0) as u8).collect();
        let data = vec![1u8; n];
        let acc: Vec<f32> = filled.iter().map(|&f| f as f32).collect();
        let vol = Volume { data: &data, acc: &acc, filled: &filled, dims: dims.map(|d| d as i32), comps: 1 };
        for d in STICKS {
            for sign in [1, -1] {
                let s = steps_to_filled(&filled, dims, [sign * d[0], sign * d[1], sign * d[2]], 8);
                for v in 0..n {
                    let p = [(v % dims[0]) as i32, ((v / dims[0]) % dims[1]) as i32, (v / (dims[0] * dims[1])) as i32];
                    assert_eq!(s[v] as i32, walk(&vol, p, &d, sign, 8, 0).map_or(0, |w| w.0), "{d:?} {sign} {v}");
                }
            }
        }
    }
}
