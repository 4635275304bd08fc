//! Passes over a block's bytes before it is coded: the runs, the byte counts, pixel order.

const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;

/// The greedy parse of ``data`` into literals and runs: each run is a byte followed by 3 to 258
/// copies of it, recorded as (position of the first copy, number of copies) and written as a
/// match at distance 1. Sixteen positions (SSE2) or four (a 64-bit word elsewhere) are tested
/// at a time: where no four equal bytes start at any of them, they are literals.
#[inline(always)]
pub(super) fn find_runs(data: &[u8], runs: &mut Vec<(usize, usize)>) {
    let n = data.len();
    let run_at = |start: usize| {
        let v = data[start];
        let mut run = 0;
        while run < 258 && start + 1 + run < n && data[start + 1 + run] == v {
            run += 1;
        }
        run
    };
    let mut i = 0;
    #[cfg(target_arch = "x86_64")]
    while i + 19 <= n {
        // SAFETY: SSE2 is part of x86-64; the four 16-byte loads end at i + 19 <= n
        let four = unsafe {
            use std::arch::x86_64::*;
            let p = data.as_ptr().add(i);
            let (a, b) = (_mm_loadu_si128(p as *const __m128i), _mm_loadu_si128(p.add(1) as *const __m128i));
            let (c, d) = (_mm_loadu_si128(p.add(2) as *const __m128i), _mm_loadu_si128(p.add(3) as *const __m128i));
            let equal = _mm_and_si128(_mm_and_si128(_mm_cmpeq_epi8(a, b), _mm_cmpeq_epi8(b, c)), _mm_cmpeq_epi8(c, d));
            _mm_movemask_epi8(equal) as u32 // bit k: four equal bytes start at i + k
        };
        if four == 0 {
            i += 16;
            continue;
        }
        let start = i + four.trailing_zeros() as usize;
        let run = run_at(start);
        runs.push((start + 1, run));
        i = start + 1 + run;
    }
    while i + 8 <= n {
        let w = u64::from_le_bytes(data[i..i + 8].try_into().unwrap());
        let x = w ^ (w >> 8); // byte k is zero where data[i + k] == data[i + k + 1], k < 7
        let zero = !(((x & LOW7) + LOW7) | x | LOW7); // 0x80 in exactly the zero bytes
        let four = zero & (zero >> 8) & (zero >> 16) & 0x8080_8080; // four equal bytes start at k < 4
        if four == 0 {
            i += 4;
            continue;
        }
        let start = i + (four.trailing_zeros() / 8) as usize;
        let run = run_at(start);
        runs.push((start + 1, run));
        i = start + 1 + run;
    }
    while i < n {
        let run = run_at(i);
        if run >= 3 {
            runs.push((i + 1, run));
            i += 1 + run;
        } else {
            i += 1;
        }
    }
}

/// Byte counts of ``data``, in four tables so that repeated bytes do not wait on each other.
#[inline(always)]
pub(super) fn histogram(data: &[u8]) -> [u32; 256] {
    let mut h = [[0u32; 256]; 4];
    let mut quads = data.chunks_exact(4);
    for q in &mut quads {
        h[0][q[0] as usize] += 1;
        h[1][q[1] as usize] += 1;
        h[2][q[2] as usize] += 1;
        h[3][q[3] as usize] += 1;
    }
    for &v in quads.remainder() {
        h[0][v as usize] += 1;
    }
    std::array::from_fn(|s| h[0][s] + h[1][s] + h[2][s] + h[3][s])
}

/// ``src``'s 3-byte pixels reversed into ``dst`` (the same length): five pixels a shuffle where
/// the CPU has SSSE3.
pub(super) fn reverse_pixels(src: &[u8], dst: &mut [u8]) {
    assert!(src.len() == dst.len() && src.len().is_multiple_of(3));
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::ssse3() {
            // SAFETY: the CPU has SSSE3
            done = unsafe { reverse_pixels_ssse3(src, dst) };
        }
    }
    for (o, px) in dst[done..].chunks_exact_mut(3).zip(src[done..].chunks_exact(3)) {
        o[0] = px[2];
        o[1] = px[1];
        o[2] = px[0];
    }
}

/// The leading pixels of ``reverse_pixels`` by 16-byte shuffles, 15 bytes apart (each store's
/// last byte is overwritten by the next); returns the bytes done, a multiple of 3.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "ssse3")]
unsafe fn reverse_pixels_ssse3(src: &[u8], dst: &mut [u8]) -> usize {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let order = _mm_setr_epi8(2, 1, 0, 5, 4, 3, 8, 7, 6, 11, 10, 9, 14, 13, 12, 15);
        let mut i = 0;
        while i + 16 <= src.len() {
            // SAFETY: both 16-byte accesses end at i + 16 <= len
            let v = _mm_loadu_si128(src.as_ptr().add(i) as *const __m128i);
            _mm_storeu_si128(dst.as_mut_ptr().add(i) as *mut __m128i, _mm_shuffle_epi8(v, order));
            i += 15;
        }
        i
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain greedy parse find_runs must equal: at each byte, a run when 3 or more copies
    /// follow.
    fn runs_plainly(data: &[u8]) -> Vec<(usize, usize)> {
        let (mut runs, mut i) = (Vec::new(), 0);
        while i < data.len() {
            let mut run = 0;
            while run < 258 && i + 1 + run < data.len() && data[i + 1 + run] == data[i] {
                run += 1;
            }
            if run >= 3 {
                runs.push((i + 1, run));
                i += 1 + run;
            } else {
                i += 1;
            }
        }
        runs
    }

    #[test]
    fn runs_simd_parse_equals_the_plain_greedy_one() {
        // every placement of a run of 4 to 8 equal bytes among distinct ones (the shortest run
        // is the one a skipped position would lose), then random mixtures
        let mut cases: Vec<Vec<u8>> = Vec::new();
        for at in 0..48 {
            for copies in 4..=8 {
                let mut data: Vec<u8> = (0..64u8).map(|i| i.wrapping_mul(37)).collect();
                data[at..at + copies].fill(200);
                cases.push(data);
            }
        }
        let mut x = 99u64;
        for trial in 0..400 {
            let len = 1 + trial * 7 % 700;
            let mut data = Vec::with_capacity(len);
            while data.len() < len {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let v = (x >> 40) as u8 % 4; // few values: many short runs by chance
                let copies = match (x >> 20) % 9 {
                    0 => 300,
                    1 => 258,
                    2 => 259,
                    3..=5 => 3 + (x >> 4) as usize % 5,
                    _ => 1,
                };
                data.extend(std::iter::repeat_n(v, copies.min(len - data.len())));
            }
            cases.push(data);
        }
        for (k, data) in cases.iter().enumerate() {
            let mut runs = Vec::new();
            find_runs(data, &mut runs);
            assert_eq!(runs, runs_plainly(data), "case {k}");
        }
    }

    #[test]
    fn pixel_reversal_equals_the_plain_form() {
        let data: Vec<u8> = (0..3000u32).map(|i| (i.wrapping_mul(2654435761) >> 11) as u8).collect();
        for len in (0..300).step_by(3).chain([2997]) {
            let mut out = vec![0u8; len];
            reverse_pixels(&data[..len], &mut out);
            let plain: Vec<u8> = data[..len].chunks(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
            assert_eq!(out, plain, "{len} bytes");
            // the shuffle path alone (the call above takes it where the CPU has SSSE3)
            #[cfg(target_arch = "x86_64")]
            if crate::simd::ssse3() {
                let mut shuffled = plain.clone();
                // SAFETY: the CPU has SSSE3
                let done = unsafe { reverse_pixels_ssse3(&data[..len], &mut shuffled) };
                assert_eq!(&shuffled[..done], &plain[..done], "{len} bytes");
                assert!(len < 16 || done >= len - 15, "{len} bytes, {done} shuffled");
            }
        }
    }
}
