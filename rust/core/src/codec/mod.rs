//! Lossless compression of image frames for recordings: raw deflate in byte-aligned strips,
//! compressed in parallel, whose concatenation is one valid deflate stream (each strip ends with
//! a full flush and none is final). A recording appends these chunks frame by frame and closes
//! the stream once, with an empty final block and the Adler-32 of all the pixels, so a PLUS
//! sequence is finished without recompressing anything.

mod adler;
mod bits;
mod block;
mod crc64;
mod huffman;
mod scan;

use rayon::prelude::*;

use crate::error::{CoreError, Result};
pub use adler::{adler32, adler32_combine};
use block::deflate_strip;
pub use crc64::crc64;

/// A frame's pixels as raw deflate in ``strips`` byte-aligned parts compressed on the rayon pool
/// (Huffman codes of at most 12 bits fitted to each block of 65,535 bytes, runs of a repeated
/// byte as matches at distance 1: fast and lossless, not the smallest; ``level`` 1..9 is
/// reserved and checked), concatenated in order (the same bytes whatever the thread count),
/// with the stream's Adler-32 continued from ``adler``. ``reverse_triplets`` stores each 3-byte
/// pixel reversed (OpenCV's BGR frames as RGB), a block at a time, without a copy of the frame.
pub fn deflate_frame(
    data: &[u8],
    strips: usize,
    level: u32,
    reverse_triplets: bool,
    adler: u32,
) -> Result<(Vec<u8>, u32)> {
    if !(1..=9).contains(&level) {
        return Err(CoreError::new(format!("level must be 1 to 9, got {level}")));
    }
    if reverse_triplets && !data.len().is_multiple_of(3) {
        return Err(CoreError::new(format!(
            "a frame of 3-byte pixels needs a multiple of 3 bytes, got {}",
            data.len()
        )));
    }
    let strips = strips.clamp(1, 64);
    let step = (data.len().div_ceil(strips).max(1 << 16)).div_ceil(3) * 3;
    let parts: Vec<&[u8]> = if data.is_empty() { vec![data] } else { data.chunks(step).collect() };
    let done: Vec<(Vec<u8>, u32, usize)> = parts
        .par_iter()
        .map(|p| {
            let (chunk, sum) = deflate_strip(p, reverse_triplets, 1);
            (chunk, sum, p.len())
        })
        .collect();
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
