//! Nearest-neighbour insertion of one row segment of a single-component frame, in passes
//! without data-dependent branches.
//!
//! A row of pixels is a straight line through the volume, and several consecutive pixels fall
//! in each voxel (about six at PLUS's usual 0.5 mm voxels and 0.08 mm pixels). The voxel
//! changes at unpredictable pixels, so a loop that tests "same voxel as before?" mispredicts
//! once per voxel. Here the segment is processed in three passes instead:
//!
//! 1. the voxel offset of every pixel (`voxel_offsets`, straight-line arithmetic that the
//!    compiler vectorises);
//! 2. one pass that folds consecutive pixels with the same offset into a run record (sum,
//!    maximum or last value, and total weight), writing a record at every pixel and advancing
//!    the write position only where a run ends, so it never branches on the data;
//! 3. one read-modify-write of the volume per run.
//!
//! The arithmetic is that of the per-pixel loop it replaces: the same rounding of positions,
//! and run sums that are exact integers for integer pixels (so their order cannot matter) and
//! are added in pixel order for float pixels.

use super::options::mode::{IMPORTANCE, LATEST, MAXIMUM, MEAN};
use super::pixel::Pixel;
use super::slab::{Segment, Slab};

pub use super::run_value::RunValue;

/// One run: the voxel (offset in the slab), the total weight of its pixels (0 when every
/// pixel was rejected) and their sum, maximum or last value.
#[derive(Clone, Copy, Default)]
struct Record<A> {
    voxel: u32,
    weight: u32,
    value: A,
}

/// Buffers reused across the rows of a frame.
pub struct Scratch<T: Pixel> {
    offsets: Vec<u32>,
    records: Vec<Record<T::Run>>,
    /// first pixel of each run, then the segment length
    starts: Vec<u32>,
    /// prefix sums of weighted values and of weights
    sums: Vec<T::Run>,
    weights: Vec<u32>,
    /// prefix sums of 8-bit pixels (the AVX-512 pass)
    sums8: Vec<i32>,
}

impl<T: Pixel> Scratch<T> {
    pub fn new(width: usize) -> Self {
        Scratch {
            offsets: vec![0; width],
            records: vec![Record::default(); width + 1],
            // room for a whole vector of starts past the last one
            starts: vec![0; width + 17],
            sums: vec![T::Run::default(); width + 1],
            weights: vec![0; width + 1],
            sums8: vec![0; width + 1],
        }
    }
}

/// Writes the first pixel of every run of equal offsets to `starts`, then the number of
/// pixels; returns the number of runs.
#[inline(always)]
pub(super) fn run_starts(offsets: &[u32], starts: &mut [u32]) -> usize {
    let starts = &mut starts[..offsets.len() + 1];
    let mut prev = offsets[0] ^ 1;
    let mut n = 0usize;
    for (k, &o) in offsets.iter().enumerate() {
        starts[n.min(k)] = k as u32;
        n += (o != prev) as usize;
        prev = o;
    }
    starts[n.min(offsets.len())] = offsets.len() as u32;
    n
}

/// `run_starts`, with AVX-512 where the CPU has it: the offsets are compared with their
/// predecessors 16 at a time and the lane numbers where they differ are compressed out.
pub(super) fn run_starts_fast(offsets: &[u32], starts: &mut [u32]) -> usize {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512f() && starts.len() >= offsets.len() + 17 {
        // SAFETY: the CPU supports AVX-512F (checked just above), and `starts` has the room
        return unsafe { run_starts_avx512(offsets, starts) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() && !offsets.is_empty() {
        // SAFETY: the CPU supports AVX2 (checked just above)
        return unsafe { run_starts_avx2(offsets, starts, |_| {}) };
    }
    run_starts(offsets, starts)
}

/// `run_starts` with AVX2: the offsets compared with their predecessors eight at a time, the
/// lane numbers where they differ taken from the comparison's bit mask; `chunk(k)` is called
/// for every chunk of eight beginning at `k` (after its starts are written), then the rest
/// goes one by one.
///
/// # Safety
/// The CPU must support AVX2; `offsets` must not be empty.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn run_starts_avx2(offsets: &[u32], starts: &mut [u32], mut chunk: impl FnMut(usize)) -> usize {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let len = offsets.len();
        let starts = &mut starts[..len + 1];
        // the first pixel begins a run
        starts[0] = 0;
        let (mut n, mut k) = (1usize, 1usize);
        while k + 8 <= len {
            // SAFETY: 1 <= k and k + 8 <= len bound both loads
            let cur = _mm256_loadu_si256(offsets.as_ptr().add(k) as *const __m256i);
            let before = _mm256_loadu_si256(offsets.as_ptr().add(k - 1) as *const __m256i);
            let mut differ = !(_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(cur, before))) as u32) & 0xff;
            while differ != 0 {
                starts[n] = (k + differ.trailing_zeros() as usize) as u32;
                n += 1;
                differ &= differ - 1;
            }
            chunk(k);
            k += 8;
        }
        for k in k..len {
            if offsets[k] != offsets[k - 1] {
                starts[n] = k as u32;
                n += 1;
            }
        }
        starts[n] = len as u32;
        n
    }
}

/// Stores the lane numbers (plus `k`) of the 16 offsets `cur` that differ from their
/// predecessors (`prev` holds the 16 before) at `starts[n..]`; returns the new count.
///
/// # Safety
/// The CPU must support AVX-512F; `starts` must have 16 values of room past `n`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn compress_starts(
    cur: std::arch::x86_64::__m512i,
    prev: std::arch::x86_64::__m512i,
    k: usize,
    starts: &mut [u32],
    n: usize,
) -> usize {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let lanes = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let changed = _mm512_cmpneq_epi32_mask(cur, _mm512_alignr_epi32::<15>(cur, prev));
        let index = _mm512_add_epi32(lanes, _mm512_set1_epi32(k as i32));
        debug_assert!(starts.len() >= n + 16);
        // SAFETY: the caller guarantees 16 values of room past n
        _mm512_storeu_si512(starts.as_mut_ptr().add(n) as *mut _, _mm512_maskz_compress_epi32(changed, index));
        n + changed.count_ones() as usize
    }
}

/// # Safety
/// The CPU must support AVX-512F; `starts` must hold `offsets.len() + 17` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn run_starts_avx512(offsets: &[u32], starts: &mut [u32]) -> usize {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let len = offsets.len();
        assert!(starts.len() >= len + 17);
        let mut prev = _mm512_set1_epi32((offsets[0] ^ 1) as i32);
        let mut n = 0usize;
        let mut k = 0usize;
        while k + 16 <= len {
            // SAFETY: k + 16 <= len bounds the load; `starts` has 16 spare values past n <= k
            let cur = _mm512_loadu_si512(offsets.as_ptr().add(k) as *const _);
            n = compress_starts(cur, prev, k, starts, n);
            prev = cur;
            k += 16;
        }
        let mut prev = if k == 0 { offsets[0] ^ 1 } else { offsets[k - 1] };
        for (k, &o) in offsets.iter().enumerate().skip(k) {
            if o != prev {
                starts[n] = k as u32;
                n += 1;
            }
            prev = o;
        }
        starts[n] = len as u32;
        n
    }
}

/// Run starts (as `run_starts`) and prefix sums of the values, in one pass, for pixels that
/// all enter with weight 1 (exact: integer pixels only).
#[inline(always)]
fn unit_runs<T: Pixel>(offsets: &[u32], pixels: &[T], starts: &mut [u32], sums: &mut [T::Run]) -> usize {
    let len = offsets.len();
    let (starts, sums) = (&mut starts[..len + 1], &mut sums[..len + 1]);
    let mut prev = offsets[0] ^ 1;
    let (mut n, mut s) = (0usize, T::Run::default());
    sums[0] = s;
    for (k, (&o, px)) in offsets.iter().zip(pixels).enumerate() {
        starts[n.min(k)] = k as u32;
        n += (o != prev) as usize;
        prev = o;
        s = s.plus(px.to_run());
        sums[k + 1] = s;
    }
    starts[n.min(len)] = len as u32;
    n
}

/// `unit_runs` for 8-bit pixels with AVX-512, 16 pixels at a time: run starts by comparing
/// each offset with the previous one and compressing the lane numbers where they differ,
/// prefix sums by four shifted additions within the vector plus the running total. The sums
/// are exact 32-bit integers (at most 255 per pixel; rows are below 2^23 pixels here).
///
/// # Safety
/// The CPU must support AVX-512F; `starts` must hold `offsets.len() + 17` values and `sums`
/// `offsets.len() + 1`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn unit_runs_u8_avx512(offsets: &[u32], pixels: &[u8], starts: &mut [u32], sums: &mut [i32]) -> usize {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let len = offsets.len().min(pixels.len());
        assert!(starts.len() >= len + 17 && sums.len() > len);
        let (zero, last) = (_mm512_setzero_si512(), _mm512_set1_epi32(15));
        let mut prev = _mm512_set1_epi32((offsets[0] ^ 1) as i32);
        let mut total = zero;
        let mut n = 0usize;
        sums[0] = 0;
        let mut k = 0usize;
        while k + 16 <= len {
            // SAFETY: k + 16 <= len bounds every 16-lane load; `starts` has 16 spare values past
            // n <= k, and `sums` holds k + 16 + 1 values
            let cur = _mm512_loadu_si512(offsets.as_ptr().add(k) as *const _);
            n = compress_starts(cur, prev, k, starts, n);
            prev = cur;
            let mut x = _mm512_cvtepu8_epi32(_mm_loadu_si128(pixels.as_ptr().add(k) as *const __m128i));
            x = _mm512_add_epi32(x, _mm512_alignr_epi32::<15>(x, zero));
            x = _mm512_add_epi32(x, _mm512_alignr_epi32::<14>(x, zero));
            x = _mm512_add_epi32(x, _mm512_alignr_epi32::<12>(x, zero));
            x = _mm512_add_epi32(x, _mm512_alignr_epi32::<8>(x, zero));
            x = _mm512_add_epi32(x, total);
            _mm512_storeu_si512(sums.as_mut_ptr().add(k + 1) as *mut _, x);
            total = _mm512_permutexvar_epi32(last, x);
            k += 16;
        }
        let mut prev = if k == 0 { offsets[0] ^ 1 } else { offsets[k - 1] };
        let mut s = sums[k];
        for k in k..len {
            if offsets[k] != prev {
                starts[n] = k as u32;
                n += 1;
            }
            prev = offsets[k];
            s += pixels[k] as i32;
            sums[k + 1] = s;
        }
        starts[n] = len as u32;
        n
    }
}

/// `unit_runs` for 8-bit pixels with AVX2: run starts as `run_starts_avx2`, prefix sums eight
/// pixels at a time (two shifted additions within each 128-bit half, the low half's total
/// carried into the high half, plus the running total). Exact 32-bit integers, as with AVX-512.
///
/// # Safety
/// The CPU must support AVX2; `offsets` must not be empty; `sums` must hold `offsets.len() + 1`
/// values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn unit_runs_u8_avx2(offsets: &[u32], pixels: &[u8], starts: &mut [u32], sums: &mut [i32]) -> usize {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let len = offsets.len().min(pixels.len());
        let offsets = &offsets[..len];
        let sums = &mut sums[..len + 1];
        sums[0] = 0;
        sums[1] = pixels[0] as i32;
        let sp = sums.as_mut_ptr();
        let mut total = _mm256_set1_epi32(pixels[0] as i32);
        let (zero, low_last, last) =
            (_mm256_setzero_si256(), _mm256_setr_epi32(0, 0, 0, 0, 3, 3, 3, 3), _mm256_set1_epi32(7));
        let mut done = 1usize;
        let n = run_starts_avx2(offsets, starts, |k| {
            // SAFETY: k + 8 <= len bounds the 8-byte load and the store at k + 1..k + 9
            let mut x = _mm256_cvtepu8_epi32(_mm_loadl_epi64(pixels.as_ptr().add(k) as *const __m128i));
            x = _mm256_add_epi32(x, _mm256_slli_si256::<4>(x));
            x = _mm256_add_epi32(x, _mm256_slli_si256::<8>(x));
            x = _mm256_add_epi32(x, _mm256_blend_epi32::<0xf0>(zero, _mm256_permutevar8x32_epi32(x, low_last)));
            x = _mm256_add_epi32(x, total);
            _mm256_storeu_si256(sp.add(k + 1) as *mut __m256i, x);
            total = _mm256_permutevar8x32_epi32(x, last);
            done = k + 8;
        });
        let mut s = sums[done];
        for k in done..len {
            s += pixels[k] as i32;
            sums[k + 1] = s;
        }
        n
    }
}

/// Which vector run pass applies to a row of `len` pixels of type T: 8-bit pixels in a non-empty
/// row short enough for 32-bit sums, on a CPU with AVX-512F (`Some(true)`) or AVX2
/// (`Some(false)`); None otherwise.
fn vector_runs<T: Pixel>(len: usize) -> Option<bool> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::any::TypeId::of::<T>() != std::any::TypeId::of::<u8>() || len == 0 || len >= (1 << 23) {
            return None;
        }
        if crate::simd::avx512f() {
            return Some(true);
        }
        crate::simd::avx2().then_some(false)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = len;
        None
    }
}

/// Prefix sums of `weight * value` and of the weights (exact: integer pixels only).
#[inline(always)]
fn prefix_sums<T: Pixel>(pixels: &[T], sums: &mut [T::Run], weights: &mut [u32], weight: impl Fn(usize) -> u32) {
    let (sums, weights) = (&mut sums[..pixels.len() + 1], &mut weights[..pixels.len() + 1]);
    let (mut s, mut w) = (T::Run::default(), 0u32);
    sums[0] = s;
    weights[0] = w;
    for (k, px) in pixels.iter().enumerate() {
        let wk = weight(k);
        s = s.plus(px.to_run().weighted(wk));
        w += wk;
        sums[k + 1] = s;
        weights[k + 1] = w;
    }
}

/// Whether the offsets of a slab fit the 32-bit run records.
pub fn fits(slab: &Slab<'_, impl Pixel, f32>) -> bool {
    slab.acc.len() <= u32::MAX as usize
}

/// Slab offsets of pixels `a..a + out.len()` of the row whose voxel position is
/// `base + step * u` (per axis). The caller guarantees (by `exact_span`) that every pixel of
/// the range lands inside the slab, so truncation is the floor of a value in range.
#[inline(always)]
fn voxel_offsets_body(base: &[f64; 3], step: [f64; 3], a: i32, z0: i32, nx: i32, ny: i32, out: &mut [u32]) {
    for (k, o) in out.iter_mut().enumerate() {
        let u = (a + k as i32) as f64;
        // the very expressions of the per-pixel loop (`q_at`): round half up
        let qx = (base[0] + step[0] * u) + 0.5;
        let qy = (base[1] + step[1] * u) + 0.5;
        let qz = (base[2] + step[2] * u) + 0.5;
        // SAFETY: every q lies in [0, dim) (guaranteed by the caller), so it fits an i32
        let (x, y, z): (i32, i32, i32) =
            unsafe { (qx.to_int_unchecked(), qy.to_int_unchecked(), qz.to_int_unchecked()) };
        *o = (((z - z0) * ny + y) * nx + x) as u32;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn voxel_offsets_avx2(base: &[f64; 3], step: [f64; 3], a: i32, z0: i32, nx: i32, ny: i32, out: &mut [u32]) {
    voxel_offsets_body(base, step, a, z0, nx, ny, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn voxel_offsets_avx512(base: &[f64; 3], step: [f64; 3], a: i32, z0: i32, nx: i32, ny: i32, out: &mut [u32]) {
    voxel_offsets_body(base, step, a, z0, nx, ny, out)
}

fn voxel_offsets(base: &[f64; 3], step: [f64; 3], a: i32, z0: i32, nx: i32, ny: i32, out: &mut [u32]) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx512f() {
        // SAFETY: the CPU supports AVX-512F (checked just above)
        return unsafe { voxel_offsets_avx512(base, step, a, z0, nx, ny, out) };
    }
    #[cfg(target_arch = "x86_64")]
    if crate::simd::avx2() {
        // SAFETY: the CPU supports AVX2 (checked just above)
        return unsafe { voxel_offsets_avx2(base, step, a, z0, nx, ny, out) };
    }
    voxel_offsets_body(base, step, a, z0, nx, ny, out)
}

/// Folds the pixels into runs of equal offset; returns the number of records.
#[inline(always)]
fn fold_runs<T: Pixel, const MODE: u8>(
    pixels: &[T],
    offsets: &[u32],
    records: &mut [Record<T::Run>],
    weight: impl Fn(usize) -> u32,
) -> usize {
    let records = &mut records[..offsets.len() + 1];
    let mut current = offsets[0];
    let mut value = T::Run::default();
    let mut total = 0u32;
    let mut n = 0usize;
    for (k, (&offset, &px)) in offsets.iter().zip(pixels).enumerate() {
        let new = offset != current;
        // written at every pixel, kept only where a run ends
        records[n.min(k)] = Record { voxel: current, weight: total, value };
        n += new as usize;
        let (prev, prev_total) = if new { (T::Run::default(), 0) } else { (value, total) };
        let w = weight(k);
        let v = px.to_run();
        value = match MODE {
            MEAN | IMPORTANCE => prev.plus(v.weighted(w)),
            MAXIMUM => {
                if w != 0 && (prev_total == 0 || prev < v) {
                    v
                } else {
                    prev
                }
            }
            _ => {
                if w != 0 {
                    v
                } else {
                    prev
                }
            }
        };
        total = prev_total + w;
        current = offset;
    }
    let last = n.min(offsets.len());
    records[last] = Record { voxel: current, weight: total, value };
    last + 1
}

/// Inserts the pixels of `seg` (every one inside the slab).
pub fn insert_segment<T: Pixel, const MODE: u8>(
    slab: &mut Slab<'_, T, f32>,
    seg: &Segment<'_, T>,
    scratch: &mut Scratch<T>,
) {
    let Segment { line, importance, base, step, a, b, reject } = *seg;
    let base = &base;
    let (s, e) = (a as usize, b as usize + 1);
    let pixels = &line[s..e];
    let offsets = &mut scratch.offsets[..e - s];
    voxel_offsets(base, step, a, slab.z0, slab.nx, slab.ny, offsets);
    let offsets = &scratch.offsets[..e - s];
    let unit = MODE != IMPORTANCE && reject.is_none();
    if (MODE == MEAN || MODE == IMPORTANCE) && !T::IS_FLOAT || MODE == LATEST && unit {
        // integer sums from prefix sums (exact), the latest value from the run's last pixel
        #[cfg(target_arch = "x86_64")]
        if let Some(avx512) = vector_runs::<T>(pixels.len()).filter(|_| unit) {
            // SAFETY: T is u8 (checked), so the cast views the same bytes; the CPU has AVX-512F
            // or AVX2 (checked), the row is not empty and the scratch buffers are sized for it
            let bytes = unsafe { std::slice::from_raw_parts(pixels.as_ptr() as *const u8, pixels.len()) };
            let runs = if MODE == LATEST {
                // the latest value needs the runs' ends alone, no sums
                run_starts_fast(offsets, &mut scratch.starts)
            } else if avx512 {
                unsafe { unit_runs_u8_avx512(offsets, bytes, &mut scratch.starts, &mut scratch.sums8) }
            } else {
                unsafe { unit_runs_u8_avx2(offsets, bytes, &mut scratch.starts, &mut scratch.sums8) }
            };
            let starts = &scratch.starts[..runs + 1];
            let sums8 = &scratch.sums8[..pixels.len() + 1];
            let (data, sum, acc) = (&mut *slab.data, &mut *slab.sum, &mut *slab.acc);
            debug_assert!(offsets.iter().all(|&o| (o as usize) < acc.len()
                && (o as usize) < data.len()
                && (MODE == LATEST || (o as usize) < sum.len())));
            for j in 0..runs {
                // SAFETY: the starts increase from 0 to the segment's length (`run_starts_fast`,
                // `unit_runs_u8_*`), so p < q <= len indexes the offsets, the pixels and the
                // prefix sums (len + 1 of them); every offset lies in the slab (the caller's
                // `exact_span` keeps every pixel inside it; checked above in debug builds)
                unsafe {
                    let (p, q) = (*starts.get_unchecked(j) as usize, *starts.get_unchecked(j + 1) as usize);
                    let v = *offsets.get_unchecked(p) as usize;
                    if MODE == LATEST {
                        *data.get_unchecked_mut(v) = *pixels.get_unchecked(q - 1);
                    } else {
                        // an exact integer below 2^24, so the same f32 as through i64 and f64
                        *sum.get_unchecked_mut(v) += (*sums8.get_unchecked(q) - *sums8.get_unchecked(p)) as f32;
                    }
                    *acc.get_unchecked_mut(v) += (q - p) as f32;
                }
            }
            return;
        }
        if MODE != LATEST && unit {
            let runs = unit_runs(offsets, pixels, &mut scratch.starts, &mut scratch.sums);
            let starts = &scratch.starts[..runs + 1];
            for j in 0..runs {
                let (p, q) = (starts[j] as usize, starts[j + 1] as usize);
                let v = offsets[p] as usize;
                slab.sum[v] += scratch.sums[q].minus(scratch.sums[p]).to_f64() as f32;
                slab.acc[v] += (q - p) as f32;
            }
            return;
        }
        let runs = run_starts(offsets, &mut scratch.starts);
        if MODE != LATEST {
            match (MODE == IMPORTANCE, reject) {
                (false, None) => prefix_sums::<T>(pixels, &mut scratch.sums, &mut scratch.weights, |_| 1),
                (false, Some(t)) => prefix_sums::<T>(pixels, &mut scratch.sums, &mut scratch.weights, |k| {
                    (pixels[k].to_f64() >= t) as u32
                }),
                (true, None) => {
                    let imp = &importance.expect("IMPORTANCE has a mask")[s..e];
                    prefix_sums::<T>(pixels, &mut scratch.sums, &mut scratch.weights, |k| imp[k] as u32)
                }
                (true, Some(t)) => {
                    let imp = &importance.expect("IMPORTANCE has a mask")[s..e];
                    prefix_sums::<T>(pixels, &mut scratch.sums, &mut scratch.weights, |k| {
                        if pixels[k].to_f64() >= t {
                            imp[k] as u32
                        } else {
                            0
                        }
                    })
                }
            }
        }
        let starts = &scratch.starts[..runs + 1];
        for j in 0..runs {
            let (p, q) = (starts[j] as usize, starts[j + 1] as usize);
            let v = offsets[p] as usize;
            if MODE == LATEST {
                slab.data[v] = pixels[q - 1];
                slab.acc[v] += (q - p) as f32;
                continue;
            }
            let w = scratch.weights[q] - scratch.weights[p];
            if w == 0 {
                continue;
            }
            let sum = scratch.sums[q].minus(scratch.sums[p]).to_f64();
            slab.sum[v] += sum as f32;
            slab.acc[v] += w as f32;
        }
        return;
    }
    let records = &mut scratch.records;
    let n = match (MODE == IMPORTANCE, reject) {
        (false, None) => fold_runs::<T, MODE>(pixels, offsets, records, |_| 1),
        (false, Some(t)) => fold_runs::<T, MODE>(pixels, offsets, records, |k| (pixels[k].to_f64() >= t) as u32),
        (true, None) => {
            let imp = &importance.expect("IMPORTANCE has a mask")[s..e];
            fold_runs::<T, MODE>(pixels, offsets, records, |k| imp[k] as u32)
        }
        (true, Some(t)) => {
            let imp = &importance.expect("IMPORTANCE has a mask")[s..e];
            fold_runs::<T, MODE>(pixels, offsets, records, |k| if pixels[k].to_f64() >= t { imp[k] as u32 } else { 0 })
        }
    };
    for r in &scratch.records[..n] {
        if r.weight == 0 {
            continue;
        }
        let v = r.voxel as usize;
        match MODE {
            MEAN | IMPORTANCE => slab.sum[v] += r.value.to_f64() as f32,
            MAXIMUM => {
                if slab.acc[v] == 0.0 || slab.data[v].to_f64() < r.value.to_f64() {
                    slab.data[v] = T::from_f64_trunc(r.value.to_f64());
                }
            }
            _ => slab.data[v] = T::from_f64_trunc(r.value.to_f64()),
        }
        slab.acc[v] += r.weight as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    /// Rows of `len` pixels: runs of random lengths (1 to `longest`) of increasing offsets, and
    /// random pixel values.
    fn random_row(seed: u64, len: usize, longest: u32) -> (Vec<u32>, Vec<u8>) {
        let mut seed = seed;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        let mut offsets = Vec::with_capacity(len);
        let mut o = next() % 1000;
        while offsets.len() < len {
            o += 1 + next() % 3;
            for _ in 0..1 + next() % longest {
                offsets.push(o);
            }
        }
        offsets.truncate(len);
        let pixels = (0..len).map(|_| next() as u8).collect();
        (offsets, pixels)
    }

    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    /// Checks a vector run pass (`unit_runs_u8_*`) and run-start pass against the scalar ones
    /// on rows of many lengths and run lengths.
    fn same_runs(
        runs: impl Fn(&[u32], &[u8], &mut [u32], &mut [i32]) -> usize,
        starts: impl Fn(&[u32], &mut [u32]) -> usize,
    ) {
        for (i, len) in [1usize, 2, 7, 8, 9, 15, 16, 17, 31, 32, 33, 100, 820].into_iter().enumerate() {
            for longest in [1u32, 3, 8, 20] {
                let (offsets, pixels) = random_row(3 + i as u64 * 31 + longest as u64, len, longest);
                let (mut s1, mut p1) = (vec![0u32; len + 17], vec![0i64; len + 1]);
                let n1 = unit_runs::<u8>(&offsets, &pixels, &mut s1, &mut p1);
                let (mut s2, mut p2) = (vec![7u32; len + 17], vec![7i32; len + 1]);
                let n2 = runs(&offsets, &pixels, &mut s2, &mut p2);
                assert_eq!(n1, n2, "len {len}");
                assert_eq!(&s1[..=n1], &s2[..=n2], "len {len}");
                assert_eq!(p1, p2.iter().map(|&v| v as i64).collect::<Vec<_>>(), "len {len}");
                let mut s3 = vec![9u32; len + 17];
                let n3 = starts(&offsets, &mut s3);
                assert_eq!(&s1[..=n1], &s3[..=n3], "len {len}");
            }
        }
    }

    #[test]
    fn the_avx512_run_pass_equals_the_scalar_one() {
        #[cfg(target_arch = "x86_64")]
        {
            if !crate::simd::avx512f() {
                eprintln!("no AVX-512F on this CPU: only the scalar pass runs here");
                return;
            }
            // SAFETY: AVX-512F is present (checked above) and the buffers are sized
            same_runs(|o, p, s, q| unsafe { unit_runs_u8_avx512(o, p, s, q) }, run_starts_fast);
        }
    }

    #[test]
    fn the_avx2_run_passes_equal_the_scalar_ones() {
        #[cfg(target_arch = "x86_64")]
        {
            if !crate::simd::avx2() {
                eprintln!("no AVX2 on this CPU: only the scalar pass runs here");
                return;
            }
            // SAFETY: AVX2 is present (checked above), the rows are not empty and the buffers are sized
            same_runs(
                |o, p, s, q| unsafe { unit_runs_u8_avx2(o, p, s, q) },
                |o, s| unsafe { run_starts_avx2(o, s, |_| {}) },
            );
        }
    }
}
