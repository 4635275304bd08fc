//! PLUS's trilinear splatting of 8-bit frames, a run of pixels at a time, with the eight
//! corners of the run's cube in the lanes of one vector (AVX2 and FMA; with AVX-512F the MEAN
//! quotient of the eight lanes is one 512-bit division instead of two 256-bit ones, the same
//! bits).
//!
//! Consecutive pixels often share a cube (the 8 voxels around them). Each of its corners sees
//! the run's pixels in order and is updated by each as PLUS does; the corners are distinct
//! voxels, so their updates are independent and run side by side in the lanes, with the
//! voxels held in registers for the whole run. The arithmetic is PLUS's fixed point, step by
//! step:
//!
//! - weights: `w = rx * (ry * rz)` and the like, each product `(a b + 2^13) >> 14`;
//! - MEAN: `r = acc / 256` in fixed point (`acc * 64` exactly), `a = w + r`, the value
//!   `Round((w in + r out) / a)` with PLUS's fixed-point division (a double quotient rounded to
//!   14 fractional bits, ties to even) and the accumulation `Round(a * 256)`, saturating;
//! - MAXIMUM and LATEST: the pixel replaces the voxel (if larger, for MAXIMUM) when
//!   `w >= 1/8`, and the accumulation becomes `Round(w * 256)`.
//!
//! For 8-bit pixels every intermediate fits 32 bits (as in PLUS) and is an integer below 2^31,
//! so the doubles used here for the MEAN quotient hold exactly the values PLUS divides.

use super::options::mode::{LATEST, MAXIMUM, MEAN};

/// Whether this CPU runs [`run_u8`] (at the SIMD level allowed).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        crate::simd::avx2() && crate::simd::fma()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Updates the cube whose first corner is voxel `base` (x, y and z neighbours at `+1`, `+nx`,
/// `+plane`) with the run's pixels and their position fractions (14-bit fixed point) in PLUS's
/// arithmetic for `MODE` (MEAN, MAXIMUM or LATEST). Returns the voxels whose accumulation
/// passed PLUS's threshold.
///
/// # Safety
/// The CPU must support AVX2 and FMA ([`available`]); all 8 corners must lie inside `data` and
/// `acc`; `pixels`, `fx`, `fy` and `fz` must have the same length.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn run_u8<const MODE: u8>(
    data: &mut [u8],
    acc: &mut [u16],
    base: usize,
    nx: usize,
    plane: usize,
    pixels: &[u8],
    fx: &[i32],
    fy: &[i32],
    fz: &[i32],
) -> u64 {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        if crate::simd::avx512f() {
            run_u8_avx512::<MODE>(data, acc, base, nx, plane, pixels, fx, fy, fz)
        } else {
            run_u8_avx2::<MODE>(data, acc, base, nx, plane, pixels, fx, fy, fz)
        }
    }
}

/// The MEAN quotient's raw fixed point in eight lanes: the low 32 bits of
/// `(r ov + w_in) / a + 1.5 * 2^38` (every operand an integer below 2^31, exact in double).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn mean_raw_avx512(
    r: std::arch::x86_64::__m256i,
    ov: std::arch::x86_64::__m256i,
    w_in: std::arch::x86_64::__m256i,
    a: std::arch::x86_64::__m256i,
) -> std::arch::x86_64::__m256i {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let num = _mm512_fmadd_pd(_mm512_cvtepi32_pd(r), _mm512_cvtepi32_pd(ov), _mm512_cvtepi32_pd(w_in));
        let quot = _mm512_div_pd(num, _mm512_cvtepi32_pd(a));
        _mm512_cvtepi64_epi32(_mm512_castpd_si512(_mm512_add_pd(quot, _mm512_set1_pd(412_316_860_416.0))))
    }
}

/// [`mean_raw_avx512`] in two halves of four lanes.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn mean_raw_avx2(
    r: std::arch::x86_64::__m256i,
    ov: std::arch::x86_64::__m256i,
    w_in: std::arch::x86_64::__m256i,
    a: std::arch::x86_64::__m256i,
) -> std::arch::x86_64::__m256i {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let magic = _mm256_set1_pd(412_316_860_416.0);
        let lo = |v: __m256i| _mm256_cvtepi32_pd(_mm256_castsi256_si128(v));
        let hi = |v: __m256i| _mm256_cvtepi32_pd(_mm256_extracti128_si256::<1>(v));
        let q_lo = _mm256_add_pd(_mm256_div_pd(_mm256_fmadd_pd(lo(r), lo(ov), lo(w_in)), lo(a)), magic);
        let q_hi = _mm256_add_pd(_mm256_div_pd(_mm256_fmadd_pd(hi(r), hi(ov), hi(w_in)), hi(a)), magic);
        // the low 32 bits of each 64-bit lane, in order
        let idx = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
        let l = _mm256_permutevar8x32_epi32(_mm256_castpd_si256(q_lo), idx);
        let h = _mm256_permutevar8x32_epi32(_mm256_castpd_si256(q_hi), idx);
        _mm256_permute2x128_si256::<0x20>(l, h)
    }
}

/// The run loop, built once per instruction set (the MEAN quotient differs).
macro_rules! run_loop {
    ($name:ident, $features:literal, $mean_raw:ident) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        #[allow(clippy::too_many_arguments)]
        unsafe fn $name<const MODE: u8>(
            data: &mut [u8],
            acc: &mut [u16],
            base: usize,
            nx: usize,
            plane: usize,
            pixels: &[u8],
            fx: &[i32],
            fy: &[i32],
            fz: &[i32],
        ) -> u64 {
            // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
            unsafe {
                use std::arch::x86_64::*;
                let corner = |j: usize| base + ((j >> 2) & 1) + ((j >> 1) & 1) * nx + (j & 1) * plane;
                let (mut o, mut w0) = ([0i32; 8], [0i32; 8]);
                for j in 0..8 {
                    o[j] = data[corner(j)] as i32;
                    w0[j] = acc[corner(j)] as i32;
                }
                let mut ov = _mm256_loadu_si256(o.as_ptr() as *const __m256i);
                let mut av = _mm256_loadu_si256(w0.as_ptr() as *const __m256i);
                // lanes j whose corner is the upper one along x (j & 4), y (j & 2), z (j & 1)
                let sel_x = _mm256_setr_epi32(0, 0, 0, 0, -1, -1, -1, -1);
                let sel_y = _mm256_setr_epi32(0, 0, -1, -1, 0, 0, -1, -1);
                let sel_z = _mm256_setr_epi32(0, -1, 0, -1, 0, -1, 0, -1);
                let one = _mm256_set1_epi32(1 << 14);
                let half = _mm256_set1_epi32(1 << 13);
                let zero = _mm256_setzero_si256();
                let threshold = _mm256_set1_epi32(65279);
                let threshold_fixed = _mm256_set1_epi32(65279 << 14);
                let saturated_fixed = _mm256_set1_epi32(65535 << 14);
                let saturated = _mm256_set1_epi32(65535);
                let min_weight = _mm256_set1_epi32(2048 - 1);
                let mut overflow = 0u64;
                for k in 0..pixels.len() {
                    let (f_x, f_y, f_z) =
                        (_mm256_set1_epi32(fx[k]), _mm256_set1_epi32(fy[k]), _mm256_set1_epi32(fz[k]));
                    let pick = |f: __m256i, sel: __m256i| _mm256_blendv_epi8(_mm256_sub_epi32(one, f), f, sel);
                    let (x, y, z) = (pick(f_x, sel_x), pick(f_y, sel_y), pick(f_z, sel_z));
                    let yz = _mm256_srai_epi32::<14>(_mm256_add_epi32(_mm256_mullo_epi32(y, z), half));
                    let w = _mm256_srai_epi32::<14>(_mm256_add_epi32(_mm256_mullo_epi32(x, yz), half));
                    let input = _mm256_set1_epi32(pixels[k] as i32);
                    match MODE {
                        MEAN => {
                            let hit = _mm256_cmpgt_epi32(w, zero);
                            let r = _mm256_slli_epi32::<6>(av);
                            let a = _mm256_add_epi32(w, r);
                            // Fixed::from_f64 of (w in + r out) / a: then Round and the conversion to 8 bits
                            let raw = $mean_raw(r, ov, _mm256_mullo_epi32(w, input), a);
                            let value = _mm256_and_si256(
                                _mm256_srai_epi32::<14>(_mm256_add_epi32(raw, half)),
                                _mm256_set1_epi32(0xff),
                            );
                            let a256 = _mm256_slli_epi32::<8>(a);
                            let over = _mm256_and_si256(
                                _mm256_and_si256(hit, _mm256_cmpgt_epi32(a256, threshold_fixed)),
                                _mm256_xor_si256(_mm256_cmpgt_epi32(av, threshold), _mm256_set1_epi32(-1)),
                            );
                            overflow += (_mm256_movemask_ps(_mm256_castsi256_ps(over)) as u32).count_ones() as u64;
                            let below = _mm256_cmpgt_epi32(saturated_fixed, a256);
                            let new_acc = _mm256_blendv_epi8(
                                saturated,
                                _mm256_srai_epi32::<14>(_mm256_add_epi32(a256, half)),
                                below,
                            );
                            ov = _mm256_blendv_epi8(ov, value, hit);
                            av = _mm256_blendv_epi8(av, new_acc, hit);
                        }
                        MAXIMUM | LATEST => {
                            let mut hit = _mm256_cmpgt_epi32(w, min_weight);
                            if MODE == MAXIMUM {
                                hit = _mm256_and_si256(hit, _mm256_cmpgt_epi32(input, ov));
                            }
                            let new_acc = _mm256_srai_epi32::<14>(_mm256_add_epi32(_mm256_slli_epi32::<8>(w), half));
                            ov = _mm256_blendv_epi8(ov, input, hit);
                            av = _mm256_blendv_epi8(av, new_acc, hit);
                        }
                        _ => unreachable!("only MEAN, MAXIMUM and LATEST runs here"),
                    }
                }
                _mm256_storeu_si256(o.as_mut_ptr() as *mut __m256i, ov);
                _mm256_storeu_si256(w0.as_mut_ptr() as *mut __m256i, av);
                for j in 0..8 {
                    data[corner(j)] = o[j] as u8;
                    acc[corner(j)] = w0[j] as u16;
                }
                overflow
            }
        }
    };
}

run_loop!(run_u8_avx512, "avx512f,avx2,fma", mean_raw_avx512);
run_loop!(run_u8_avx2, "avx2,fma", mean_raw_avx2);
