//! Frame insertion in double precision (the default path): every pixel inside the frame mask
//! goes through the ImagePixel -> VolumeVoxel matrix in f64 and is put into the nearest voxel
//! (round half up) or splatted trilinearly into the voxels around it that lie inside the
//! volume. MEAN and IMPORTANCE keep a float weighted sum and weight per voxel, so there is no
//! saturation and no rounding until the volume is read.

use super::linear_runs;
use super::nearest_runs;
use super::options::mode::{IMPORTANCE, MAXIMUM, MEAN};
use super::options::{dispatch, Options};
use super::pixel::Pixel;
use super::slab::{row_range, Segment, Slab};
use super::span::span_where;

/// Per-row pixel spans `[lo, hi]` inside the clip rectangle and the fan (computed once).
#[derive(Clone, Debug)]
pub struct CleanRows {
    spans: Vec<Vec<(i32, i32)>>,
}

impl CleanRows {
    pub fn new(opts: &Options, width: usize, height: usize) -> Self {
        let [psx, psy] = opts.pixel_spacing;
        let (cx0, cx1, cy0, cy1) = match opts.clip {
            // the clip rectangle covers pixels origin .. origin + size - 1
            Some(c) => (
                c[0].ceil() as i64,
                (c[0] + c[2]).ceil() as i64 - 1,
                c[1].ceil() as i64,
                (c[1] + c[3]).ceil() as i64 - 1,
            ),
            None => (0, width as i64 - 1, 0, height as i64 - 1),
        };
        let (x0, x1) = (cx0.max(0), cx1.min(width as i64 - 1));
        let (y0, y1) = (cy0.max(0), cy1.min(height as i64 - 1));
        let fan = opts.fan.map(|f| {
            let (a0, a1) =
                (f.angles_deg[0].min(f.angles_deg[1]).to_radians(), f.angles_deg[0].max(f.angles_deg[1]).to_radians());
            (f, a0, a1)
        });
        let spans = (0..height as i64)
            .map(|row| {
                if row < y0 || row > y1 || x0 > x1 {
                    return Vec::new();
                }
                let Some((f, a0, a1)) = fan else { return vec![(x0 as i32, x1 as i32)] };
                let inside = |col: i64| {
                    let dx = (col as f64 - f.origin[0]) * psx;
                    let dy = (row as f64 - f.origin[1]) * psy;
                    let r = dx.hypot(dy);
                    let angle = dx.atan2(dy);
                    dy >= 0.0 && r >= f.radius_start && r <= f.radius_stop && angle >= a0 && angle <= a1
                };
                // the exact test runs only near the edges of the fan's intervals along the row
                // (found in closed form); elsewhere a pixel is inside or outside by a margin
                let pieces = fan_row_intervals(&f, a0, a1, psx, psy, row);
                let near = |col: f64| pieces.iter().any(|&(lo, hi)| (col - lo).abs() <= 2.0 || (col - hi).abs() <= 2.0);
                let mut out = Vec::new();
                let mut open: Option<i32> = None;
                for col in x0..=x1 {
                    let c = col as f64;
                    let inside = if near(c) { inside(col) } else { pieces.iter().any(|&(lo, hi)| c > lo && c < hi) };
                    match (inside, open) {
                        (true, None) => open = Some(col as i32),
                        (false, Some(s)) => {
                            out.push((s, col as i32 - 1));
                            open = None;
                        }
                        _ => {}
                    }
                }
                if let Some(s) = open {
                    out.push((s, x1 as i32));
                }
                out
            })
            .collect();
        CleanRows { spans }
    }

    /// Number of pixels a frame contributes at most.
    pub fn pixels(&self) -> usize {
        self.spans.iter().flatten().map(|(a, b)| (b - a + 1) as usize).sum()
    }
}

/// The column intervals (open, in pixel units, before the exact test at their ends) where row
/// `row` crosses the fan: the wedge a0 <= atan2(dx, dy) <= a1 intersected with the ring
/// radius_start <= |(dx, dy)| <= radius_stop, at most two intervals.
fn fan_row_intervals(f: &super::options::Fan, a0: f64, a1: f64, psx: f64, psy: f64, row: i64) -> Vec<(f64, f64)> {
    let dy = (row as f64 - f.origin[1]) * psy;
    if dy < 0.0 {
        return Vec::new();
    }
    let (w0, w1) = (dy * a0.tan(), dy * a1.tan());
    let outer = f.radius_stop * f.radius_stop - dy * dy;
    if outer < 0.0 {
        return Vec::new();
    }
    let outer = outer.sqrt();
    let inner = (f.radius_start * f.radius_start - dy * dy).max(0.0).sqrt();
    let to_col = |dx: f64| f.origin[0] + dx / psx;
    [(-outer, -inner), (inner, outer)]
        .iter()
        .filter_map(|&(lo, hi)| {
            let (lo, hi) = (lo.max(w0), hi.min(w1));
            (lo <= hi).then(|| (to_col(lo), to_col(hi)))
        })
        .collect()
}

/// Floor of a finite value as an integer without a libm call (saturating far outside i32).
#[inline]
fn floor_i(x: f64) -> i32 {
    let i = x as i32;
    i - ((x < i as f64) as i32)
}

/// Inserts one frame into the slab. `m` is the row-major ImagePixel -> VolumeVoxel matrix.
#[allow(clippy::too_many_arguments)]
pub fn insert<T: Pixel>(
    slab: &mut Slab<'_, T, f32>,
    frame: &[T],
    importance: Option<&[u8]>,
    width: usize,
    m: &[f64; 16],
    rows: &CleanRows,
    opts: &Options,
    nz: i32,
) {
    dispatch!(opts, insert_impl::<T>(slab, frame, importance, width, m, rows, opts, nz))
}

#[allow(clippy::too_many_arguments)]
fn insert_impl<T: Pixel, const LINEAR: bool, const MODE: u8>(
    slab: &mut Slab<'_, T, f32>,
    frame: &[T],
    importance: Option<&[u8]>,
    width: usize,
    m: &[f64; 16],
    rows: &CleanRows,
    opts: &Options,
    nz: i32,
) {
    let comps = slab.comps;
    let max = [slab.nx - 1, slab.ny - 1, nz - 1];
    let reject = opts.pixel_rejection.map(|t| t * comps as f64);
    let mut scratch =
        (!LINEAR && comps == 1 && nearest_runs::fits(slab)).then(|| nearest_runs::Scratch::<T>::new(width));
    let mut linear = (LINEAR && comps == 1).then(|| linear_runs::Scratch::new(width));
    for (row, spans) in rows.spans.iter().enumerate() {
        let v = row as f64;
        let base = [m[1] * v + m[3], m[5] * v + m[7], m[9] * v + m[11]];
        let line = &frame[row * width * comps..(row + 1) * width * comps];
        let imp_line = importance.map(|im| &im[row * width..(row + 1) * width]);
        for &(s, e) in spans {
            let (a, b) = row_range(base[2] + m[8] * s as f64, m[8], s, e, slab.z0, slab.z1, LINEAR);
            // pixels that map outside the volume in x or y cost nothing (a superset is kept;
            // every pixel is still checked)
            let (a, b) = axis_range(base[0], m[0], max[0], a, b);
            let (a, b) = axis_range(base[1], m[4], max[1], a, b);
            if !LINEAR {
                nearest_segment::<T, MODE>(slab, line, imp_line, &base, m, a, b, comps, reject, &max, scratch.as_mut());
                continue;
            }
            if let Some(lin) = linear.as_mut() {
                let seg = Segment { line, importance: imp_line, base, step: [m[0], m[4], m[8]], a, b, reject };
                linear_runs::insert_segment::<T, MODE>(slab, &seg, &max, lin);
                continue;
            }
            // multi-component frames: consecutive pixels with the same base voxel accumulate
            // their corner contributions in a cube before they touch memory
            let mut cube = Cube::new();
            for i in a..=b {
                let px = &line[i as usize * comps..(i as usize + 1) * comps];
                let Some(weight) = pixel_weight::<T, MODE>(px, imp_line, i, reject) else { continue };
                let weight = weight as f32;
                let u = i as f64;
                let p = [base[0] + m[0] * u, base[1] + m[4] * u, base[2] + m[8] * u];
                let fi = [floor_i(p[0]), floor_i(p[1]), floor_i(p[2])];
                let f = [fi[0] as f64, fi[1] as f64, fi[2] as f64];
                let t = [p[0] - f[0], p[1] - f[1], p[2] - f[2]];
                if comps <= RUN_COMPONENTS {
                    // consecutive pixels with the same base voxel accumulate their eight
                    // corner contributions in a run, flushed when the base changes
                    if fi != cube.base {
                        cube.flush::<T, MODE>(slab, &max);
                        cube.base = fi;
                    }
                    let wx = [1.0 - t[0], t[0]];
                    let wy = [1.0 - t[1], t[1]];
                    let wz = [1.0 - t[2], t[2]];
                    for j in 0..8 {
                        let frac = wx[(j >> 2) & 1] * wy[(j >> 1) & 1] * wz[j & 1];
                        if MODE == MEAN || MODE == IMPORTANCE {
                            if frac > 0.0 {
                                cube.corners[j].add::<T, MODE>(px, weight as f64 * frac);
                            }
                        } else if frac >= 0.125 {
                            cube.corners[j].add::<T, MODE>(px, frac);
                        }
                    }
                    continue;
                }
                for j in 0..8 {
                    let (dx, dy, dz) = ((j >> 2) & 1, (j >> 1) & 1, j & 1);
                    let wj = (if dx == 1 { t[0] } else { 1.0 - t[0] })
                        * (if dy == 1 { t[1] } else { 1.0 - t[1] })
                        * (if dz == 1 { t[2] } else { 1.0 - t[2] });
                    if wj <= 0.0 {
                        continue;
                    }
                    let (x, y, z) = (fi[0] + dx, fi[1] + dy, fi[2] + dz);
                    if x < 0 || y < 0 || z < 0 || x > max[0] || y > max[1] || z > max[2] || !slab.owns(z) {
                        continue;
                    }
                    apply::<T, MODE>(slab, px, x, y, z, weight, wj);
                }
            }
            cube.flush::<T, MODE>(slab, &max);
        }
    }
}

/// The weight a pixel enters with (its importance for IMPORTANCE, else 1), or None when it is
/// rejected (darker than the threshold summed over components, or of zero importance).
#[inline(always)]
fn pixel_weight<T: Pixel, const MODE: u8>(
    px: &[T],
    imp_line: Option<&[u8]>,
    i: i32,
    reject: Option<f64>,
) -> Option<f64> {
    if let Some(t) = reject {
        if px.iter().map(|v| v.to_f64()).sum::<f64>() < t {
            return None;
        }
    }
    if MODE == IMPORTANCE {
        let w = imp_line.map_or(0.0, |l| l[i as usize] as f64);
        return (w != 0.0).then_some(w);
    }
    Some(1.0)
}

/// `base + step * u + 1/2`: the position whose truncation is the nearest voxel (round half up).
#[inline(always)]
fn q_at(base: f64, step: f64, u: i32) -> f64 {
    (base + step * u as f64) + 0.5
}

/// The pixels `u` of `a..=b` with `lo <= q_at(base, step, u) < hi`, as an interval. `q_at` is
/// monotonic in `u` (each floating-point step is), so the set is an interval and binary
/// searches with the very same arithmetic as the insertion loop find its exact ends.
fn exact_span(base: f64, step: f64, lo: f64, hi: f64, a: i32, b: i32) -> (i32, i32) {
    span_where(|u| q_at(base, step, u), step, lo, hi, a, b)
}

/// Nearest-neighbour insertion of one row segment: the exact sub-segment that lands inside the
/// slab is found first, so the loop itself needs no bounds checks; consecutive pixels that
/// fall in one voxel are combined in a run before they touch memory.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn nearest_segment<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, f32>,
    line: &[T],
    imp_line: Option<&[u8]>,
    base: &[f64; 3],
    m: &[f64; 16],
    a: i32,
    b: i32,
    comps: usize,
    reject: Option<f64>,
    max: &[i32; 3],
    scratch: Option<&mut nearest_runs::Scratch<T>>,
) {
    let (a, b) = exact_span(base[0], m[0], 0.0, (max[0] + 1) as f64, a, b);
    let (a, b) = exact_span(base[1], m[4], 0.0, (max[1] + 1) as f64, a, b);
    let (a, b) = exact_span(base[2], m[8], slab.z0 as f64, slab.z1 as f64, a, b);
    if a > b {
        return;
    }
    if let Some(scratch) = scratch {
        let seg = Segment { line, importance: imp_line, base: *base, step: [m[0], m[4], m[8]], a, b, reject };
        return nearest_runs::insert_segment::<T, MODE>(slab, &seg, scratch);
    }
    let mut run = Run::new();
    for i in a..=b {
        let px = &line[i as usize * comps..(i as usize + 1) * comps];
        let Some(weight) = pixel_weight::<T, MODE>(px, imp_line, i, reject) else { continue };
        // inside the span every coordinate is in range, so truncation is the floor
        let x = q_at(base[0], m[0], i) as i32;
        let y = q_at(base[1], m[4], i) as i32;
        let z = q_at(base[2], m[8], i) as i32;
        if comps <= RUN_COMPONENTS {
            let v = slab.voxel(x, y, z);
            if v != run.voxel {
                run.flush::<T, MODE>(slab);
                run.voxel = v;
            }
            run.hits.add::<T, MODE>(px, weight);
        } else {
            apply::<T, MODE>(slab, px, x, y, z, weight as f32, 1.0);
        }
    }
    run.flush::<T, MODE>(slab);
}

/// Pixel sub-range of `a..=b` where `base + d * u` can lie within `-1 ..= max + 1`.
fn axis_range(base: f64, d: f64, max: i32, a: i32, b: i32) -> (i32, i32) {
    let (lo, hi) = (-1.0, max as f64 + 1.0);
    if d.abs() < 1e-12 {
        return if base >= lo && base <= hi { (a, b) } else { (a, a - 1) };
    }
    let (u1, u2) = ((lo - base) / d, (hi - base) / d);
    let (u1, u2) = if u1 < u2 { (u1, u2) } else { (u2, u1) };
    let lo_u = (u1.floor() - 1.0).max(a as f64);
    let hi_u = (u2.ceil() + 1.0).min(b as f64);
    if lo_u > hi_u {
        (a, a - 1)
    } else {
        (lo_u as i32, hi_u as i32)
    }
}

const RUN_COMPONENTS: usize = 4;

/// Weighted sum of consecutive pixels that fall in one voxel (nearest neighbour MEAN).
struct Run {
    voxel: usize,
    hits: Hits,
}

/// What the pixels of a run did to one voxel: for MEAN / IMPORTANCE the weighted sums, for
/// MAXIMUM the largest value, for LATEST the last one; and the total weight.
#[derive(Clone, Copy)]
struct Hits {
    val: [f64; RUN_COMPONENTS],
    weight: f64,
    any: bool,
}

impl Hits {
    const EMPTY: Hits = Hits { val: [0.0; RUN_COMPONENTS], weight: 0.0, any: false };

    #[inline(always)]
    fn add<T: Pixel, const MODE: u8>(&mut self, px: &[T], w: f64) {
        match MODE {
            MEAN | IMPORTANCE => {
                for (v, p) in self.val.iter_mut().zip(px) {
                    *v += w * p.to_f64();
                }
            }
            MAXIMUM => {
                for (v, p) in self.val.iter_mut().zip(px) {
                    if !self.any || *v < p.to_f64() {
                        *v = p.to_f64();
                    }
                }
            }
            _ => {
                for (v, p) in self.val.iter_mut().zip(px) {
                    *v = p.to_f64();
                }
            }
        }
        self.weight += w;
        self.any = true;
    }

    /// Applies the hits to voxel `v` (values of type T round-trip exactly through f64).
    #[inline(always)]
    fn apply<T: Pixel, const MODE: u8>(&self, slab: &mut Slab<'_, T, f32>, v: usize) {
        if !self.any {
            return;
        }
        let comps = slab.comps;
        match MODE {
            MEAN | IMPORTANCE => {
                for (s, r) in slab.sum[v * comps..(v + 1) * comps].iter_mut().zip(&self.val) {
                    *s += *r as f32;
                }
            }
            MAXIMUM => {
                let first = slab.acc[v] == 0.0;
                for (o, r) in slab.data[v * comps..(v + 1) * comps].iter_mut().zip(&self.val) {
                    if first || o.to_f64() < *r {
                        *o = T::from_f64_trunc(*r);
                    }
                }
            }
            _ => {
                for (o, r) in slab.data[v * comps..(v + 1) * comps].iter_mut().zip(&self.val) {
                    *o = T::from_f64_trunc(*r);
                }
            }
        }
        slab.acc[v] += self.weight as f32;
    }
}

impl Run {
    fn new() -> Self {
        Run { voxel: usize::MAX, hits: Hits::EMPTY }
    }

    #[inline]
    fn flush<T: Pixel, const MODE: u8>(&mut self, slab: &mut Slab<'_, T, f32>) {
        if self.voxel != usize::MAX {
            self.hits.apply::<T, MODE>(slab, self.voxel);
        }
        *self = Run::new();
    }
}

/// The trilinear contributions of consecutive pixels around one base voxel. MAXIMUM and
/// LATEST take only the corners that get at least 1/8 of a pixel, as PLUS does.
struct Cube {
    base: [i32; 3],
    corners: [Hits; 8],
}

impl Cube {
    fn new() -> Self {
        Cube { base: [i32::MIN; 3], corners: [Hits::EMPTY; 8] }
    }

    #[inline]
    fn flush<T: Pixel, const MODE: u8>(&mut self, slab: &mut Slab<'_, T, f32>, max: &[i32; 3]) {
        if self.base[0] != i32::MIN {
            for j in 0..8 {
                if !self.corners[j].any {
                    continue;
                }
                let (x, y, z) = (
                    self.base[0] + ((j as i32 >> 2) & 1),
                    self.base[1] + ((j as i32 >> 1) & 1),
                    self.base[2] + (j as i32 & 1),
                );
                if x < 0 || y < 0 || z < 0 || x > max[0] || y > max[1] || z > max[2] || !slab.owns(z) {
                    continue;
                }
                let v = slab.voxel(x, y, z);
                self.corners[j].apply::<T, MODE>(slab, v);
            }
        }
        *self = Cube::new();
    }
}

/// One pixel's contribution `frac` (1 for nearest neighbour, the trilinear weight otherwise)
/// to voxel (x, y, z). MAXIMUM and LATEST with trilinear splatting update only the voxels
/// that get at least 1/8 of the pixel, as PLUS does.
#[inline(always)]
fn apply<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, f32>,
    px: &[T],
    x: i32,
    y: i32,
    z: i32,
    weight: f32,
    frac: f64,
) {
    let v = slab.voxel(x, y, z);
    let comps = slab.comps;
    match MODE {
        MEAN | IMPORTANCE => {
            let w = weight * frac as f32;
            for (s, i) in slab.sum[v * comps..(v + 1) * comps].iter_mut().zip(px) {
                *s += w * i.to_f64() as f32;
            }
            slab.acc[v] += w;
        }
        MAXIMUM => {
            if frac < 0.125 {
                return;
            }
            let first = slab.acc[v] == 0.0;
            for (o, i) in slab.data[v * comps..(v + 1) * comps].iter_mut().zip(px) {
                if first || *o < *i {
                    *o = *i;
                }
            }
            slab.acc[v] += frac as f32;
        }
        _ => {
            if frac < 0.125 {
                return;
            }
            slab.data[v * comps..(v + 1) * comps].copy_from_slice(px);
            slab.acc[v] += frac as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::options::Fan;
    use super::*;

    #[test]
    fn fan_spans_equal_the_pixel_test() {
        let fans = [
            (
                Fan { origin: [380.0, 20.0], angles_deg: [-45.0, 45.0], radius_start: 120.0, radius_stop: 360.0 },
                [1.0, 1.0],
                None,
            ),
            (
                Fan { origin: [100.5, -30.25], angles_deg: [-70.0, 10.0], radius_start: 0.0, radius_stop: 150.0 },
                [0.3, 0.45],
                Some([5.0, 3.0, 180.0, 140.0]),
            ),
            (
                Fan { origin: [64.0, 0.0], angles_deg: [-30.0, 30.0], radius_start: 40.0, radius_stop: 41.0 },
                [1.0, 1.0],
                None,
            ),
            (
                Fan { origin: [64.0, 10.0], angles_deg: [0.0, 0.0], radius_start: 0.0, radius_stop: 100.0 },
                [1.0, 2.0],
                None,
            ),
        ];
        for (fan, ps, clip) in fans {
            let opts = Options { fan: Some(fan), pixel_spacing: ps, clip, ..Options::default() };
            let (w, h) = (200usize, 160usize);
            let rows = CleanRows::new(&opts, w, h);
            let (a0, a1) = (fan.angles_deg[0].to_radians(), fan.angles_deg[1].to_radians());
            for row in 0..h {
                for col in 0..w {
                    let dx = (col as f64 - fan.origin[0]) * ps[0];
                    let dy = (row as f64 - fan.origin[1]) * ps[1];
                    let in_clip = clip.is_none_or(|c: [f64; 4]| {
                        col as f64 >= c[0].ceil()
                            && (col as f64) < (c[0] + c[2]).ceil()
                            && row as f64 >= c[1].ceil()
                            && (row as f64) < (c[1] + c[3]).ceil()
                    });
                    let angle = dx.atan2(dy);
                    let want = in_clip
                        && dy >= 0.0
                        && dx.hypot(dy) >= fan.radius_start
                        && dx.hypot(dy) <= fan.radius_stop
                        && angle >= a0
                        && angle <= a1;
                    let got = rows.spans[row].iter().any(|&(a, b)| col as i32 >= a && col as i32 <= b);
                    assert_eq!(got, want, "{fan:?} row {row} col {col}");
                }
            }
        }
    }

    #[test]
    fn exact_span_matches_a_pixel_by_pixel_check() {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..2000 {
            let base = rnd() * 50.0;
            let step = if rnd() > 0.8 { 0.0 } else { rnd() * 0.3 };
            let (lo, hi) = (rnd().abs() * 10.0, 10.0 + rnd().abs() * 40.0);
            let (a, b) = (0, 819);
            let (s, e) = exact_span(base, step, lo, hi, a, b);
            for u in a..=b {
                let q = q_at(base, step, u);
                assert_eq!(q >= lo && q < hi, u >= s && u <= e, "base {base} step {step} u {u}");
            }
        }
    }
}
