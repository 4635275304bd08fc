//! One strip of a frame as deflate blocks: Huffman codes fitted to each block's bytes.

use super::adler::adler32_any;
use super::bits::{put_literals, BitWriter};
use super::huffman::{canonical, code_lengths};
use super::scan::{find_runs, histogram, reverse_pixels};

/// Input bytes per deflate block: each block gets Huffman codes fitted to its own bytes.
const BLOCK: usize = 65535; // 3 x 21845: blocks hold whole 3-byte pixels
/// The literal/length alphabet (256 literals, end of block, 29 length codes).
const LITLEN: usize = 286;
const END_OF_BLOCK: usize = 256;
/// The order in which deflate stores the code-length code's lengths.
const CL_ORDER: [usize; 19] = [16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15];
const LENGTH_BASE: [u16; 29] =
    [3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258];
const LENGTH_EXTRA: [u8; 29] = [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0];

/// The longest literal/length code: four literals (48 bits) fit the accumulator between flushes.
const LIT_LIMIT: u8 = 12;

/// One dynamic-Huffman block of ``data`` (not final): literals, and runs of a repeated byte as
/// matches at distance 1 (how image rows of one value compress).
#[inline(always)]
fn write_block(
    w: &mut BitWriter,
    data: &[u8],
    length_code: &[(u16, u8, u16); 259],
    runs: &mut Vec<(usize, usize)>,
    pair: &mut [u32; 1 << 16],
) {
    runs.clear();
    find_runs(data, runs);
    // literal counts include the bytes runs cover: a little off for the code, never zero for a
    // literal written
    let mut freq = [0u32; LITLEN];
    freq[..256].copy_from_slice(&histogram(data));
    for &(_, run) in runs.iter() {
        freq[length_code[run].0 as usize] += 1;
    }
    freq[END_OF_BLOCK] = 1;
    let lit_len = code_lengths(&freq, LIT_LIMIT, true);
    let lit_code = canonical(&lit_len);
    let dist_len = [1u8]; // the one distance used: 1 (a code of one bit, 0)
                          // the code-length code over the literal/length and distance lengths, written plainly
    let mut cl_freq = [0u32; 19];
    for &l in lit_len.iter().chain(dist_len.iter()) {
        cl_freq[l as usize] += 1;
    }
    let cl_len = code_lengths(&cl_freq, 7, true);
    let cl_code = canonical(&cl_len);
    let hclen = (4..=19).rev().find(|&n| cl_len[CL_ORDER[n - 1]] != 0).unwrap_or(4).max(4);
    // header: at most 3 + 14 + 19 * 3 + 287 * 7 bits; data: at most 12 bits a literal, room for
    // 16 bits a literal kept (put_literals' flushes write ahead)
    w.reserve(300 + data.len() * 2 + runs.len() * 3);
    w.put_flush(0b100, 3); // not final, dynamic Huffman
    w.put_flush((LITLEN - 257) as u64 | ((hclen as u64 - 4) << 10), 14); // HLIT, HDIST = 1 code, HCLEN
    for &s in &CL_ORDER[..hclen] {
        w.put_flush(cl_len[s] as u64, 3);
    }
    for &l in lit_len.iter().chain(dist_len.iter()) {
        w.put_flush(cl_code[l as usize] as u64, cl_len[l as usize] as u32);
    }
    // each symbol's code and length in one word: code in the low 16 bits, length above
    let lit: [u32; LITLEN] = std::array::from_fn(|s| lit_code[s] as u32 | ((lit_len[s] as u32) << 16));
    // the pair table, filled for the bytes this block holds (no other pair is looked up)
    for b in (0..256).filter(|&b| lit_len[b] > 0) {
        let (code_b, len_b) = (lit_code[b] as u32, lit_len[b] as u32);
        let row = &mut pair[b << 8..(b + 1) << 8];
        for (a, e) in row.iter_mut().enumerate() {
            let len_a = lit_len[a] as u32;
            *e = (lit_code[a] as u32 | (code_b << len_a)) | ((len_a + len_b) << 24);
        }
    }
    let mut pos = 0;
    for &(start, run) in runs.iter() {
        put_literals(w, &data[pos..start], pair);
        let (sym, extra, value) = length_code[run];
        let e = lit[sym as usize];
        let l = e >> 16;
        // the length code, its extra bits, then distance code 0 (one bit, 0)
        w.put_flush((e & 0xffff) as u64 | ((value as u64) << l), l + extra as u32 + 1);
        pos = start + run;
    }
    put_literals(w, &data[pos..], pair);
    let e = lit[END_OF_BLOCK];
    w.put_flush((e & 0xffff) as u64, e >> 16);
}

/// Raw deflate of one strip ending on a byte boundary (an empty stored block, as a full flush
/// ends), with no final block: strips concatenate into one stream. Returns the bytes and the
/// Adler-32 of the strip's pixels, continued from ``adler``; with ``reverse_triplets`` each
/// 3-byte pixel is stored reversed, a block at a time.
pub(super) fn deflate_strip(data: &[u8], reverse_triplets: bool, adler: u32) -> (Vec<u8>, u32) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::avx2() {
            // SAFETY: the CPU has AVX2
            return unsafe { deflate_strip_avx2(data, reverse_triplets, adler) };
        }
    }
    deflate_strip_any(data, reverse_triplets, adler)
}

/// ``deflate_strip`` compiled for AVX2 (the same code; the compiler vectorises its loops wider).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn deflate_strip_avx2(data: &[u8], reverse_triplets: bool, adler: u32) -> (Vec<u8>, u32) {
    deflate_strip_any(data, reverse_triplets, adler)
}

#[inline(always)]
fn deflate_strip_any(data: &[u8], reverse_triplets: bool, adler: u32) -> (Vec<u8>, u32) {
    let mut length_code = [(0u16, 0u8, 0u16); 259];
    for (len, entry) in length_code.iter_mut().enumerate().skip(3) {
        let k = (0..29).rev().find(|&k| LENGTH_BASE[k] as usize <= len).unwrap();
        let k = if len == 258 { 28 } else { k.min(27) };
        *entry = (257 + k as u16, LENGTH_EXTRA[k], (len - LENGTH_BASE[k] as usize) as u16);
    }
    let mut w = BitWriter::with_capacity(data.len() + data.len() / 8 + 64);
    let mut runs = Vec::new();
    let mut pair: Box<[u32; 1 << 16]> = vec![0u32; 1 << 16].try_into().unwrap();
    let mut reversed = if reverse_triplets { vec![0u8; BLOCK + 16] } else { Vec::new() };
    let mut sum = adler;
    for block in data.chunks(BLOCK) {
        let bytes: &[u8] = if reverse_triplets {
            let out = &mut reversed[..block.len()];
            reverse_pixels(block, out);
            out
        } else {
            block
        };
        sum = adler32_any(sum, bytes);
        write_block(&mut w, bytes, &length_code, &mut runs, &mut pair);
    }
    w.put_flush(0, 3); // an empty stored block: not final, type 0, then LEN 0 and NLEN 0xffff
    let mut out = w.finish();
    out.extend_from_slice(&[0x00, 0x00, 0xff, 0xff]);
    (out, sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_dispatch_level_gives_the_same_bytes() {
        // the AVX2 build of the strip coder (chosen on this CPU when it has AVX2) against the
        // generic one, on noisy pixels with runs, reversed and not
        let mut x = 7u32;
        let data: Vec<u8> = (0..300_000u32)
            .map(|i| {
                x = x.wrapping_mul(1103515245).wrapping_add(12345);
                if i % 5000 < 900 {
                    40
                } else {
                    (x >> 26) as u8 + 100
                }
            })
            .collect();
        for reverse in [false, true] {
            assert_eq!(deflate_strip(&data, reverse, 1), deflate_strip_any(&data, reverse, 1), "reverse {reverse}");
        }
    }
}
