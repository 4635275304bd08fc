//! Lossless compression of image frames for recordings: raw deflate in byte-aligned strips,
//! compressed in parallel, whose concatenation is one valid deflate stream (each strip ends with
//! a full flush and none is final). A recording appends these chunks frame by frame and closes
//! the stream once, with an empty final block and the Adler-32 of all the pixels, so a PLUS
//! sequence is finished without recompressing anything.

use rayon::prelude::*;

use crate::error::{CoreError, Result};

/// Input bytes per deflate block: each block gets Huffman codes fitted to its own bytes.
const BLOCK: usize = 1 << 16;
/// The literal/length alphabet (256 literals, end of block, 29 length codes).
const LITLEN: usize = 286;
const END_OF_BLOCK: usize = 256;
/// The order in which deflate stores the code-length code's lengths.
const CL_ORDER: [usize; 19] = [16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15];
const LENGTH_BASE: [u16; 29] = [3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258];
const LENGTH_EXTRA: [u8; 29] = [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0];

/// Bits packed least significant first, as deflate stores them, into a buffer kept 8 bytes
/// ahead of what is written so that whole bytes leave the accumulator with one store.
struct BitWriter {
    out: Vec<u8>,
    pos: usize,
    acc: u64,
    n: u32,
}

impl BitWriter {
    fn with_capacity(bytes: usize) -> Self {
        BitWriter { out: vec![0; bytes + 16], pos: 0, acc: 0, n: 0 }
    }

    /// Room for at least ``bytes`` more bytes.
    fn reserve(&mut self, bytes: usize) {
        if self.pos + bytes + 16 > self.out.len() {
            self.out.resize((self.pos + bytes + 16).max(2 * self.out.len()), 0);
        }
    }

    /// Adds up to 56 - n bits (callers add at most 32 between flushes).
    #[inline(always)]
    fn put(&mut self, bits: u64, len: u32) {
        self.acc |= bits << self.n;
        self.n += len;
    }

    /// Moves the accumulator's whole bytes to the buffer.
    #[inline(always)]
    fn flush(&mut self) {
        self.out[self.pos..self.pos + 8].copy_from_slice(&self.acc.to_le_bytes());
        let bytes = self.n / 8;
        self.pos += bytes as usize;
        self.acc = if bytes == 8 { 0 } else { self.acc >> (8 * bytes) };
        self.n -= 8 * bytes;
    }

    fn put_flush(&mut self, bits: u64, len: u32) {
        self.put(bits, len);
        self.flush();
    }

    /// Pads to a byte boundary and returns the bytes written.
    fn finish(mut self) -> Vec<u8> {
        self.flush();
        if self.n > 0 {
            self.out[self.pos] = self.acc as u8;
            self.pos += 1;
        }
        self.out.truncate(self.pos);
        self.out
    }
}

/// Huffman code lengths (at most ``limit`` bits) for ``freq``; symbols of frequency 0 get 0.
/// With one used symbol it gets length 1 (and a second one is added where the code must be
/// complete, see ``complete``).
fn code_lengths(freq: &[u32], limit: u8, complete: bool) -> Vec<u8> {
    let mut f: Vec<u64> = freq.iter().map(|&v| v as u64).collect();
    let used = f.iter().filter(|&&v| v > 0).count();
    if used == 0 {
        return vec![0; f.len()];
    }
    if used == 1 && complete {
        let other = if f[0] == 0 { 0 } else { 1 };
        f[other] = 1;
    }
    loop {
        let lengths = huffman(&f);
        if lengths.iter().all(|&l| l <= limit) {
            return lengths;
        }
        for v in f.iter_mut().filter(|v| **v > 0) {
            *v = (*v >> 1) | 1; // flatten the distribution until the deepest code fits
        }
    }
}

/// Unlimited Huffman code lengths by the classic merge of the two least frequent nodes.
fn huffman(freq: &[u64]) -> Vec<u8> {
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    let mut parent: Vec<usize> = Vec::with_capacity(2 * freq.len());
    let mut heap = BinaryHeap::new();
    let mut leaves = Vec::new();
    for (s, &v) in freq.iter().enumerate() {
        if v > 0 {
            leaves.push(s);
            heap.push(Reverse((v, parent.len())));
            parent.push(usize::MAX);
        }
    }
    let mut lengths = vec![0u8; freq.len()];
    if leaves.len() == 1 {
        lengths[leaves[0]] = 1;
        return lengths;
    }
    while heap.len() > 1 {
        let Reverse((a, i)) = heap.pop().unwrap();
        let Reverse((b, j)) = heap.pop().unwrap();
        let k = parent.len();
        parent.push(usize::MAX);
        parent[i] = k;
        parent[j] = k;
        heap.push(Reverse((a + b, k)));
    }
    for (leaf, &s) in leaves.iter().enumerate() {
        let (mut depth, mut node) = (0u8, leaf);
        while parent[node] != usize::MAX {
            node = parent[node];
            depth = depth.saturating_add(1);
        }
        lengths[s] = depth;
    }
    lengths
}

/// Canonical codes for ``lengths``, bit-reversed for writing least significant bit first.
fn canonical(lengths: &[u8]) -> Vec<u16> {
    let mut count = [0u16; 16];
    for &l in lengths {
        count[l as usize] += 1;
    }
    count[0] = 0;
    let mut next = [0u16; 16];
    let mut code = 0u16;
    for bits in 1..16 {
        code = (code + count[bits - 1]) << 1;
        next[bits] = code;
    }
    lengths
        .iter()
        .map(|&l| {
            if l == 0 {
                return 0;
            }
            let c = next[l as usize];
            next[l as usize] += 1;
            c.reverse_bits() >> (16 - l as u32)
        })
        .collect()
}

/// One dynamic-Huffman block of ``data`` (not final): literals, and runs of a repeated byte as
/// matches at distance 1 (how image rows of one value compress).
fn write_block(w: &mut BitWriter, data: &[u8], length_code: &[(u16, u8, u16); 259]) {
    // tokens: a literal (< 256) or a run length (3..=258) stored as 256 + length
    let mut tokens: Vec<u16> = Vec::with_capacity(data.len());
    let mut freq = [0u32; LITLEN];
    let mut i = 0;
    while i < data.len() {
        let v = data[i];
        tokens.push(v as u16);
        freq[v as usize] += 1;
        let mut run = 0;
        while run < 258 && i + 1 + run < data.len() && data[i + 1 + run] == v {
            run += 1;
        }
        if run >= 3 {
            tokens.push(256 + run as u16);
            freq[length_code[run].0 as usize] += 1;
            i += 1 + run;
        } else {
            i += 1;
        }
    }
    freq[END_OF_BLOCK] = 1;
    let lit_len = code_lengths(&freq, 15, true);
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
    // header: at most 3 + 14 + 19 * 3 + 287 * 7 bits; data: at most 22 bits a token
    w.reserve(300 + tokens.len() * 3);
    w.put_flush(0b100, 3); // not final, dynamic Huffman
    w.put_flush((LITLEN - 257) as u64 | ((hclen as u64 - 4) << 10), 14); // HLIT, HDIST = 1 code, HCLEN
    for &s in &CL_ORDER[..hclen] {
        w.put_flush(cl_len[s] as u64, 3);
    }
    for &l in lit_len.iter().chain(dist_len.iter()) {
        w.put_flush(cl_code[l as usize] as u64, cl_len[l as usize] as u32);
    }
    // each symbol's code and length in one word: code in the low 16 bits, length above
    let lit: Vec<u32> = lit_code.iter().zip(&lit_len).map(|(&c, &l)| c as u32 | ((l as u32) << 16)).collect();
    let matches: Vec<(u64, u32)> = (0..259)
        .map(|run| {
            let (sym, extra, value) = length_code[run];
            let e = lit[sym as usize];
            let l = e >> 16;
            // the length code, its extra bits, then distance code 0 (one bit, 0)
            ((e & 0xffff) as u64 | ((value as u64) << l), l + extra as u32 + 1)
        })
        .collect();
    for &t in &tokens {
        if t < 256 {
            let e = lit[t as usize];
            w.put((e & 0xffff) as u64, e >> 16);
        } else {
            let (bits, len) = matches[(t - 256) as usize];
            w.put(bits, len);
        }
        w.flush();
    }
    let e = lit[END_OF_BLOCK];
    w.put_flush((e & 0xffff) as u64, e >> 16);
}

/// Raw deflate of one strip ending on a byte boundary (an empty stored block, as a full flush
/// ends), with no final block: strips concatenate into one stream.
fn deflate_strip(data: &[u8]) -> Vec<u8> {
    let mut length_code = [(0u16, 0u8, 0u16); 259];
    for (len, entry) in length_code.iter_mut().enumerate().skip(3) {
        let k = (0..29).rev().find(|&k| LENGTH_BASE[k] as usize <= len).unwrap();
        let k = if len == 258 { 28 } else { k.min(27) };
        *entry = (257 + k as u16, LENGTH_EXTRA[k], (len - LENGTH_BASE[k] as usize) as u16);
    }
    let mut w = BitWriter::with_capacity(data.len() + data.len() / 8 + 64);
    for block in data.chunks(BLOCK) {
        write_block(&mut w, block, &length_code);
    }
    w.put_flush(0, 3); // an empty stored block: not final, type 0, then LEN 0 and NLEN 0xffff
    let mut out = w.finish();
    out.extend_from_slice(&[0x00, 0x00, 0xff, 0xff]);
    out
}

const ADLER_BASE: u32 = 65521;

/// Adler-32 of ``data`` continuing from ``adler`` (1 for a new stream), as zlib computes it.
pub fn adler32(adler: u32, data: &[u8]) -> u32 {
    let (mut a, mut b) = (adler & 0xffff, adler >> 16);
    for block in data.chunks(5552) {
        // 5552 bytes is the most that cannot overflow the 32-bit sums before the reduction
        for &v in block {
            a += v as u32;
            b += a;
        }
        a %= ADLER_BASE;
        b %= ADLER_BASE;
    }
    a | (b << 16)
}

/// The Adler-32 of two byte strings one after the other, from theirs and the second's length.
pub fn adler32_combine(first: u32, second: u32, second_len: usize) -> u32 {
    let base = ADLER_BASE as u64;
    let rem = second_len as u64 % base;
    let (a1, b1) = ((first & 0xffff) as u64, (first >> 16) as u64);
    let (a2, b2) = ((second & 0xffff) as u64, (second >> 16) as u64);
    let a = (a1 + a2 + base - 1) % base;
    let b = (rem * a1 % base + b1 + b2 + base - rem) % base;
    (a as u32) | ((b as u32) << 16)
}

/// A frame's pixels as raw deflate in ``strips`` byte-aligned parts compressed on the rayon pool
/// (Huffman codes fitted to each 64 KiB block, runs of a repeated byte as matches: fast and
/// lossless, not the smallest; ``level`` 1..9 is reserved and checked), concatenated in order
/// (the same bytes whatever the thread count), with
/// the stream's Adler-32 continued from ``adler``. ``reverse_triplets`` stores each 3-byte pixel
/// reversed (OpenCV's BGR frames as RGB) without a copy of the whole frame.
pub fn deflate_frame(data: &[u8], strips: usize, level: u32, reverse_triplets: bool, adler: u32) -> Result<(Vec<u8>, u32)> {
    if !(1..=9).contains(&level) {
        return Err(CoreError::new(format!("level must be 1 to 9, got {level}")));
    }
    if reverse_triplets && data.len() % 3 != 0 {
        return Err(CoreError::new(format!("a frame of 3-byte pixels needs a multiple of 3 bytes, got {}", data.len())));
    }
    let strips = strips.clamp(1, 64);
    let step = (data.len().div_ceil(strips).max(1 << 16)).div_ceil(3) * 3;
    let parts: Vec<&[u8]> = if data.is_empty() { vec![data] } else { data.chunks(step).collect() };
    let done: Result<Vec<(Vec<u8>, u32, usize)>> = parts
        .par_iter()
        .map(|p| {
            let stored;
            let bytes: &[u8] = if reverse_triplets {
                let mut v = vec![0u8; p.len()];
                for (o, px) in v.chunks_exact_mut(3).zip(p.chunks_exact(3)) {
                    o[0] = px[2];
                    o[1] = px[1];
                    o[2] = px[0];
                }
                stored = v;
                &stored
            } else {
                p
            };
            Ok((deflate_strip(bytes), adler32(1, bytes), bytes.len()))
        })
        .collect();
    let done = done?;
    let mut out = Vec::with_capacity(done.iter().map(|d| d.0.len()).sum());
    let mut sum = adler;
    for (chunk, a, len) in done {
        out.extend_from_slice(&chunk);
        sum = adler32_combine(sum, a, len);
    }
    Ok((out, sum))
}

#[cfg(test)]
mod tests {
    use super::*;
    use flate2::{Decompress, FlushDecompress};

    fn inflate(stream: &[u8], size: usize) -> Vec<u8> {
        let mut whole = stream.to_vec();
        whole.extend_from_slice(&[0x03, 0x00]); // an empty final block
        let mut d = Decompress::new(false);
        let mut out = Vec::with_capacity(size + 16);
        let status = d.decompress_vec(&whole, &mut out, FlushDecompress::Finish).unwrap();
        assert_eq!(status, flate2::Status::StreamEnd);
        out
    }

    #[test]
    fn skewed_flat_and_random_blocks_round_trip() {
        // a skewed distribution that needs length limiting, a flat run and every byte value
        let mut data = Vec::new();
        for k in 0..40u32 {
            data.extend(std::iter::repeat_n((k % 256) as u8, 1usize << (k % 18)));
        }
        data.extend(vec![7u8; 100_000]);
        data.extend((0..300_000u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8));
        data.extend([1u8, 2, 2, 2, 2, 3]);
        let (c, _) = deflate_frame(&data, 3, 1, false, 1).unwrap();
        assert_eq!(inflate(&c, data.len()), data);
        let (flat, _) = deflate_frame(&vec![9u8; 1 << 20], 1, 1, false, 1).unwrap();
        assert!(flat.len() < 20_000, "{}", flat.len());
    }

    #[test]
    fn adler32_is_zlibs() {
        assert_eq!(adler32(1, b"Wikipedia"), 0x11E6_0398);
        let data: Vec<u8> = (0..20_000u32).map(|i| (i * 31 % 251) as u8).collect();
        assert_eq!(adler32_combine(adler32(1, &data[..7000]), adler32(1, &data[7000..]), 13_000), adler32(1, &data));
    }

    #[test]
    fn strips_concatenate_into_one_stream() {
        let mut data = vec![0u8; 1_000_003];
        let mut x = 12345u32;
        for (i, v) in data.iter_mut().enumerate() {
            x = x.wrapping_mul(1103515245).wrapping_add(12345);
            *v = if i % 7000 < 3000 { 9 } else { (x >> 24) as u8 };
        }
        let mut expect = data.clone();
        expect.extend_from_slice(&data[..999]);
        let whole = adler32(1, &expect);
        for strips in [1, 2, 3, 8] {
            let (a, sum) = deflate_frame(&data, strips, 1, false, 1).unwrap();
            let (b, sum) = deflate_frame(&data[..999], strips, 1, false, sum).unwrap();
            let two = [a, b].concat();
            assert_eq!(inflate(&two, expect.len()), expect, "strips {strips}");
            assert_eq!(sum, whole, "strips {strips}");
        }
        // BGR pixels stored as RGB
        let (c, sum) = deflate_frame(&data[..999], 3, 1, true, 1).unwrap();
        let rgb: Vec<u8> = data[..999].chunks(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
        assert_eq!(inflate(&c, 999), rgb);
        assert_eq!(sum, adler32(1, &rgb));
        assert!(deflate_frame(&[], 2, 1, false, 1).is_ok());
        assert!(deflate_frame(&data, 2, 0, false, 1).is_err());
        assert!(deflate_frame(&data[..10], 2, 1, true, 1).is_err());
    }
}
