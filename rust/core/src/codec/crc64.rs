//! CRC-64 of ECMA-182 (polynomial 0x42F0E1EBA9EA3693, most significant bit first, initial value
//! 0, no final xor): the checksum of every OpenIGTLink message body. Eight bytes a step through
//! eight tables ("slicing by 8"), so a 500 kB ultrasound frame is checked in well under a
//! millisecond.

const POLY: u64 = 0x42F0_E1EB_A9EA_3693;

const fn tables() -> [[u64; 256]; 8] {
    let mut t = [[0u64; 256]; 8];
    let mut b = 0;
    while b < 256 {
        let mut c = (b as u64) << 56;
        let mut k = 0;
        while k < 8 {
            c = if c >> 63 == 1 { (c << 1) ^ POLY } else { c << 1 };
            k += 1;
        }
        t[0][b] = c;
        b += 1;
    }
    let mut s = 1;
    while s < 8 {
        let mut b = 0;
        while b < 256 {
            let prev = t[s - 1][b];
            t[s][b] = (prev << 8) ^ t[0][(prev >> 56) as usize];
            b += 1;
        }
        s += 1;
    }
    t
}

static TABLES: [[u64; 256]; 8] = tables();

/// The CRC of `data` continued from `crc` (0 for a new message).
pub fn crc64(mut crc: u64, data: &[u8]) -> u64 {
    let t = &TABLES;
    let mut words = data.chunks_exact(8);
    for w in &mut words {
        let x = crc ^ u64::from_be_bytes(w.try_into().unwrap());
        crc = t[7][(x >> 56) as usize]
            ^ t[6][(x >> 48 & 0xff) as usize]
            ^ t[5][(x >> 40 & 0xff) as usize]
            ^ t[4][(x >> 32 & 0xff) as usize]
            ^ t[3][(x >> 24 & 0xff) as usize]
            ^ t[2][(x >> 16 & 0xff) as usize]
            ^ t[1][(x >> 8 & 0xff) as usize]
            ^ t[0][(x & 0xff) as usize];
    }
    for &b in words.remainder() {
        crc = t[0][((crc >> 56) as u8 ^ b) as usize] ^ (crc << 8);
    }
    crc
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit by bit, the definition.
    fn slow(data: &[u8]) -> u64 {
        let mut crc = 0u64;
        for &b in data {
            crc ^= (b as u64) << 56;
            for _ in 0..8 {
                crc = if crc >> 63 == 1 { (crc << 1) ^ POLY } else { crc << 1 };
            }
        }
        crc
    }

    #[test]
    fn the_standard_check_value_and_the_definition() {
        // CRC-64/ECMA-182's check value
        assert_eq!(crc64(0, b"123456789"), 0x6C40_DF5F_0B49_7347);
        assert_eq!(crc64(0, b""), 0);
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 7919 % 251) as u8).collect();
        for n in [1, 7, 8, 9, 15, 16, 17, 100, 1000] {
            assert_eq!(crc64(0, &data[..n]), slow(&data[..n]), "{n} bytes");
        }
        // continued across pieces
        assert_eq!(crc64(crc64(0, &data[..333]), &data[333..]), crc64(0, &data));
    }
}
