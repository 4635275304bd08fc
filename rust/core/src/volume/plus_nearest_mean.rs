//! PLUS's nearest-neighbour MEAN for 8-bit frames, sixteen voxels at a time (AVX-512).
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
//! Lanes whose voxel would pass PLUS's averaging threshold within the run, and groups where
//! two runs share a voxel (possible only when rejected pixels split a run), go through the
//! per-pixel update in pixel order instead.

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
        Runs { voxel: vec![0; width], start: vec![0; width], len: vec![0; width], wide: vec![0; width] }
    }
}

/// Whether this CPU runs [`mean_runs_u8`].
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512cd")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Applies the first `m` runs of `runs` (voxels of `data` / `acc`, pixels of `pixels`) in
/// PLUS's MEAN arithmetic; `scalar` is the per-pixel update of one voxel by one pixel, used
/// where the lanes do not apply. Returns the voxels whose accumulation passed the threshold.
///
/// # Safety
/// The CPU must support AVX-512F and AVX-512CD ([`available`]); every run must lie inside
/// `pixels` and every voxel inside `data` and `acc`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512cd")]
pub unsafe fn mean_runs_u8(
    data: &mut [u8],
    acc: &mut [u16],
    pixels: &[u8],
    runs: &mut Runs,
    m: usize,
    mut scalar: impl FnMut(&mut u8, &mut u16, u8, &mut u64),
) -> u64 {
    use std::arch::x86_64::*;
    const THRESHOLD: u16 = 65279;
    let mut overflow = 0u64;
    for (w, &p) in runs.wide.iter_mut().zip(pixels) {
        *w = p as u32;
    }
    let one = _mm512_set1_epi32(1);
    let mut g = 0;
    while g < m {
        let lanes = (m - g).min(16);
        let live: __mmask16 = if lanes == 16 { u16::MAX } else { (1u16 << lanes) - 1 };
        // SAFETY (all loads below): lanes past `m` are masked off; g + 16 <= the buffers' length
        // is not needed by masked loads
        let v = _mm512_maskz_loadu_epi32(live, runs.voxel.as_ptr().add(g) as *const i32);
        let conflicts = _mm512_mask_test_epi32_mask(live, _mm512_maskz_conflict_epi32(live, v), _mm512_maskz_conflict_epi32(live, v));
        let (mut o, mut k) = ([0u32; 16], [0u32; 16]);
        let mut simple: u16 = 0;
        for r in 0..lanes {
            let vx = runs.voxel[g + r] as usize;
            let a = acc[vx];
            o[r] = data[vx] as u32;
            k[r] = (a >> 8) as u32;
            // every step stays at or below the threshold: k + len <= 255 hits in the end
            let ok = a <= THRESHOLD && a & 0xff == 0 && (a >> 8) as u32 + runs.len[g + r] <= 255;
            simple |= (ok as u16) << r;
        }
        if conflicts != 0 {
            simple = 0;
        }
        let s = _mm512_maskz_loadu_epi32(live, runs.start.as_ptr().add(g) as *const i32);
        let l = _mm512_maskz_loadu_epi32(live, runs.len.as_ptr().add(g) as *const i32);
        let mut ov = _mm512_loadu_si512(o.as_ptr() as *const _);
        let mut kv = _mm512_loadu_si512(k.as_ptr() as *const _);
        let longest = _mm512_mask_reduce_max_epu32(simple, l);
        for j in 0..longest {
            let jv = _mm512_set1_epi32(j as i32);
            let act = _mm512_mask_cmpgt_epu32_mask(simple, l, jv);
            let idx = _mm512_add_epi32(s, jv);
            let inp = _mm512_mask_i32gather_epi32::<4>(_mm512_setzero_si512(), act, idx, runs.wide.as_ptr() as *const i32);
            let n = _mm512_add_epi32(inp, _mm512_mullo_epi32(ov, kv));
            let d = _mm512_add_epi32(kv, one);
            let q = _mm512_cvttps_epi32(_mm512_div_ps(_mm512_cvtepi32_ps(n), _mm512_cvtepi32_ps(d)));
            ov = _mm512_mask_mov_epi32(ov, act, q);
            kv = _mm512_mask_add_epi32(kv, act, kv, one);
        }
        _mm512_storeu_si512(o.as_mut_ptr() as *mut _, ov);
        _mm512_storeu_si512(k.as_mut_ptr() as *mut _, kv);
        for r in 0..lanes {
            let vx = runs.voxel[g + r] as usize;
            if simple & (1 << r) != 0 {
                data[vx] = o[r] as u8;
                acc[vx] = (k[r] << 8) as u16;
                overflow += (k[r] == 255) as u64;
            } else {
                // in pixel order (groups with a shared voxel take this path for every run)
                let (start, len) = (runs.start[g + r] as usize, runs.len[g + r] as usize);
                let (mut out, mut a) = (data[vx], acc[vx]);
                for &p in &pixels[start..start + len] {
                    scalar(&mut out, &mut a, p, &mut overflow);
                }
                data[vx] = out;
                acc[vx] = a;
            }
        }
        g += lanes;
    }
    overflow
}

/// Checks the claim of the module: truncating the f32 quotient gives the integer quotient.
#[cfg(test)]
mod tests {
    #[test]
    fn f32_quotients_are_exact() {
        for d in 1..=255u32 {
            for n in 0..=65535u32 {
                let q = (n as f32 / d as f32) as u32;
                assert_eq!(q, n / d, "{n} / {d}");
            }
        }
        // the largest numerator: in + out k with in, out <= 255, k <= 254
        assert!(255 + 255 * 254 < 65536);
    }
}
