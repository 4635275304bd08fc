//! PLUS's STICK hole filling: a hole is interpolated along the best of 13 directions
//! ("sticks") that reach a filled voxel on both sides within the length limit.
//!
//! PLUS walks every direction from every hole. Here the volume is filled in chunks of z
//! planes, one chunk per task: the steps to the nearest filled voxel along the 26 directions
//! come from scans of the chunk and of the planes its sticks can reach (each scan a
//! branch-free pass over rows that the compiler vectorises), every direction's stick is then
//! ranked for a whole row at once, and only the best sticks of each hole are evaluated. The result is the
//! same, bit for bit, as walking (tested against the walks).

use super::pixel::Pixel;
use super::volume_view::Volume;

#[rustfmt::skip]
const STICKS: [[i32; 3]; 13] = [
    [1, 0, 0], [0, 1, 0], [0, 0, 1],
    [1, 1, 0], [1, 0, 1], [0, 1, 1],
    [1, -1, 0], [1, 0, -1], [0, 1, -1],
    [1, 1, 1],
    [-1, 1, 1], [1, -1, 1], [-1, -1, 1],
];

/// |d| of each direction class (axis, face diagonal, body diagonal) and each direction's class.
const CLASS_LEN: [f32; 3] = [1.0, std::f32::consts::SQRT_2, 1.732_050_8];
const CLASS: [usize; 13] = [0, 0, 0, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2];

/// What one STICK element needs whatever the volume: its parameters and score tables.
pub(super) struct StickSetup {
    limit: usize,
    use_sticks: usize,
    max_steps: u8,
    /// PLUS's blend weight of the far end, (rvs + 1) / (fwd + rvs + 1), at `fwd * l + rvs`
    w_fwd: Vec<f64>,
    l: usize,
    /// PLUS's score 1 / (total |d|) of a stick of each total length (fwd + rvs + 1), per class
    by_total: [Vec<f64>; 3],
}

impl StickSetup {
    pub fn new(limit: usize, use_sticks: usize) -> Self {
        let max_steps = limit.saturating_sub(1).min(u8::MAX as usize - 1) as u8;
        let l = max_steps as usize + 1;
        let mut w_fwd = vec![0.0; l * l];
        for f in 1..l {
            for r in 1..l {
                // the very expression of `stick_estimate`, evaluated once per (fwd, rvs)
                w_fwd[f * l + r] = (r + 1) as f64 / (f + r + 1) as f64;
            }
        }
        let longest = 2 * max_steps as usize + 1;
        let by_total = [[1, 0, 0], [1, 1, 0], [1, 1, 1]].map(|d| {
            (0..=longest)
                .map(|t| if t >= 3 { stick_estimate::<u8>(&d, 1, t as i32 - 2, 0, 0).0 } else { 0.0 })
                .collect()
        });
        StickSetup { limit, use_sticks, max_steps, w_fwd, l, by_total }
    }
}

/// The step tables of a z-range of the volume (and of the planes its sticks can reach on
/// either side), and for the row being filled every direction's stick, the directions of the
/// best sticks of each voxel and the holes that have one. Scratch of one thread, reused from
/// chunk to chunk.
///
/// A stick is ranked by its key `total * |d|` in f32: the score PLUS compares is
/// 1 / (total |d|) in f64, and for totals up to 509 the products of distinct (total, class)
/// pairs are more than 5e-4 apart (|2 m^2 - n^2| >= 1 and the like), far more than f32's
/// resolution, so keys order and tie exactly as the scores do (tested). Within a class the
/// key orders as the total, so only the shortest stick of each of the 3 classes needs a key.
pub(super) struct StickChunk {
    /// steps along +d (2 i) and -d (2 i + 1) of direction i, each for planes `base[k]..`
    tables: Vec<Vec<u8>>,
    base: [usize; 26],
    /// fwd + rvs of direction i's stick (its total less one), NONE for no stick
    sums: Vec<u8>,
    /// the shortest sum of each class, later the sum a direction of the class must have to be
    /// among the best sticks (0, which no stick has, when the class is not the best)
    class_best: Vec<u8>,
    ties: Vec<u16>,
    /// the holes of the prepared rows that have a stick, and how many there are
    holes: Vec<u32>,
    n_holes: usize,
    /// offset of the prepared rows in each table, and their length
    row: [usize; 26],
    span: usize,
}

/// No stick along a direction (a valid sum is at most `limit - 1`, 254).
const NONE: u8 = u8::MAX;

impl StickChunk {
    pub fn new() -> Self {
        StickChunk {
            tables: vec![Vec::new(); 26],
            base: [0; 26],
            sums: Vec::new(),
            class_best: Vec::new(),
            ties: Vec::new(),
            holes: Vec::new(),
            n_holes: 0,
            row: [0; 26],
            span: 0,
        }
    }

    /// Scans planes `z0..z1` along the 26 directions, each also over the planes its steps can
    /// reach beyond the chunk (up to `limit - 1` planes above for directions towards +z,
    /// below for -z), so that the steps of planes `z0..z1` are those of the whole volume.
    pub fn prepare(&mut self, setup: &StickSetup, filled: &[u8], dims: [usize; 3], z0: usize, z1: usize) {
        let plane = dims[0] * dims[1];
        let halo = setup.max_steps as usize;
        for (k, table) in self.tables.iter_mut().enumerate() {
            let d = STICKS[k / 2];
            let sign = if k % 2 == 0 { 1 } else { -1 };
            let d = [sign * d[0], sign * d[1], sign * d[2]];
            let (ze0, ze1) = match d[2] {
                0 => (z0, z1),
                dz if dz > 0 => (z0, (z1 + halo).min(dims[2])),
                _ => (z0.saturating_sub(halo), z1),
            };
            steps_to_filled(
                &filled[ze0 * plane..ze1 * plane],
                [dims[0], dims[1], ze1 - ze0],
                d,
                setup.max_steps,
                table,
            );
            self.base[k] = ze0;
        }
        self.sums.clear();
        self.class_best.clear();
        self.ties.clear();
        self.holes.clear();
    }

    /// Sticks, best sticks and holes with a stick of rows `ys` of plane z (`filled` is those
    /// rows), in passes over the rows; returns the holes without a stick. A voxel of the rows
    /// is then named by its index among them.
    pub fn prepare_rows(
        &mut self,
        setup: &StickSetup,
        dims: [usize; 3],
        z: usize,
        ys: std::ops::Range<usize>,
        filled: &[u8],
    ) -> usize {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx2() {
            // SAFETY: the CPU supports AVX2 (checked just above)
            return unsafe { self.prepare_rows_avx2(setup, dims, z, ys, filled) };
        }
        self.prepare_rows_body(setup, dims, z, ys, filled)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn prepare_rows_avx2(
        &mut self,
        setup: &StickSetup,
        dims: [usize; 3],
        z: usize,
        ys: std::ops::Range<usize>,
        filled: &[u8],
    ) -> usize {
        self.prepare_rows_body(setup, dims, z, ys, filled)
    }

    #[inline(always)]
    fn prepare_rows_body(
        &mut self,
        setup: &StickSetup,
        dims: [usize; 3],
        z: usize,
        ys: std::ops::Range<usize>,
        filled: &[u8],
    ) -> usize {
        // `nx` is the span of rows from here on
        let nx = dims[0] * ys.len();
        for k in 0..26 {
            self.row[k] = ((z - self.base[k]) * dims[1] + ys.start) * dims[0];
        }
        if self.sums.len() < 13 * nx {
            self.sums.resize(13 * nx, 0);
            self.class_best.resize(3 * nx, 0);
            self.ties.resize(nx, 0);
            self.holes.resize(nx, 0);
        }
        self.span = nx;
        // sums in u8: f, r <= limit - 1 <= 254, and a saturated sum (255) exceeds every limit
        let max_sum = (setup.limit - 1) as u8;
        self.class_best[..3 * nx].fill(NONE);
        for i in 0..13 {
            let (rf, rr) = (self.row[2 * i], self.row[2 * i + 1]);
            let (f, r) = (&self.tables[2 * i][rf..rf + nx], &self.tables[2 * i + 1][rr..rr + nx]);
            let sums = &mut self.sums[i * nx..(i + 1) * nx];
            let best = &mut self.class_best[CLASS[i] * nx..(CLASS[i] + 1) * nx];
            for (((s, b), &f), &r) in sums.iter_mut().zip(best.iter_mut()).zip(f).zip(r) {
                let sum = f.saturating_add(r);
                *s = if f != 0 && r != 0 && sum <= max_sum { sum } else { NONE };
                *b = (*b).min(*s);
            }
        }
        // the best class of each voxel (classes never tie: the keys of distinct classes differ)
        {
            let (b0, rest) = self.class_best[..3 * nx].split_at_mut(nx);
            let (b1, b2) = rest.split_at_mut(nx);
            let key = |m: u8, len: f32| if m == NONE { f32::INFINITY } else { (m as f32 + 1.0) * len };
            for ((m0, m1), m2) in b0.iter_mut().zip(b1.iter_mut()).zip(b2.iter_mut()) {
                let (k0, k1, k2) = (key(*m0, CLASS_LEN[0]), key(*m1, CLASS_LEN[1]), key(*m2, CLASS_LEN[2]));
                let best = k0.min(k1).min(k2);
                *m0 = if k0 == best { *m0 } else { 0 };
                *m1 = if k1 == best { *m1 } else { 0 };
                *m2 = if k2 == best { *m2 } else { 0 };
            }
        }
        // a voxel with no stick keeps NONE in every class, which no sum matches either
        let ties = &mut self.ties[..nx];
        ties.fill(0);
        for i in 0..13 {
            let sums = &self.sums[i * nx..(i + 1) * nx];
            let best = &self.class_best[CLASS[i] * nx..(CLASS[i] + 1) * nx];
            for ((t, &s), &b) in ties.iter_mut().zip(sums).zip(best) {
                *t |= ((s == b && s != NONE) as u16) << i;
            }
        }
        let mut n = 0;
        let mut without = 0;
        for (x, (&t, &f)) in self.ties[..nx].iter().zip(&filled[..nx]).enumerate() {
            self.holes[n] = x as u32;
            let hole = f == 0;
            n += (hole && t != 0) as usize;
            without += (hole && t == 0) as usize;
        }
        self.n_holes = n;
        without
    }

    /// The holes of the prepared rows that have a stick.
    pub fn holes(&self) -> &[u32] {
        &self.holes[..self.n_holes]
    }

    /// PLUS's stick estimate of component `c` of hole `v` (voxel `x` of the prepared rows).
    pub fn estimate<T: Pixel, A>(
        &self,
        setup: &StickSetup,
        vol: &Volume<'_, T, A>,
        v: usize,
        x: usize,
        c: usize,
    ) -> Option<T> {
        let ties = self.ties[x];
        if ties == 0 {
            return None;
        }
        let (nx, ny) = (vol.dims[0] as isize, vol.dims[1] as isize);
        let stick = |i: usize| -> (f64, T) {
            let d = STICKS[i];
            let off = d[0] as isize + d[1] as isize * nx + d[2] as isize * nx * ny;
            let (fwd, rvs) = (
                self.tables[2 * i][self.row[2 * i] + x] as usize,
                self.tables[2 * i + 1][self.row[2 * i + 1] + x] as usize,
            );
            let fv = vol.data[(v as isize + fwd as isize * off) as usize * vol.comps + c];
            let rv = vol.data[(v as isize - rvs as isize * off) as usize * vol.comps + c];
            let w_fwd = setup.w_fwd[fwd * setup.l + rvs];
            let value = T::from_f64_trunc((1.0 - w_fwd) * rv.to_f64() + w_fwd * fv.to_f64());
            (setup.by_total[CLASS[i]][fwd + rvs + 1], value)
        };
        if setup.use_sticks == 1 {
            // PLUS's first (and here only) round: every stick of the best score, in order
            let (mut sum, mut wsum) = (0.0f64, 0.0f64);
            let mut bits = ties;
            while bits != 0 {
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let (w, value) = stick(i);
                sum += value.to_f64() * w;
                wsum += w;
            }
            return Some(T::from_f64_trunc(sum / wsum));
        }
        let mut values = [T::default(); 13];
        let mut weights = [0.0f64; 13];
        for i in 0..13 {
            if self.sums[i * self.span + x] != NONE {
                (weights[i], values[i]) = stick(i);
            }
        }
        pick_sticks(&mut weights, &values, setup.use_sticks)
    }
}

/// Steps from each voxel to the first filled voxel along `d` (within `max_steps`, inside the
/// volume), 0 for none: `s[v] = 1` if `v + d` is filled, else `s[v + d] + 1` when that is
/// nonzero and within the limit. Rows of x are visited so that the row of `v + d` comes
/// first; unless `d` runs along x, a row then depends only on another, finished row, and the
/// update is one branch-free pass over the row that the compiler vectorises.
fn steps_to_filled(filled: &[u8], dims: [usize; 3], d: [i32; 3], max_steps: u8, s: &mut Vec<u8>) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU supports AVX2 (checked just above)
        return unsafe { steps_to_filled_avx2(filled, dims, d, max_steps, s) };
    }
    steps_to_filled_body(filled, dims, d, max_steps, s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn steps_to_filled_avx2(filled: &[u8], dims: [usize; 3], d: [i32; 3], max_steps: u8, s: &mut Vec<u8>) {
    steps_to_filled_body(filled, dims, d, max_steps, s)
}

#[inline(always)]
fn steps_to_filled_body(filled: &[u8], dims: [usize; 3], d: [i32; 3], max_steps: u8, s: &mut Vec<u8>) {
    let [nx, ny, nz] = dims;
    // every row below is written whole, so a reused buffer needs no clearing
    s.resize(filled.len(), 0);
    if max_steps == 0 {
        s.fill(0);
        return;
    }
    let step = |f: u8, p: u8| -> u8 {
        let next = if p != 0 && p < max_steps { p + 1 } else { 0 };
        if f != 0 {
            1
        } else {
            next
        }
    };
    let order = |n: usize, step: i32| -> Vec<usize> {
        if step > 0 {
            (0..n).rev().collect()
        } else {
            (0..n).collect()
        }
    };
    // x range whose neighbour x + dx is inside the row
    let dx = d[0] as isize;
    let (x0, x1) = (0isize.max(-dx) as usize, (nx as isize).min(nx as isize - dx).max(0) as usize);
    if x0 >= x1 {
        s.fill(0);
        return;
    }
    let plane = nx * ny;
    for z in order(nz, d[2]) {
        if d[2] != 0 {
            // plane z reads only plane z + dz, at a constant offset: one pass over the plane,
            // then the voxels whose neighbour leaves the rows (x + dx or y + dy outside) are 0
            let z2 = z as isize + d[2] as isize;
            if z2 < 0 || z2 >= nz as isize {
                s[z * plane..(z + 1) * plane].fill(0);
                continue;
            }
            let z2 = z2 as usize;
            let (dst, src) = if z2 > z {
                let (lo, hi) = s.split_at_mut(z2 * plane);
                (&mut lo[z * plane..(z + 1) * plane], &hi[..plane])
            } else {
                let (lo, hi) = s.split_at_mut(z * plane);
                (&mut hi[..plane], &lo[z2 * plane..(z2 + 1) * plane])
            };
            let f2 = &filled[z2 * plane..(z2 + 1) * plane];
            let off = d[1] as isize * nx as isize + dx;
            // voxels whose neighbour row y + dy is inside, and whose neighbour index is in the plane
            let (ya, yb) = ((-d[1]).max(0) as usize, ny - d[1].max(0) as usize);
            let i0 = ((ya * nx) as isize).max(-off) as usize;
            let i1 = ((yb * nx) as isize).min(plane as isize - off).max(i0 as isize) as usize;
            let (a, b) = ((i0 as isize + off) as usize, (i1 as isize + off) as usize);
            for ((o, &f), &p) in dst[i0..i1].iter_mut().zip(&f2[a..b]).zip(&src[a..b]) {
                *o = step(f, p);
            }
            dst[..i0].fill(0);
            dst[i1..].fill(0);
            if dx != 0 {
                let edge = if dx > 0 { nx - 1 } else { 0 };
                for row in dst.chunks_exact_mut(nx) {
                    row[edge] = 0;
                }
            }
            continue;
        }
        for y in order(ny, d[1]) {
            let (y2, z2) = (y as isize + d[1] as isize, z as isize + d[2] as isize);
            let r = (z * ny + y) * nx;
            if y2 < 0 || z2 < 0 || y2 >= ny as isize || z2 >= nz as isize {
                s[r..r + nx].fill(0);
                continue;
            }
            let r2 = (z2 as usize * ny + y2 as usize) * nx;
            let f2 = &filled[r2..r2 + nx];
            if r == r2 {
                // along x (dx = +-1): the step is the smallest k with f[x + k dx] set; for
                // short limits one vectorised pass per k, else a serial scan that carries the
                // previous result in a register
                let row = &mut s[r..r + nx];
                row.fill(0);
                if max_steps <= 16 {
                    for k in 1..=(max_steps as usize).min(nx - 1) {
                        let (dst, src) =
                            if dx > 0 { (&mut row[..nx - k], &f2[k..]) } else { (&mut row[k..], &f2[..nx - k]) };
                        for (o, &f) in dst.iter_mut().zip(src) {
                            *o = if *o == 0 && f != 0 { k as u8 } else { *o };
                        }
                    }
                    continue;
                }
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
            dst[..x0].fill(0);
            dst[x1..].fill(0);
        }
    }
}

/// The first filled voxel within `max_steps` along `sign * d` from `p`: (steps, value).
fn walk<T: Pixel, A>(
    vol: &Volume<'_, T, A>,
    p: [i32; 3],
    d: &[i32; 3],
    sign: i32,
    max_steps: i32,
    c: usize,
) -> Option<(i32, T)> {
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
fn walk_stick<T: Pixel, A>(
    vol: &Volume<'_, T, A>,
    d: &[i32; 3],
    limit: i32,
    p: [i32; 3],
    c: usize,
) -> Option<(f64, T)> {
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
/// [`StickChunk::estimate`], which gives the same result).
pub(super) fn stick<T: Pixel, A>(
    vol: &Volume<'_, T, A>,
    limit: i32,
    use_sticks: usize,
    p: [i32; 3],
    c: usize,
) -> Option<T> {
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
                let setup = StickSetup::new(limit, sticks);
                let mut found = 0;
                // chunks of several depths, so that the halos are exercised
                for chunk in [1usize, 2, 4, 9] {
                    let mut ch = StickChunk::new();
                    for z0 in (0..dims[2]).step_by(chunk) {
                        let z1 = (z0 + chunk).min(dims[2]);
                        ch.prepare(&setup, &filled, dims, z0, z1);
                        for z in z0..z1 {
                            // row by row, and a whole plane at once
                            for whole in [false, true] {
                                let spans: Vec<std::ops::Range<usize>> = if whole {
                                    std::iter::once(0..dims[1]).collect()
                                } else {
                                    (0..dims[1]).map(|y| y..y + 1).collect()
                                };
                                for ys in spans {
                                    let (a, b) = ((z * dims[1] + ys.start) * dims[0], (z * dims[1] + ys.end) * dims[0]);
                                    let without = ch.prepare_rows(&setup, dims, z, ys.clone(), &filled[a..b]);
                                    let mut with = Vec::new();
                                    for v in a..b {
                                        if filled[v] != 0 {
                                            continue;
                                        }
                                        let p = [(v % dims[0]) as i32, ((v / dims[0]) % dims[1]) as i32, z as i32];
                                        let got = ch.estimate(&setup, &vol, v, v - a, 0);
                                        assert_eq!(
                                            got,
                                            stick(&vol, limit as i32, sticks, p, 0),
                                            "voxel {p:?}, limit {limit}, sticks {sticks}, chunk {chunk}"
                                        );
                                        if got.is_some() {
                                            with.push((v - a) as u32);
                                        }
                                    }
                                    assert_eq!(ch.holes(), &with[..], "holes with a stick, rows {ys:?} of {z}");
                                    assert_eq!(without + with.len(), filled[a..b].iter().filter(|&&f| f == 0).count());
                                    found += with.len();
                                }
                            }
                        }
                    }
                }
                assert!(limit == 2 || found > 0, "the case must exercise some sticks");
            }
        }
    }

    #[test]
    fn scans_equal_the_walks() {
        let dims = [17usize, 6, 5];
        let n = dims[0] * dims[1] * dims[2];
        let filled: Vec<u8> = (0..n).map(|i| ((i * 7919) % 23 == 0) as u8).collect();
        let data = vec![1u8; n];
        let acc: Vec<f32> = filled.iter().map(|&f| f as f32).collect();
        let vol = Volume { data: &data, acc: &acc, filled: &filled, dims: dims.map(|d| d as i32), comps: 1 };
        for max_steps in [1u8, 8, 16, 17, 40] {
            for d in STICKS {
                for sign in [1, -1] {
                    // a reused buffer holding garbage
                    let mut s = vec![77u8; n];
                    steps_to_filled(&filled, dims, [sign * d[0], sign * d[1], sign * d[2]], max_steps, &mut s);
                    for v in 0..n {
                        let p =
                            [(v % dims[0]) as i32, ((v / dims[0]) % dims[1]) as i32, (v / (dims[0] * dims[1])) as i32];
                        let walked = walk(&vol, p, &d, sign, max_steps as i32, 0).map_or(0, |w| w.0);
                        assert_eq!(s[v] as i32, walked, "{d:?} {sign} {v} {max_steps}");
                    }
                }
            }
        }
    }

    #[test]
    fn keys_order_and_tie_as_the_scores() {
        let setup = StickSetup::new(255, 1);
        let mut all: Vec<(f32, f64)> = Vec::new();
        for class in 0..3 {
            for total in 3..setup.by_total[class].len() {
                all.push((total as f32 * CLASS_LEN[class], setup.by_total[class][total]));
            }
        }
        for a in &all {
            for b in &all {
                assert_eq!(a.0 < b.0, a.1 > b.1, "{a:?} {b:?}");
                assert_eq!(a.0 == b.0, a.1 == b.1, "{a:?} {b:?}");
            }
        }
    }
}
