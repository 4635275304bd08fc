//! A fast deterministic hasher for maps keyed by small integers or float bits (vertex
//! positions, edges, grid cells): one multiply and rotate per word, the same hash on every
//! run (no random state: these maps hold no untrusted keys). SipHash, the standard map's
//! default, cost more than the rest of a surface model's normals.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A HashMap with [`FastHasher`].
pub type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<FastHasher>>;

/// Multiply-rotate hashing of each word written (the scheme of rustc's FxHasher).
#[derive(Default, Clone, Copy)]
pub struct FastHasher(u64);

const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl FastHasher {
    #[inline]
    fn add(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(SEED);
    }
}

impl Hasher for FastHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.add(u64::from_le_bytes(word));
        }
    }
    #[inline]
    fn write_u32(&mut self, v: u32) {
        self.add(v as u64);
    }
    #[inline]
    fn write_u64(&mut self, v: u64) {
        self.add(v);
    }
    #[inline]
    fn write_i64(&mut self, v: i64) {
        self.add(v as u64);
    }
    #[inline]
    fn write_usize(&mut self, v: usize) {
        self.add(v as u64);
    }
    #[inline]
    fn finish(&self) -> u64 {
        // the high bits spread into the low ones the table indexes by
        self.0 ^ (self.0 >> 29)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_keys_hash_alike_and_near_keys_apart() {
        let mut m: FastMap<[u64; 3], u32> = FastMap::default();
        for i in 0..10_000u64 {
            m.insert([i, i * 3, 7], i as u32);
        }
        assert_eq!(m.len(), 10_000);
        assert!((0..10_000u64).all(|i| m[&[i, i * 3, 7]] == i as u32));
        let h = |k: (u32, u32)| {
            let mut s = FastHasher::default();
            std::hash::Hash::hash(&k, &mut s);
            s.finish()
        };
        assert_eq!(h((3, 4)), h((3, 4)));
        assert_ne!(h((3, 4)), h((4, 3)));
    }
}
