//! PLUS's nearest-neighbour MEAN for 8-bit frames, sixteen voxels at a time (AVX-512), or
//! eight (AVX2; the same steps with vector masks, the same bits).
//!
//! Each pixel of a run (consecutive pixels in one voxel) updates the voxel as PLUS does,
//! `out = (in + out k) / (k + 1)` in integers after `k` earlier hits, so the pixels of a run
//! form a chain that cannot be shortened. Sixteen runs, each in its own voxel, are followed at
//! once here, one lane each: lane r takes pixel j of its run at step j. The quotient is taken
//! in f32, which is exact here: `n < 2^16` and `d <= 255`, so `n / d` is either an integer
//! (computed exactly) or at least `1 / d >= 1/255` below the next one, more than f32's
//! rounding error of at most 2^-9 near 2^16, and truncating the rounded quotient gives
//! `floor(n / d)` (tested exhaustively).
//!
//! Lanes whose voxel would pass PLUS's averaging threshold within the run go through the
//! per-pixel update instead. The runs of one call must be in distinct voxels (the caller
//! checks; a row is a straight line, so it leaves each voxel for good).

/// Runs of one row segment: voxel offset in the slab, first pixel in the segment, length.
pub struct Runs {
    pub voxel: Vec<u32>,
    pub start: Vec<u32>,
    pub len: Vec<u32>,
    /// the segment's pixels widened to 32 bits (gathered by lane)
    pub wide: Vec<u32>,
}

impl Runs {
    pub fn new(width: usize) -> Self {
        // room for a whole vector past the last run
        Runs { voxel: vec![0; width + 16], start: vec![0; width + 16], len: vec![0; width + 16], wide: vec![0; width] }
    }
}

/// Whether this CPU runs [`mean_runs_u8`] (at the SIMD level allowed).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        crate::simd::avx512f() || crate::simd::avx2()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The runs of a segment from its pixels' voxel offsets and its run starts (`n` runs, then
/// the segment length), when no run is skipped (offset `skip`); None otherwise. Without
/// skipped pixels consecutive runs differ in voxel, and a straight row never comes back to a
/// voxel it left, so the runs are in distinct voxels.
///
/// # Safety
/// The CPU must support AVX-512F or AVX2 ([`available`]); `starts` must hold `n + 1` starts
/// within `offsets` (and the length), and the buffers of `runs` room for `n + 16` values.
#[cfg(target_arch = "x86_64")]
pub unsafe fn compact_runs(offsets: &[u32], starts: &[u32], n: usize, skip: u32, runs: &mut Runs) -> Option<usize> {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        if crate::simd::avx512f() {
            compact_runs_avx512(offsets, starts, n, skip, runs)
        } else {
            compact_runs_avx2(offsets, starts, n, skip, runs)
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn compact_runs_avx512(offsets: &[u32], starts: &[u32], n: usize, skip: u32, runs: &mut Runs) -> Option<usize> {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        assert!(
            starts.len() > n && runs.voxel.len() >= n + 16 && runs.start.len() >= n + 16 && runs.len.len() >= n + 16
        );
        let skip = _mm512_set1_epi32(skip as i32);
        let mut r = 0;
        while r < n {
            let live: __mmask16 = if n - r >= 16 { u16::MAX } else { (1u16 << (n - r)) - 1 };
            // SAFETY: masked lanes are not read; starts[r..=n] are in bounds and below
            // offsets.len() except starts[n], which is only read as an end
            let st = _mm512_maskz_loadu_epi32(live, starts.as_ptr().add(r) as *const i32);
            let en = _mm512_maskz_loadu_epi32(live, starts.as_ptr().add(r + 1) as *const i32);
            let v = _mm512_mask_i32gather_epi32::<4>(skip, live, st, offsets.as_ptr() as *const i32);
            if _mm512_mask_cmpeq_epi32_mask(live, v, skip) != 0 {
                return None;
            }
            _mm512_storeu_si512(runs.voxel.as_mut_ptr().add(r) as *mut _, v);
            _mm512_storeu_si512(runs.start.as_mut_ptr().add(r) as *mut _, st);
            _mm512_storeu_si512(runs.len.as_mut_ptr().add(r) as *mut _, _mm512_sub_epi32(en, st));
            r += 16;
        }
        Some(n)
    }
}

/// Vectors of runs followed together (their chains overlap in the pipeline).
const GROUPS: usize = 4;

/// Applies the first `m` runs of `runs` (voxels of `data` / `acc`, pixels of `pixels`) in
/// PLUS's MEAN arithmetic; `scalar` is the per-pixel update of one voxel by one pixel, used
/// where the lanes do not apply. Returns the voxels whose accumulation passed the threshold.
///
/// # Safety
/// The CPU must support AVX-512F or AVX2 ([`available`]); every run must lie inside `pixels`,
/// every voxel inside `data` and `acc`, and no two runs may share a voxel.
#[cfg(target_arch = "x86_64")]
pub unsafe fn mean_runs_u8(
    data: &mut [u8],
    acc: &mut [u16],
    pixels: &[u8],
    runs: &mut Runs,
    m: usize,
    scalar: impl FnMut(&mut u8, &mut u16, u8, &mut u64),
) -> u64 {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        if crate::simd::avx512f() {
            mean_runs_u8_avx512(data, acc, pixels, runs, m, scalar)
        } else {
            mean_runs_u8_avx2(data, acc, pixels, runs, m, scalar)
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn mean_runs_u8_avx512(
    data: &mut [u8],
    acc: &mut [u16],
    pixels: &[u8],
    runs: &mut Runs,
    m: usize,
    mut scalar: impl FnMut(&mut u8, &mut u16, u8, &mut u64),
) -> u64 {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        const THRESHOLD: u16 = 65279;
        let mut overflow = 0u64;
        for (w, &p) in runs.wide.iter_mut().zip(pixels) {
            *w = p as u32;
        }
        let one = _mm512_set1_epi32(1);
        let block = 16 * GROUPS;
        let mut g0 = 0;
        while g0 < m {
            let lanes = (m - g0).min(block);
            let (mut o, mut k) = ([0u32; 16 * GROUPS], [0u32; 16 * GROUPS]);
            for r in 0..lanes {
                let vx = runs.voxel[g0 + r] as usize;
                o[r] = data[vx] as u32;
                k[r] = acc[vx] as u32;
            }
            let mut ov = [_mm512_setzero_si512(); GROUPS];
            let mut kv = ov;
            let (mut s, mut l) = (ov, ov);
            let mut simple = [0u16; GROUPS];
            let mut longest = 0;
            for q in 0..GROUPS {
                let live = (lanes.saturating_sub(16 * q)).min(16);
                let live: __mmask16 = if live == 16 { u16::MAX } else { (1u16 << live) - 1 };
                // SAFETY: lanes past `m` are masked off
                s[q] = _mm512_maskz_loadu_epi32(live, runs.start.as_ptr().add(g0 + 16 * q) as *const i32);
                l[q] = _mm512_maskz_loadu_epi32(live, runs.len.as_ptr().add(g0 + 16 * q) as *const i32);
                ov[q] = _mm512_loadu_si512(o.as_ptr().add(16 * q) as *const _);
                let a = _mm512_loadu_si512(k.as_ptr().add(16 * q) as *const _);
                kv[q] = _mm512_srli_epi32::<8>(a);
                // every step stays at or below the threshold: k + len <= 255 hits in the end
                simple[q] = _mm512_mask_cmple_epu32_mask(live, a, _mm512_set1_epi32(THRESHOLD as i32))
                    & _mm512_testn_epi32_mask(a, _mm512_set1_epi32(0xff))
                    & _mm512_cmple_epu32_mask(_mm512_add_epi32(kv[q], l[q]), _mm512_set1_epi32(255));
                longest = longest.max(_mm512_mask_reduce_max_epu32(simple[q], l[q]));
            }
            for j in 0..longest {
                let jv = _mm512_set1_epi32(j as i32);
                for q in 0..GROUPS {
                    let act = _mm512_mask_cmpgt_epu32_mask(simple[q], l[q], jv);
                    let idx = _mm512_add_epi32(s[q], jv);
                    let inp = _mm512_mask_i32gather_epi32::<4>(
                        _mm512_setzero_si512(),
                        act,
                        idx,
                        runs.wide.as_ptr() as *const i32,
                    );
                    let n = _mm512_add_epi32(inp, _mm512_mullo_epi32(ov[q], kv[q]));
                    let d = _mm512_add_epi32(kv[q], one);
                    let quot = _mm512_cvttps_epi32(_mm512_div_ps(_mm512_cvtepi32_ps(n), _mm512_cvtepi32_ps(d)));
                    ov[q] = _mm512_mask_mov_epi32(ov[q], act, quot);
                    kv[q] = _mm512_mask_add_epi32(kv[q], act, kv[q], one);
                }
            }
            for q in 0..GROUPS {
                _mm512_storeu_si512(o.as_mut_ptr().add(16 * q) as *mut _, ov[q]);
                _mm512_storeu_si512(k.as_mut_ptr().add(16 * q) as *mut _, kv[q]);
            }
            let followed = |r: usize| simple[r / 16] & (1 << (r % 16)) != 0;
            overflow += write_back(data, acc, pixels, runs, g0, lanes, &o, &k, followed, &mut scalar);
            g0 += lanes;
        }
        overflow
    }
}

/// Writes a block's lanes back to their voxels: a lane that followed its run (`followed`) from
/// its value and count, any other by the per-pixel update over its run. Returns the voxels
/// whose accumulation passed the threshold.
#[allow(clippy::too_many_arguments)]
fn write_back(
    data: &mut [u8],
    acc: &mut [u16],
    pixels: &[u8],
    runs: &Runs,
    g0: usize,
    lanes: usize,
    o: &[u32],
    k: &[u32],
    followed: impl Fn(usize) -> bool,
    scalar: &mut impl FnMut(&mut u8, &mut u16, u8, &mut u64),
) -> u64 {
    let mut overflow = 0;
    for r in 0..lanes {
        let vx = runs.voxel[g0 + r] as usize;
        if followed(r) {
            data[vx] = o[r] as u8;
            acc[vx] = (k[r] << 8) as u16;
            overflow += (k[r] == 255) as u64;
        } else {
            let (start, len) = (runs.start[g0 + r] as usize, runs.len[g0 + r] as usize);
            let (mut out, mut a) = (data[vx], acc[vx]);
            for &p in &pixels[start..start + len] {
                scalar(&mut out, &mut a, p, &mut overflow);
            }
            data[vx] = out;
            acc[vx] = a;
        }
    }
    overflow
}

/// [`compact_runs_avx512`] eight runs at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn compact_runs_avx2(offsets: &[u32], starts: &[u32], n: usize, skip: u32, runs: &mut Runs) -> Option<usize> {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        assert!(
            starts.len() > n && runs.voxel.len() >= n + 16 && runs.start.len() >= n + 16 && runs.len.len() >= n + 16
        );
        let skip = _mm256_set1_epi32(skip as i32);
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut r = 0;
        while r < n {
            let live = _mm256_cmpgt_epi32(_mm256_set1_epi32((n - r).min(8) as i32), lane);
            // SAFETY: masked lanes are not read; starts[r..=n] are in bounds and below
            // offsets.len() except starts[n], which is only read as an end
            let st = _mm256_maskload_epi32(starts.as_ptr().add(r) as *const i32, live);
            let en = _mm256_maskload_epi32(starts.as_ptr().add(r + 1) as *const i32, live);
            let v = _mm256_mask_i32gather_epi32::<4>(skip, offsets.as_ptr() as *const i32, st, live);
            if _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_and_si256(live, _mm256_cmpeq_epi32(v, skip)))) != 0 {
                return None;
            }
            _mm256_storeu_si256(runs.voxel.as_mut_ptr().add(r) as *mut _, v);
            _mm256_storeu_si256(runs.start.as_mut_ptr().add(r) as *mut _, st);
            _mm256_storeu_si256(runs.len.as_mut_ptr().add(r) as *mut _, _mm256_sub_epi32(en, st));
            r += 8;
        }
        Some(n)
    }
}

/// [`mean_runs_u8_avx512`] with eight lanes a vector and vector masks.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn mean_runs_u8_avx2(
    data: &mut [u8],
    acc: &mut [u16],
    pixels: &[u8],
    runs: &mut Runs,
    m: usize,
    mut scalar: impl FnMut(&mut u8, &mut u16, u8, &mut u64),
) -> u64 {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        const THRESHOLD: u16 = 65279;
        const W: usize = 8;
        const G: usize = 2 * GROUPS;
        let mut overflow = 0u64;
        for (w, &p) in runs.wide.iter_mut().zip(pixels) {
            *w = p as u32;
        }
        let one = _mm256_set1_epi32(1);
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let block = W * G;
        let mut g0 = 0;
        while g0 < m {
            let lanes = (m - g0).min(block);
            let (mut o, mut k) = ([0u32; W * G], [0u32; W * G]);
            for r in 0..lanes {
                let vx = runs.voxel[g0 + r] as usize;
                o[r] = data[vx] as u32;
                k[r] = acc[vx] as u32;
            }
            let mut ov = [_mm256_setzero_si256(); G];
            let mut kv = ov;
            let (mut s, mut l, mut simple) = (ov, ov, ov);
            let mut simple_bits = [0u32; G];
            let mut longest = 0u32;
            for q in 0..G {
                let count = lanes.saturating_sub(W * q).min(W);
                let live = _mm256_cmpgt_epi32(_mm256_set1_epi32(count as i32), lane);
                // SAFETY: lanes past `m` are masked off
                s[q] = _mm256_maskload_epi32(runs.start.as_ptr().add(g0 + W * q) as *const i32, live);
                l[q] = _mm256_maskload_epi32(runs.len.as_ptr().add(g0 + W * q) as *const i32, live);
                ov[q] = _mm256_loadu_si256(o.as_ptr().add(W * q) as *const _);
                let a = _mm256_loadu_si256(k.as_ptr().add(W * q) as *const _);
                kv[q] = _mm256_srli_epi32::<8>(a);
                // every step stays at or below the threshold: k + len <= 255 hits in the end (all
                // values are small enough for signed comparisons)
                let below =
                    _mm256_xor_si256(_mm256_cmpgt_epi32(a, _mm256_set1_epi32(THRESHOLD as i32)), _mm256_set1_epi32(-1));
                let whole = _mm256_cmpeq_epi32(_mm256_and_si256(a, _mm256_set1_epi32(0xff)), _mm256_setzero_si256());
                let fits = _mm256_xor_si256(
                    _mm256_cmpgt_epi32(_mm256_add_epi32(kv[q], l[q]), _mm256_set1_epi32(255)),
                    _mm256_set1_epi32(-1),
                );
                simple[q] = _mm256_and_si256(_mm256_and_si256(live, below), _mm256_and_si256(whole, fits));
                simple_bits[q] = _mm256_movemask_ps(_mm256_castsi256_ps(simple[q])) as u32;
                let mut len = [0u32; W];
                _mm256_storeu_si256(len.as_mut_ptr() as *mut _, _mm256_and_si256(l[q], simple[q]));
                longest = longest.max(len.into_iter().max().unwrap_or(0));
            }
            for j in 0..longest {
                let jv = _mm256_set1_epi32(j as i32);
                for q in 0..G {
                    let act = _mm256_and_si256(simple[q], _mm256_cmpgt_epi32(l[q], jv));
                    let idx = _mm256_add_epi32(s[q], jv);
                    let inp = _mm256_mask_i32gather_epi32::<4>(
                        _mm256_setzero_si256(),
                        runs.wide.as_ptr() as *const i32,
                        idx,
                        act,
                    );
                    let n = _mm256_add_epi32(inp, _mm256_mullo_epi32(ov[q], kv[q]));
                    let d = _mm256_add_epi32(kv[q], one);
                    let quot = _mm256_cvttps_epi32(_mm256_div_ps(_mm256_cvtepi32_ps(n), _mm256_cvtepi32_ps(d)));
                    ov[q] = _mm256_blendv_epi8(ov[q], quot, act);
                    kv[q] = _mm256_add_epi32(kv[q], _mm256_and_si256(act, one));
                }
            }
            for q in 0..G {
                _mm256_storeu_si256(o.as_mut_ptr().add(W * q) as *mut _, ov[q]);
                _mm256_storeu_si256(k.as_mut_ptr().add(W * q) as *mut _, kv[q]);
            }
            let followed = |r: usize| simple_bits[r / W] & (1 << (r % W)) != 0;
            overflow += write_back(data, acc, pixels, runs, g0, lanes, &o, &k, followed, &mut scalar);
            g0 += lanes;
        }
        overflow
    }
}

/// Checks the claim of the module: truncating the f32 quotient gives the integer quotient.
#[cfg(test)]
mod tests {
    #[test]
    fn f32_quotients_are_exact() {
        // every 16-bit numerator: the largest the update forms, in + out k with in, out <= 255 and
        // k <= 254, is 65,025
        for d in 1..=255u32 {
            for n in 0..=65535u32 {
                let q = (n as f32 / d as f32) as u32;
                assert_eq!(q, n / d, "{n} / {d}");
            }
        }
    }

    /// PLUS's per-pixel MEAN update of an 8-bit voxel (the rule the lanes must follow).
    fn reference(o: &mut u8, a: &mut u16, p: u8, overflow: &mut u64) {
        if *a <= 65279 {
            let new = *a as u32 + 256;
            if new > 65279 {
                *overflow += 1;
            }
            *o = ((p as u32 + *o as u32 * (*a as u32 / 256)) / (new / 256)) as u8;
            *a = new.min(65535) as u16;
        } else {
            *o = ((p as u32 + 255 * *o as u32) / 256) as u8;
        }
    }

    #[test]
    fn the_lanes_equal_the_per_pixel_updates() {
        #[cfg(target_arch = "x86_64")]
        {
            if !super::available() {
                eprintln!("no AVX-512F or AVX2 on this CPU: only the per-pixel path runs here");
                return;
            }
            let mut seed = 11u64;
            let mut next = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (seed >> 33) as u32
            };
            for m in [1usize, 15, 16, 17, 63, 64, 65, 200] {
                let voxels = 3 * m + 5;
                let data: Vec<u8> = (0..voxels).map(|_| next() as u8).collect();
                // empty, mid-way, near and past the threshold, saturated
                let acc: Vec<u16> = (0..voxels)
                    .map(|_| {
                        [0u16, 256, 256 * (next() % 255) as u16, 256 * 250, 256 * 254, 65280, 65535]
                            [next() as usize % 7]
                    })
                    .collect();
                let mut runs = super::Runs::new(40 * m);
                let mut pixels = Vec::new();
                let mut used: Vec<u32> = (0..voxels as u32).collect();
                for r in 0..m {
                    // distinct voxels in a random order
                    let pick = r + next() as usize % (voxels - r);
                    used.swap(r, pick);
                    runs.voxel[r] = used[r];
                    runs.start[r] = pixels.len() as u32;
                    let len = 1 + next() % 12;
                    runs.len[r] = len;
                    pixels.extend((0..len).map(|_| next() as u8));
                }
                let (mut d1, mut a1, mut o1) = (data.clone(), acc.clone(), 0u64);
                for r in 0..m {
                    let v = runs.voxel[r] as usize;
                    for &p in &pixels[runs.start[r] as usize..(runs.start[r] + runs.len[r]) as usize] {
                        reference(&mut d1[v], &mut a1[v], p, &mut o1);
                    }
                }
                runs.wide.resize(pixels.len().max(runs.wide.len()), 0);
                let (mut d2, mut a2) = (data.clone(), acc.clone());
                // SAFETY: AVX-512F is present (checked above); runs lie in `pixels`, voxels in
                // the volume, all distinct
                let o2 = unsafe { super::mean_runs_u8(&mut d2, &mut a2, &pixels, &mut runs, m, reference) };
                assert_eq!((d1, a1, o1), (d2, a2, o2), "{m} runs");
            }
        }
    }
}
