//! Adler-32, zlib's checksum, continued across frames and combined across strips.

const ADLER_BASE: u32 = 65521;

/// Adler-32 of ``data`` continuing from ``adler`` (1 for a new stream), as zlib computes it.
/// Sixteen bytes at a time: their sum and their sum weighted 16 down to 1, which vectorise.
pub fn adler32(adler: u32, data: &[u8]) -> u32 {
    adler32_any(adler, data)
}

#[inline(always)]
pub(super) fn adler32_any(adler: u32, data: &[u8]) -> u32 {
    let (mut a, mut b) = (adler & 0xffff, adler >> 16);
    // 5536 = 16 x 346 bytes is the most that cannot overflow the 32-bit sums before the
    // reduction (zlib's bound is 5552)
    for block in data.chunks(5536) {
        let mut groups = block.chunks_exact(16);
        for g in &mut groups {
            let (mut sum, mut weighted) = (0u32, 0u32);
            for (j, &v) in g.iter().enumerate() {
                sum += v as u32;
                weighted += (16 - j as u32) * v as u32;
            }
            b += 16 * a + weighted;
            a += sum;
        }
        for &v in groups.remainder() {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adler32_is_zlibs() {
        assert_eq!(adler32(1, b"Wikipedia"), 0x11E6_0398);
        let data: Vec<u8> = (0..20_000u32).map(|i| (i * 31 % 251) as u8).collect();
        assert_eq!(adler32_combine(adler32(1, &data[..7000]), adler32(1, &data[7000..]), 13_000), adler32(1, &data));
    }

    #[test]
    fn adler32_equals_the_plain_form() {
        let big: Vec<u8> = (0..40_000u32).map(|i| if i % 3 == 0 { 255 } else { (i * 7) as u8 }).collect();
        for (start, len) in [(1u32, 0usize), (1, 15), (1, 17), (0xfff0_fff0, 5536), (7, 5537), (0x1234_5678, 40_000)] {
            let (mut a2, mut b2) = (start & 0xffff, start >> 16);
            for &v in &big[..len] {
                a2 = (a2 + v as u32) % ADLER_BASE;
                b2 = (b2 + a2) % ADLER_BASE;
            }
            assert_eq!(adler32(start, &big[..len]), a2 | (b2 << 16), "{len} bytes from {start:x}");
        }
    }
}
