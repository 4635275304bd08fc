//! Frame insertion in PLUS's default "FULL" arithmetic (vtkOptimizedInsertSlice with fixed
//! point): the ImagePixel -> VolumeVoxel matrix in 32-bit fixed point with 14 fractional bits,
//! PLUS's row extent search, its one-pixel fan inset, its tolerant rounding, and its uint16
//! accumulation buffer (256 per full-weight hit, saturating at 65535; nearest-neighbour MEAN
//! stops averaging above 65279 and then blends 1/256 of each new pixel).
//!
//! Single-component rows take faster routes to the same result: the voxel (or cube) of every
//! pixel in one vectorised pass, then one update per run of consecutive pixels in a voxel
//! (or cube), the voxels held in registers and updated by each pixel in order (8-bit MEAN
//! follows 16 voxels at once, `plus_nearest_mean`; 8-bit trilinear MEAN, MAXIMUM and LATEST
//! put a cube's 8 corners in vector lanes, `plus_linear_runs`). A test checks them against the
//! per-pixel loop.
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
    dispatch!(opts, insert_impl::<T>(slab, frame, importance, width, plan, opts, nz, true))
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
    runs: bool,
) {
    let max = [slab.nx - 1, slab.ny - 1, nz - 1];
    let comps = slab.comps;
    let reject = opts.pixel_rejection.map(|t| t * comps as f64);
    let x = &plan.x;
    // the run paths name voxels by 32-bit slab offsets (two values reserved)
    let runs_fit = runs && slab.acc.len() < (u32::MAX - 1) as usize;
    // trilinear runs with the cube's corners in vector lanes: 8-bit MEAN, MAXIMUM and LATEST
    let linear_lanes = LINEAR
        && comps == 1
        && runs_fit
        && matches!(MODE, MEAN | mode::MAXIMUM | LATEST)
        && std::any::TypeId::of::<T>() == std::any::TypeId::of::<u8>()
        && super::plus_linear_runs::available();
    let mut scratch =
        PlusScratch::new::<T, LINEAR, MODE>(if (!LINEAR && comps == 1) || linear_lanes { width } else { 0 });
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
            if !LINEAR && comps == 1 && runs_fit {
                nearest_segment::<T, MODE>(
                    slab,
                    line,
                    imp_line,
                    &Placement { p1: *p1, x: *x, a, max, reject },
                    b,
                    &mut scratch,
                );
                continue;
            }
            #[cfg(target_arch = "x86_64")]
            if linear_lanes {
                linear_segment::<T, MODE>(slab, line, &Placement { p1: *p1, x: *x, a, max, reject }, b, &mut scratch);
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
    update_nearest::<T, MODE>(
        &mut slab.data[v * comps..(v + 1) * comps],
        &mut slab.acc[v],
        px,
        imp,
        &mut slab.overflow,
    );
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
    /// position fractions of the trilinear runs
    fractions: [Vec<i32>; 3],
    /// 8-bit MEAN on a CPU with AVX-512: the runs, sixteen at a time
    runs: Option<super::plus_nearest_mean::Runs>,
}

impl PlusScratch {
    /// Buffers for rows of `width` pixels: the fractions for trilinear splatting, the run
    /// lanes for nearest-neighbour 8-bit MEAN.
    pub fn new<T: Pixel, const LINEAR: bool, const MODE: u8>(width: usize) -> Self {
        let lanes = !LINEAR
            && MODE == MEAN
            && std::any::TypeId::of::<T>() == std::any::TypeId::of::<u8>()
            && super::plus_nearest_mean::available();
        let f = if LINEAR { width } else { 0 };
        let fractions = [vec![0; f], vec![0; f], vec![0; f]];
        PlusScratch {
            offsets: vec![0; width],
            starts: vec![0; width + 17],
            fractions,
            runs: lanes.then(|| super::plus_nearest_mean::Runs::new(width)),
        }
    }
}

/// No voxel: the pixel is outside the slab or the volume, rejected, or of zero importance.
const SKIP: u32 = u32::MAX;
/// A trilinear pixel whose cube is not wholly inside the slab: updated on its own.
const EDGE: u32 = u32::MAX - 1;

/// Nearest-neighbour insertion of pixels `a..=b` of a single-component row, with the
/// arithmetic of the per-pixel loop: the slab offset of every pixel in one vectorised pass,
/// then each run of consecutive pixels in one voxel updates that voxel held in registers
/// (PLUS's per-pixel updates in pixel order, without a store and reload between pixels).
#[allow(clippy::too_many_arguments)]
fn nearest_segment<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, u16>,
    line: &[T],
    imp_line: Option<&[u8]>,
    at: &Placement,
    b: i32,
    sc: &mut PlusScratch,
) {
    let (a, p1, x) = (at.a, &at.p1, &at.x);
    let len = (b - a + 1) as usize;
    let pixels = &line[a as usize..=b as usize];
    let imps = imp_line.map(|l| &l[a as usize..=b as usize]);
    let offsets = &mut sc.offsets[..len];
    pixel_offsets::<T, false>(slab, pixels, imps.filter(|_| MODE == IMPORTANCE), at, offsets, &mut sc.fractions);
    let n = super::nearest_runs::run_starts_fast(offsets, &mut sc.starts);
    #[cfg(target_arch = "x86_64")]
    if let Some(runs) = sc.runs.as_mut().filter(|_| straight(p1, x, a, b)) {
        // the runs that reach a voxel, without branching on which do; a voxel met again
        // right after rejected pixels is the only way two runs can share one
        // SAFETY: the CPU has AVX-512F (`available`); starts[..=n] hold the n runs and the
        // length, and the run buffers are a vector longer than the row
        let compact = unsafe { super::plus_nearest_mean::compact_runs(offsets, &sc.starts, n, SKIP, runs) };
        let (m, shared) = match compact {
            Some(m) => (m, false),
            None => {
                let mut m = 0;
                let mut shared = false;
                for r in 0..n {
                    let (s, e) = (sc.starts[r], sc.starts[r + 1]);
                    let v = offsets[s as usize];
                    runs.voxel[m] = v;
                    runs.start[m] = s;
                    runs.len[m] = e - s;
                    shared |= m > 0 && runs.voxel[m - 1] == v;
                    m += (v != SKIP) as usize;
                }
                (m, shared)
            }
        };
        if !shared {
            // SAFETY: PlusScratch only holds runs for u8 pixels on a CPU with AVX-512F
            // (`available`); the runs lie in the segment, their voxels in the slab, and no two
            // share a voxel (the row is straight and no voxel repeats after a gap)
            let (data, px) =
                unsafe { (&mut *(&mut *slab.data as *mut [T] as *mut [u8]), &*(pixels as *const [T] as *const [u8])) };
            slab.overflow += unsafe {
                super::plus_nearest_mean::mean_runs_u8(data, slab.acc, px, runs, m, |o, a, p, ov| {
                    update_nearest::<u8, MEAN>(std::slice::from_mut(o), a, &[p], 0, ov)
                })
            };
            return;
        }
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

/// Trilinear splatting of pixels `a..=b` of an 8-bit row (MEAN, MAXIMUM or LATEST): the cube
/// and fractions of every pixel in one vectorised pass, then each run of consecutive pixels in
/// one cube wholly inside the slab updates its 8 corners held in vector lanes
/// (`plus_linear_runs`); pixels of cubes at the slab's or the volume's edge go through the
/// per-pixel update. Voxels see the same updates in the same order as in the per-pixel loop.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
fn linear_segment<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, u16>,
    line: &[T],
    at: &Placement,
    b: i32,
    sc: &mut PlusScratch,
) {
    let (a, p1, x, max) = (at.a, &at.p1, &at.x, &at.max);
    let len = (b - a + 1) as usize;
    let pixels = &line[a as usize..=b as usize];
    let offsets = &mut sc.offsets[..len];
    pixel_offsets::<T, true>(slab, pixels, None, at, offsets, &mut sc.fractions);
    let [fx, fy, fz] = &sc.fractions;
    let n = super::nearest_runs::run_starts_fast(offsets, &mut sc.starts);
    let (nx, plane) = (slab.nx as usize, slab.nx as usize * slab.ny as usize);
    for r in 0..n {
        let (s, e) = (sc.starts[r] as usize, sc.starts[r + 1] as usize);
        match offsets[s] {
            SKIP => {}
            EDGE => {
                for k in s..e {
                    let i = a + k as i32;
                    let p = [p1[0].add(x[0].mul_int(i)), p1[1].add(x[1].mul_int(i)), p1[2].add(x[2].mul_int(i))];
                    trilinear::<T, MODE>(slab, &pixels[k..k + 1], 0, &p, max);
                }
            }
            v => {
                // SAFETY: `linear_lanes` allows this path only for u8 pixels on a CPU that has
                // AVX-512F and AVX2; the cube of a non-edge run lies wholly in the slab
                let (data, px) = unsafe {
                    (&mut *(&mut *slab.data as *mut [T] as *mut [u8]), &*(pixels as *const [T] as *const [u8]))
                };
                slab.overflow += unsafe {
                    match MODE {
                        MEAN => super::plus_linear_runs::run_u8::<MEAN>(
                            data,
                            slab.acc,
                            v as usize,
                            nx,
                            plane,
                            &px[s..e],
                            &fx[s..e],
                            &fy[s..e],
                            &fz[s..e],
                        ),
                        mode::MAXIMUM => super::plus_linear_runs::run_u8::<{ mode::MAXIMUM }>(
                            data,
                            slab.acc,
                            v as usize,
                            nx,
                            plane,
                            &px[s..e],
                            &fx[s..e],
                            &fy[s..e],
                            &fz[s..e],
                        ),
                        _ => super::plus_linear_runs::run_u8::<LATEST>(
                            data,
                            slab.acc,
                            v as usize,
                            nx,
                            plane,
                            &px[s..e],
                            &fx[s..e],
                            &fy[s..e],
                            &fz[s..e],
                        ),
                    }
                };
            }
        }
    }
}

/// Whether the positions `p1 + x * i` of pixels `a..=b` are free of 32-bit wrapping, so that
/// each voxel coordinate is monotonic along the segment and a voxel, once left, is never met
/// again.
fn straight(p1: &[Fixed; 3], x: &[Fixed; 3], a: i32, b: i32) -> bool {
    (0..3).all(|c| {
        let at = |i: i32| p1[c].0 as i64 + x[c].0 as i64 * i as i64;
        let fits = |v: i64| v >= i32::MIN as i64 && v <= i32::MAX as i64;
        fits(x[c].0 as i64 * a as i64) && fits(x[c].0 as i64 * b as i64) && fits(at(a)) && fits(at(b))
    })
}

/// Where the pixels of a row segment go, as the per-pixel loop places them: pixel `i` at
/// `p1 + x * i` (fixed point), the segment starting at pixel `a`; the volume's largest voxel
/// index per axis and the rejection threshold.
#[derive(Clone, Copy)]
struct Placement {
    p1: [Fixed; 3],
    x: [Fixed; 3],
    a: i32,
    max: [i32; 3],
    reject: Option<f64>,
}

/// For each pixel of a segment, in one vectorised pass: nearest neighbour, the slab offset of
/// its voxel (SKIP when outside the slab or the volume, rejected, or of zero importance);
/// trilinear, the slab offset of the first corner of its cube (EDGE when the cube is not wholly
/// inside the slab, SKIP when rejected) and its position fractions in `fractions`.
fn pixel_offsets<T: Pixel, const LINEAR: bool>(
    slab: &Slab<'_, T, u16>,
    pixels: &[T],
    imps: Option<&[u8]>,
    at: &Placement,
    out: &mut [u32],
    fractions: &mut [Vec<i32>; 3],
) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512f() {
        // SAFETY: the CPU supports AVX-512F (checked just above)
        return unsafe { pixel_offsets_avx512::<T, LINEAR>(slab, pixels, imps, at, out, fractions) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU supports AVX2 (checked just above)
        return unsafe { pixel_offsets_avx2::<T, LINEAR>(slab, pixels, imps, at, out, fractions) };
    }
    pixel_offsets_body::<T, LINEAR>(slab, pixels, imps, at, out, fractions)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn pixel_offsets_avx512<T: Pixel, const LINEAR: bool>(
    slab: &Slab<'_, T, u16>,
    pixels: &[T],
    imps: Option<&[u8]>,
    at: &Placement,
    out: &mut [u32],
    fractions: &mut [Vec<i32>; 3],
) {
    pixel_offsets_body::<T, LINEAR>(slab, pixels, imps, at, out, fractions)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pixel_offsets_avx2<T: Pixel, const LINEAR: bool>(
    slab: &Slab<'_, T, u16>,
    pixels: &[T],
    imps: Option<&[u8]>,
    at: &Placement,
    out: &mut [u32],
    fractions: &mut [Vec<i32>; 3],
) {
    pixel_offsets_body::<T, LINEAR>(slab, pixels, imps, at, out, fractions)
}

#[inline(always)]
fn pixel_offsets_body<T: Pixel, const LINEAR: bool>(
    slab: &Slab<'_, T, u16>,
    pixels: &[T],
    imps: Option<&[u8]>,
    at: &Placement,
    out: &mut [u32],
    fractions: &mut [Vec<i32>; 3],
) {
    let (z0, z1, nx, ny) = (slab.z0, slab.z1, slab.nx, slab.ny);
    let (x, max) = (&at.x, &at.max);
    let offset = |vx: i32, vy: i32, vz: i32| {
        ((vz.wrapping_sub(z0)).wrapping_mul(ny).wrapping_add(vy)).wrapping_mul(nx).wrapping_add(vx) as u32
    };
    // the positions of the per-pixel loop, p1 + x * i, wrapping as PLUS's 32-bit ints do; the
    // same values step by step (wrapping addition is exact modulo 2^32)
    let mut p =
        [at.p1[0].add(x[0].mul_int(at.a)).0, at.p1[1].add(x[1].mul_int(at.a)).0, at.p1[2].add(x[2].mul_int(at.a)).0];
    if LINEAR {
        let [fx, fy, fz] = fractions;
        for (((o, f_x), f_y), f_z) in out.iter_mut().zip(fx.iter_mut()).zip(fy.iter_mut()).zip(fz.iter_mut()) {
            // floor_fixed: the integer part and the 14-bit fraction
            let (vx, vy, vz) = (p[0] >> 14, p[1] >> 14, p[2] >> 14);
            (*f_x, *f_y, *f_z) = (p[0] & 0x3fff, p[1] & 0x3fff, p[2] & 0x3fff);
            p = [p[0].wrapping_add(x[0].0), p[1].wrapping_add(x[1].0), p[2].wrapping_add(x[2].0)];
            let inside = vx >= 0 && vy >= 0 && vx < max[0] && vy < max[1] && vz >= z0 && vz + 1 < z1;
            *o = if inside { offset(vx, vy, vz) } else { EDGE };
        }
    } else {
        for o in out.iter_mut() {
            let (vx, vy, vz) = (round_raw(p[0]), round_raw(p[1]), round_raw(p[2]));
            p = [p[0].wrapping_add(x[0].0), p[1].wrapping_add(x[1].0), p[2].wrapping_add(x[2].0)];
            let inside = vx >= 0 && vy >= 0 && vx <= max[0] && vy <= max[1] && vz >= z0 && vz < z1;
            *o = if inside { offset(vx, vy, vz) } else { SKIP };
        }
    }
    if let Some(t) = at.reject {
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
    let w = [
        rx.mul(ryrz),
        rx.mul(ryfz),
        rx.mul(fyrz),
        rx.mul(fyfz),
        fx.mul(ryrz),
        fx.mul(ryfz),
        fx.mul(fyrz),
        fx.mul(fyfz),
    ];
    let min_weight = Fixed::from_f64(0.125);
    let comps = slab.comps;
    for j in (0..8).rev() {
        let f = w[j];
        if f.0 == 0 {
            continue;
        }
        let (x, y, z) =
            (if j & 4 != 0 { x1 } else { x0 }, if j & 2 != 0 { y1 } else { y0 }, if j & 1 != 0 { z1 } else { z0 });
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
                    let val = f
                        .mul_int(i.to_f64() as i32 * imp as i32)
                        .div(a)
                        .add(Fixed::from_int(acc_now as i32).div(a).mul_int(o.to_f64() as i32));
                    *o = if T::IS_FLOAT {
                        T::from_f64_trunc(val.to_f64())
                    } else {
                        T::from_f64_trunc(round_fixed(val) as f64)
                    };
                }
            }
        }
        if a > Fixed::from_int(THRESHOLD as i32) && acc_now <= THRESHOLD {
            slab.overflow += 1;
        }
        slab.acc[v] = if a < Fixed::from_int(SATURATED as i32) { round_fixed(a) as u16 } else { SATURATED };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::options::{Compounding, Fan, Interpolation};

    /// Inserts `frames` into a volume of `dims` cut into slabs at `cuts`, by runs or pixel by
    /// pixel; returns the voxels, accumulation and overflow count.
    fn reconstruct(
        opts: &Options,
        frames: &[(Vec<u8>, [f64; 16])],
        importance: &[u8],
        dims: [usize; 3],
        cuts: &[usize],
        runs: bool,
    ) -> (Vec<u8>, Vec<u16>, u64) {
        let (w, h) = (64usize, 48usize);
        let rows = PlusRows::new(opts, w, h);
        let plane = dims[0] * dims[1];
        let mut data = vec![0u8; plane * dims[2]];
        let mut acc = vec![0u16; plane * dims[2]];
        let mut overflow = 0;
        for (frame, m) in frames {
            let plan = PlusFrame::new(m, &rows, h, dims);
            let (mut d, mut a) = (&mut data[..], &mut acc[..]);
            let mut z = 0;
            for &cut in cuts.iter().chain([dims[2]].iter()) {
                let (d0, d1) = d.split_at_mut((cut - z) * plane);
                let (a0, a1) = a.split_at_mut((cut - z) * plane);
                let mut slab = Slab {
                    z0: z as i32,
                    z1: cut as i32,
                    nx: dims[0] as i32,
                    ny: dims[1] as i32,
                    comps: 1,
                    data: d0,
                    acc: a0,
                    sum: &mut [],
                    overflow: 0,
                };
                let imp = (opts.compounding == Compounding::Importance).then_some(importance);
                dispatch!(opts, insert_impl::<u8>(&mut slab, frame, imp, w, &plan, opts, dims[2] as i32, runs));
                overflow += slab.overflow;
                (d, a, z) = (d1, a1, cut);
            }
        }
        (data, acc, overflow)
    }

    #[test]
    fn runs_equal_the_per_pixel_loop() {
        let mut seed = 5u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        let dims = [21usize, 17, 15];
        // pixel -> voxel maps that cross the volume's edges, steep and shallow, with repeats so
        // that voxels pass PLUS's threshold
        let mut frames = Vec::new();
        for f in 0..12 {
            let t = f as f64 * 0.37;
            let m = [
                0.11 + 0.05 * t.sin(),
                0.03,
                0.0,
                -2.0 + t,
                0.02 * t.cos(),
                0.31,
                0.0,
                -1.5 + 0.5 * t,
                0.05,
                0.09 + 0.01 * t,
                0.0,
                1.3 + t,
                0.0,
                0.0,
                0.0,
                1.0,
            ];
            let frame: Vec<u8> = (0..64 * 48).map(|_| next() as u8).collect();
            for _ in 0..if f < 2 { 40 } else { 1 } {
                frames.push((frame.clone(), m));
            }
        }
        // positions on half voxels: fractions 0 and 1/2, so weights of exactly 0 and 1/8
        for (k, z) in [(0.5, 3.5), (0.25, 4.0)] {
            let frame: Vec<u8> = (0..64 * 48).map(|_| next() as u8).collect();
            frames.push((frame, [k, 0.0, 0.0, 0.5, 0.0, 0.5, 0.0, 0.5, 0.0, 0.0, 0.0, z, 0.0, 0.0, 0.0, 1.0]));
        }
        let importance: Vec<u8> = (0..64 * 48).map(|_| next() as u8 % 4 * 80).collect();
        let fan = Fan { origin: [32.0, 2.0], angles_deg: [-40.0, 35.0], radius_start: 6.0, radius_stop: 44.0 };
        let mut checked = 0;
        for interpolation in [Interpolation::Nearest, Interpolation::Linear] {
            for compounding in [Compounding::Mean, Compounding::Maximum, Compounding::Latest, Compounding::Importance] {
                for (fan, clip, reject) in
                    [(None, None, None), (Some(fan), Some([3.0, 2.0, 50.0, 40.0]), None), (None, None, Some(60.0))]
                {
                    let opts = Options {
                        interpolation,
                        compounding,
                        fan,
                        clip,
                        pixel_rejection: reject,
                        plus_compatible: true,
                        ..Options::default()
                    };
                    for cuts in [&[][..], &[6][..], &[1, 2, 9][..]] {
                        let by_runs = reconstruct(&opts, &frames, &importance, dims, cuts, true);
                        let by_pixels = reconstruct(&opts, &frames, &importance, dims, cuts, false);
                        assert!(by_pixels.1.iter().any(|&a| a != 0), "the frames must reach the volume");
                        assert_eq!(
                            by_runs,
                            by_pixels,
                            "{interpolation:?} {compounding:?} fan {} reject {reject:?} cuts {cuts:?}",
                            fan.is_some()
                        );
                        checked += (by_pixels.2 > 0) as usize;
                    }
                }
            }
        }
        assert!(checked > 0, "some case must pass PLUS's threshold");
    }
}
