//! Frame insertion in PLUS's default "FULL" arithmetic (vtkOptimizedInsertSlice with fixed
//! point): the ImagePixel -> VolumeVoxel matrix in 32-bit fixed point with 14 fractional bits,
//! PLUS's row extent search, its one-pixel fan inset, its tolerant rounding, and its uint16
//! accumulation buffer (256 per full-weight hit, saturating at 65535; nearest-neighbour MEAN
//! stops averaging above 65279 and then blends 1/256 of each new pixel).
//!
//! Known PLUS defects that are not reproduced (there are no baselines for them, and they
//! corrupt data): a zero importance-mask pixel ends PLUS's row and misaligns later rows (here
//! the pixel is skipped); the saturated-voxel blend updates only the first component and
//! shifts the remaining ones (here every component is blended); pixels that PLUS's extent
//! search lets through outside the volume are written out of bounds by PLUS (here skipped).

use super::fixed::{floor_fixed, plus_floor, round_fixed, Fixed};
use super::options::mode::{self, IMPORTANCE, LATEST, MEAN};
use super::options::{dispatch, Options};
use super::pixel::Pixel;
use super::plus_extent::find_extent;
use super::slab::{row_range, Slab};

const MULTIPLIER: u16 = 256;
const THRESHOLD: u16 = 65279;
const SATURATED: u16 = 65535;

/// Per-row clipping computed once for a frame size: the clip rectangle and the fan bounds.
#[derive(Clone, Debug)]
pub struct PlusRows {
    width: i32,
    clip: [i32; 4],
    fan: Option<Vec<FanRow>>,
}

#[derive(Clone, Copy, Debug)]
struct FanRow {
    /// outside the stop radius: nothing on this row
    empty: bool,
    lo: i32,
    hi: i32,
    /// pixels skipped in the middle (inside the start radius)
    skip: Option<(i32, i32)>,
}

impl PlusRows {
    pub fn new(opts: &Options, width: usize, height: usize) -> Self {
        let (w, h) = (width as i32, height as i32);
        let (cx, cy, sx, sy) = match opts.clip {
            Some(c) => (c[0], c[1], c[2], c[3]),
            None => (0.0, 0.0, (w - 1) as f64, (h - 1) as f64),
        };
        let [psx, psy] = opts.pixel_spacing;
        // GetClipExtent: ceil/floor of the rectangle in pixels; the upper bound is inclusive
        let (mut x0, mut x1) = ((cx / psx).ceil() as i32, ((cx + sx) / psx).floor() as i32);
        let (mut y0, mut y1) = ((cy / psy).ceil() as i32, ((cy + sy) / psy).floor() as i32);
        if x0 > x1 {
            std::mem::swap(&mut x0, &mut x1);
        }
        if y0 > y1 {
            std::mem::swap(&mut y0, &mut y1);
        }
        x0 = x0.max(0);
        x1 = x1.min(w - 1);
        if x0 > x1 {
            (x0, x1) = (0, -1);
        }
        y0 = y0.max(0);
        y1 = y1.min(h - 1);
        if y0 > y1 {
            (y0, y1) = (0, -1);
        }
        let fan = opts.fan.and_then(|f| {
            let aspect = (psy / psx).abs();
            let mut left = (f.angles_deg[0] * (std::f64::consts::PI / 180.0)).tan() * aspect;
            let mut right = (f.angles_deg[1] * (std::f64::consts::PI / 180.0)).tan() * aspect;
            if left > right {
                std::mem::swap(&mut left, &mut right);
            }
            if left == 0.0 && right == 0.0 {
                return None;
            }
            let (ox, oy) = (f.origin[0] / psx, f.origin[1] / psy);
            let (sq_start, sq_stop) = (f.radius_start * f.radius_start, f.radius_stop * f.radius_stop);
            let (sx2, sy2) = (psx * psx, psy * psy);
            let rows = (0..h)
                .map(|row| {
                    let y = row as f64 - oy;
                    let mut lo = -plus_floor(-(left * y + ox + 1.0));
                    let mut hi = plus_floor(right * y + ox - 1.0);
                    let depth2 = (y * y) * sy2;
                    let stop = sq_stop - depth2;
                    if stop < 0.0 {
                        return FanRow { empty: true, lo, hi, skip: None };
                    }
                    let stop = (stop / sx2).sqrt();
                    lo = lo.max(-plus_floor(-(ox - stop + 1.0)));
                    hi = hi.min(plus_floor(ox + stop - 1.0));
                    let start = sq_start - depth2;
                    let skip = (start > 0.0).then(|| {
                        let start = (start / sx2).sqrt();
                        (-plus_floor(-(ox - start + 1.0)), plus_floor(ox + start - 1.0))
                    });
                    FanRow { empty: false, lo, hi, skip }
                })
                .collect();
            Some(rows)
        });
        PlusRows { width: w, clip: [x0, x1, y0, y1], fan }
    }

    /// The pixel segments of row `row` to insert, given PLUS's extent `[start, end]`.
    fn segments(&self, row: i32, mut start: i32, mut end: i32) -> [(i32, i32); 2] {
        let none = (0, -1);
        let mut skip = None;
        if let Some(fan) = &self.fan {
            if start <= end {
                let f = fan[row as usize];
                start = start.max(f.lo);
                end = end.min(f.hi);
                if f.empty {
                    (start, end) = (0, -1);
                } else {
                    skip = f.skip;
                }
            }
        }
        start = start.max(self.clip[0]);
        end = end.min(self.clip[1]);
        if start > end || row < self.clip[2] || row > self.clip[3] {
            (start, end) = (0, -1);
        }
        if let Some((s, e)) = skip {
            if s < start {
                if start < e + 1 {
                    start = e + 1;
                    if end < start {
                        end = start - 1;
                    }
                }
                skip = None;
            } else if e > end {
                if end > s - 1 {
                    end = s - 1;
                    if end < start {
                        end = start - 1;
                    }
                }
                skip = None;
            }
        }
        match skip {
            Some((s, e)) => [(start, s - 1), (e + 1, end)],
            None => [(start, end), none],
        }
    }
}

/// A frame placed in the volume as PLUS places it: the ImagePixel -> VolumeVoxel x axis in
/// fixed point and, per row, its start point and the pixel segments PLUS inserts (its extent
/// search, fan and clip applied). Computed once per frame, shared by every slab.
pub struct PlusFrame {
    x: [Fixed; 3],
    rows: Vec<([Fixed; 3], [(i32, i32); 2])>,
}

impl PlusFrame {
    pub fn new(m: &[f64; 16], rows: &PlusRows, height: usize, dims: [usize; 3]) -> Self {
        let f = |i: usize| Fixed::from_f64(m[i]);
        let (x, y, o) = ([f(0), f(4), f(8)], [f(1), f(5), f(9)], [f(3), f(7), f(11)]);
        let max = [dims[0] as i32 - 1, dims[1] as i32 - 1, dims[2] as i32 - 1];
        let ext = [0, rows.width - 1];
        let plans = (0..height as i32)
            .map(|row| {
                let p1 = [o[0].add(y[0].mul_int(row)), o[1].add(y[1].mul_int(row)), o[2].add(y[2].mul_int(row))];
                let (start, end) = find_extent(&p1, &x, &[0, 0, 0], &max, ext);
                (p1, rows.segments(row, start, end))
            })
            .collect();
        PlusFrame { x, rows: plans }
    }
}


/// Inserts one frame (`width * height * comps` pixels, row-major) into the slab.
#[allow(clippy::too_many_arguments)]
pub fn insert<T: Pixel>(
    slab: &mut Slab<'_, T, u16>,
    frame: &[T],
    importance: Option<&[u8]>,
    width: usize,
    plan: &PlusFrame,
    opts: &Options,
    nz: i32,
) {
    dispatch!(opts, insert_impl::<T>(slab, frame, importance, width, plan, opts, nz))
}

#[allow(clippy::too_many_arguments)]
fn insert_impl<T: Pixel, const LINEAR: bool, const MODE: u8>(
    slab: &mut Slab<'_, T, u16>,
    frame: &[T],
    importance: Option<&[u8]>,
    width: usize,
    plan: &PlusFrame,
    opts: &Options,
    nz: i32,
) {
    let max = [slab.nx - 1, slab.ny - 1, nz - 1];
    let comps = slab.comps;
    let reject = opts.pixel_rejection.map(|t| t * comps as f64);
    let x = &plan.x;
    let mut scratch = PlusScratch::new::<T, MODE>(if !LINEAR && comps == 1 { width } else { 0 });
    for (row, (p1, segments)) in plan.rows.iter().enumerate() {
        for &(s, e) in segments {
            if s > e {
                continue;
            }
            let pz = p1[2].add(x[2].mul_int(s)).to_f64();
            let (a, b) = row_range(pz, x[2].to_f64(), s, e, slab.z0, slab.z1, LINEAR);
            if a > b {
                continue;
            }
            let line = &frame[row * width * comps..(row + 1) * width * comps];
            let imp_line = importance.map(|im| &im[row * width..(row + 1) * width]);
            if !LINEAR && comps == 1 {
                nearest_segment::<T, MODE>(slab, line, imp_line, (a, b), p1, x, reject, &max, &mut scratch);
                continue;
            }
            for i in a..=b {
                let px = &line[i as usize * comps..(i as usize + 1) * comps];
                if let Some(t) = reject {
                    if px.iter().map(|v| v.to_f64()).sum::<f64>() < t {
                        continue;
                    }
                }
                let imp = imp_line.map_or(0, |l| l[i as usize]);
                let p = [p1[0].add(x[0].mul_int(i)), p1[1].add(x[1].mul_int(i)), p1[2].add(x[2].mul_int(i))];
                if LINEAR {
                    trilinear::<T, MODE>(slab, px, imp, &p, &max)
                } else {
                    nearest::<T, MODE>(slab, px, imp, &p, &max)
                }
            }
        }
    }
}

#[inline(always)]
fn nearest<T: Pixel, const MODE: u8>(slab: &mut Slab<'_, T, u16>, px: &[T], imp: u8, p: &[Fixed; 3], max: &[i32; 3]) {
    let (x, y, z) = (round_fixed(p[0]), round_fixed(p[1]), round_fixed(p[2]));
    if !slab.owns(z) || x < 0 || y < 0 || x > max[0] || y > max[1] {
        return;
    }
    let v = slab.voxel(x, y, z);
    let comps = slab.comps;
    update_nearest::<T, MODE>(&mut slab.data[v * comps..(v + 1) * comps], &mut slab.acc[v], px, imp, &mut slab.overflow);
}

/// PLUS's update of one voxel (`out`, `acc`) by one pixel in nearest-neighbour insertion.
#[inline(always)]
fn update_nearest<T: Pixel, const MODE: u8>(out: &mut [T], acc: &mut u16, px: &[T], imp: u8, overflow: &mut u64) {
    match MODE {
        MEAN | IMPORTANCE => {
            let weight = if MODE == MEAN { MULTIPLIER } else { imp as u16 };
            if weight == 0 {
                return;
            }
            if *acc <= THRESHOLD {
                let new_acc = (*acc as u32 + weight as u32).min(u16::MAX as u32) as u16;
                if new_acc > THRESHOLD {
                    *overflow += 1;
                }
                if MODE == MEAN {
                    // acc is always a multiple of 256 here: k earlier hits
                    let k = *acc / MULTIPLIER;
                    for (o, i) in out.iter_mut().zip(px) {
                        *o = T::plus_nn_mean_hits(*i, *o, k);
                    }
                } else {
                    for (o, i) in out.iter_mut().zip(px) {
                        *o = T::plus_nn_mean(*i, *o, weight, *acc, new_acc);
                    }
                }
                *acc = if new_acc < SATURATED { new_acc } else { SATURATED };
            } else {
                for (o, i) in out.iter_mut().zip(px) {
                    *o = T::plus_saturated_blend(*i, *o);
                }
            }
        }
        mode::MAXIMUM => {
            for (o, i) in out.iter_mut().zip(px) {
                if *o < *i {
                    *o = *i;
                }
            }
            *acc = MULTIPLIER;
        }
        _ => {
            out.copy_from_slice(px);
            *acc = MULTIPLIER;
        }
    }
}

/// PLUS's `Round` of a fixed-point value (as `round_fixed`) in 32-bit arithmetic, for the
/// vectorised passes: `(p + 2^13) >> 14` is `p >> 14` plus bit 13 of `p`.
#[inline(always)]
fn round_raw(p: i32) -> i32 {
    (p >> 14) + ((p >> 13) & 1)
}

/// Buffers of the single-component nearest-neighbour path, reused across the rows of a frame.
pub struct PlusScratch {
    offsets: Vec<u32>,
    starts: Vec<u32>,
    /// 8-bit MEAN on a CPU with AVX-512: the runs, sixteen at a time
    runs: Option<super::plus_nearest_mean::Runs>,
}

impl PlusScratch {
    pub fn new<T: Pixel, const MODE: u8>(width: usize) -> Self {
        let lanes = MODE == MEAN && std::any::TypeId::of::<T>() == std::any::TypeId::of::<u8>() && super::plus_nearest_mean::available();
        PlusScratch { offsets: vec![0; width], starts: vec![0; width + 17], runs: lanes.then(|| super::plus_nearest_mean::Runs::new(width)) }
    }
}

/// No voxel: the pixel is outside the slab or the volume, rejected, or of zero importance.
const SKIP: u32 = u32::MAX;

/// Nearest-neighbour insertion of pixels `a..=b` of a single-component row, with the
/// arithmetic of the per-pixel loop: the slab offset of every pixel in one vectorised pass,
/// then each run of consecutive pixels in one voxel updates that voxel held in registers
/// (PLUS's per-pixel updates in pixel order, without a store and reload between pixels).
#[allow(clippy::too_many_arguments)]
fn nearest_segment<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, u16>,
    line: &[T],
    imp_line: Option<&[u8]>,
    (a, b): (i32, i32),
    p1: &[Fixed; 3],
    x: &[Fixed; 3],
    reject: Option<f64>,
    max: &[i32; 3],
    sc: &mut PlusScratch,
) {
    let len = (b - a + 1) as usize;
    let pixels = &line[a as usize..=b as usize];
    let imps = imp_line.map(|l| &l[a as usize..=b as usize]);
    let offsets = &mut sc.offsets[..len];
    plus_offsets(slab, pixels, imps.filter(|_| MODE == IMPORTANCE), a, p1, x, reject, max, offsets);
    let n = super::nearest_runs::run_starts(offsets, &mut sc.starts);
    #[cfg(target_arch = "x86_64")]
    if let Some(runs) = sc.runs.as_mut() {
        // the runs that reach a voxel, without branching on which do
        let mut m = 0;
        for r in 0..n {
            let (s, e) = (sc.starts[r], sc.starts[r + 1]);
            runs.voxel[m] = offsets[s as usize];
            runs.start[m] = s;
            runs.len[m] = e - s;
            m += (offsets[s as usize] != SKIP) as usize;
        }
        // SAFETY: PlusScratch only holds runs for u8 pixels on a CPU that has AVX-512F and CD
        // (`available`); the runs lie in the segment and their voxels in the slab
        let (data, px) = unsafe { (&mut *(&mut *slab.data as *mut [T] as *mut [u8]), &*(pixels as *const [T] as *const [u8])) };
        slab.overflow += unsafe {
            super::plus_nearest_mean::mean_runs_u8(data, slab.acc, px, runs, m, |o, a, p, ov| {
                update_nearest::<u8, MEAN>(std::slice::from_mut(o), a, &[p], 0, ov)
            })
        };
        return;
    }
    let mut overflow = 0;
    for r in 0..n {
        let (s, e) = (sc.starts[r] as usize, sc.starts[r + 1] as usize);
        let v = offsets[s];
        if v == SKIP {
            continue;
        }
        let v = v as usize;
        let mut o = [slab.data[v]];
        let mut acc = slab.acc[v];
        for k in s..e {
            let imp = imps.map_or(0, |m| m[k]);
            update_nearest::<T, MODE>(&mut o, &mut acc, std::slice::from_ref(&pixels[k]), imp, &mut overflow);
        }
        slab.data[v] = o[0];
        slab.acc[v] = acc;
    }
    slab.overflow += overflow;
}

/// Slab offset of each pixel of a segment starting at pixel `a`, or SKIP.
#[allow(clippy::too_many_arguments)]
fn plus_offsets<T: Pixel>(
    slab: &Slab<'_, T, u16>,
    pixels: &[T],
    imps: Option<&[u8]>,
    a: i32,
    p1: &[Fixed; 3],
    x: &[Fixed; 3],
    reject: Option<f64>,
    max: &[i32; 3],
    out: &mut [u32],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above)
        return unsafe { plus_offsets_avx2(slab, pixels, imps, a, p1, x, reject, max, out) };
    }
    plus_offsets_body(slab, pixels, imps, a, p1, x, reject, max, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn plus_offsets_avx2<T: Pixel>(
    slab: &Slab<'_, T, u16>,
    pixels: &[T],
    imps: Option<&[u8]>,
    a: i32,
    p1: &[Fixed; 3],
    x: &[Fixed; 3],
    reject: Option<f64>,
    max: &[i32; 3],
    out: &mut [u32],
) {
    plus_offsets_body(slab, pixels, imps, a, p1, x, reject, max, out)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn plus_offsets_body<T: Pixel>(
    slab: &Slab<'_, T, u16>,
    pixels: &[T],
    imps: Option<&[u8]>,
    a: i32,
    p1: &[Fixed; 3],
    x: &[Fixed; 3],
    reject: Option<f64>,
    max: &[i32; 3],
    out: &mut [u32],
) {
    let (z0, z1, nx, ny) = (slab.z0, slab.z1, slab.nx, slab.ny);
    for (k, o) in out.iter_mut().enumerate() {
        let i = a + k as i32;
        // the positions of the per-pixel loop: p1 + x * i, wrapping as PLUS's 32-bit ints do
        let (vx, vy, vz) = (round_raw(p1[0].add(x[0].mul_int(i)).0), round_raw(p1[1].add(x[1].mul_int(i)).0), round_raw(p1[2].add(x[2].mul_int(i)).0));
        let inside = vx >= 0 && vy >= 0 && vx <= max[0] && vy <= max[1] && vz >= z0 && vz < z1;
        let offset = ((vz.wrapping_sub(z0)).wrapping_mul(ny).wrapping_add(vy)).wrapping_mul(nx).wrapping_add(vx) as u32;
        *o = if inside { offset } else { SKIP };
    }
    if let Some(t) = reject {
        for (o, px) in out.iter_mut().zip(pixels) {
            *o = if px.to_f64() < t { SKIP } else { *o };
        }
    }
    if let Some(m) = imps {
        for (o, &w) in out.iter_mut().zip(m) {
            *o = if w == 0 { SKIP } else { *o };
        }
    }
}

#[inline(always)]
fn trilinear<T: Pixel, const MODE: u8>(slab: &mut Slab<'_, T, u16>, px: &[T], imp: u8, p: &[Fixed; 3], max: &[i32; 3]) {
    let (x0, fx) = floor_fixed(p[0]);
    let (y0, fy) = floor_fixed(p[1]);
    let (z0, fz) = floor_fixed(p[2]);
    let x1 = x0 + (fx.0 != 0) as i32;
    let y1 = y0 + (fy.0 != 0) as i32;
    let z1 = z0 + (fz.0 != 0) as i32;
    // PLUS drops the pixel unless all eight neighbours are inside
    if (x0 | (max[0] - x1) | y0 | (max[1] - y1) | z0 | (max[2] - z1)) < 0 {
        return;
    }
    if z1 < slab.z0 || z0 >= slab.z1 {
        return;
    }
    let one = Fixed::from_int(1);
    let (rx, ry, rz) = (one.sub(fx), one.sub(fy), one.sub(fz));
    let (ryrz, ryfz, fyrz, fyfz) = (ry.mul(rz), ry.mul(fz), fy.mul(rz), fy.mul(fz));
    let w = [rx.mul(ryrz), rx.mul(ryfz), rx.mul(fyrz), rx.mul(fyfz), fx.mul(ryrz), fx.mul(ryfz), fx.mul(fyrz), fx.mul(fyfz)];
    let min_weight = Fixed::from_f64(0.125);
    let comps = slab.comps;
    for j in (0..8).rev() {
        let f = w[j];
        if f.0 == 0 {
            continue;
        }
        let (x, y, z) = (if j & 4 != 0 { x1 } else { x0 }, if j & 2 != 0 { y1 } else { y0 }, if j & 1 != 0 { z1 } else { z0 });
        if !slab.owns(z) {
            continue;
        }
        let v = slab.voxel(x, y, z);
        let acc_now = slab.acc[v];
        let mut a = Fixed::from_int(acc_now as i32);
        let out = &mut slab.data[v * comps..(v + 1) * comps];
        for (o, i) in out.iter_mut().zip(px) {
            match MODE {
                mode::MAXIMUM => {
                    if f >= min_weight && *i > *o {
                        *o = *i;
                        a = f.mul_int(MULTIPLIER as i32);
                    }
                }
                LATEST => {
                    if f >= min_weight {
                        *o = *i;
                        a = f.mul_int(MULTIPLIER as i32);
                    }
                }
                MEAN => {
                    let r = Fixed::from_f64(acc_now as f64 / MULTIPLIER as f64);
                    a = f.add(r);
                    *o = T::plus_linear_mean(*i, *o, f, r, a);
                    a = a.mul_int(MULTIPLIER as i32);
                }
                _ => {
                    if imp == 0 {
                        continue;
                    }
                    a = f.mul_int(imp as i32).add(Fixed::from_int(acc_now as i32));
                    let val = f.mul_int(i.to_f64() as i32 * imp as i32).div(a).add(Fixed::from_int(acc_now as i32).div(a).mul_int(o.to_f64() as i32));
                    *o = if T::IS_FLOAT { T::from_f64_trunc(val.to_f64()) } else { T::from_f64_trunc(round_fixed(val) as f64) };
                }
            }
        }
        if a > Fixed::from_int(THRESHOLD as i32) && acc_now <= THRESHOLD {
            slab.overflow += 1;
        }
        slab.acc[v] = if a < Fixed::from_int(SATURATED as i32) { round_fixed(a) as u16 } else { SATURATED };
    }
}
