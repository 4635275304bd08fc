//! Which SIMD level the hot paths may use: `Scalar` (the portable loops), `Avx2` (AVX2, FMA,
//! SSSE3) or `Avx512` (AVX-512 F and DQ as well), never more than the CPU has. The level is
//! taken from the `ECHOVOX_SIMD` environment variable (`scalar`, `avx2`, `avx512`) on first use
//! unless [`set_level`] was called; every level gives the same bits, only the speed differs.

use std::sync::atomic::{AtomicU8, Ordering};

use crate::error::{CoreError, Result};

/// A dispatch level, ordered from the least to the most.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Scalar = 0,
    Avx2 = 1,
    Avx512 = 2,
}

impl Level {
    pub fn name(self) -> &'static str {
        match self {
            Level::Scalar => "scalar",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    /// The level named `s` (`scalar`, `avx2`, `avx512`, any case).
    pub fn parse(s: &str) -> Result<Level> {
        match s.trim().to_ascii_lowercase().as_str() {
            "scalar" => Ok(Level::Scalar),
            "avx2" => Ok(Level::Avx2),
            "avx512" => Ok(Level::Avx512),
            other => Err(CoreError::new(format!("ECHOVOX_SIMD must be scalar, avx2 or avx512, got {other:?}"))),
        }
    }

    #[inline]
    fn from_u8(v: u8) -> Level {
        match v {
            0 => Level::Scalar,
            1 => Level::Avx2,
            _ => Level::Avx512,
        }
    }
}

const UNSET: u8 = u8::MAX;
static CHOSEN: AtomicU8 = AtomicU8::new(UNSET);

/// The most this CPU supports.
pub fn best() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        if avx2 && std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512dq") {
            return Level::Avx512;
        }
        if avx2 {
            return Level::Avx2;
        }
    }
    Level::Scalar
}

/// Caps the level at `wanted` (and at what the CPU has); returns the level that runs.
pub fn set_level(wanted: Level) -> Level {
    let l = wanted.min(best());
    CHOSEN.store(l as u8, Ordering::Relaxed);
    l
}

/// The level that runs.
#[inline]
pub fn level() -> Level {
    let v = CHOSEN.load(Ordering::Relaxed);
    if v != UNSET {
        return Level::from_u8(v);
    }
    first_level()
}

/// The level on first use: `ECHOVOX_SIMD`'s, or the best.
#[cold]
#[inline(never)]
fn first_level() -> Level {
    let wanted = std::env::var("ECHOVOX_SIMD").ok().and_then(|s| Level::parse(&s).ok()).unwrap_or(Level::Avx512);
    set_level(wanted)
}

#[cfg(target_arch = "x86_64")]
macro_rules! feature {
    ($name:ident, $feature:tt, $min:expr) => {
        /// Whether the hot paths may use this instruction set (the CPU has it and the level allows it).
        #[inline]
        pub fn $name() -> bool {
            level() >= $min && std::arch::is_x86_feature_detected!($feature)
        }
    };
}
#[cfg(target_arch = "x86_64")]
feature!(avx512f, "avx512f", Level::Avx512);
#[cfg(target_arch = "x86_64")]
feature!(avx512dq, "avx512dq", Level::Avx512);
#[cfg(target_arch = "x86_64")]
feature!(avx2, "avx2", Level::Avx2);
#[cfg(target_arch = "x86_64")]
feature!(fma, "fma", Level::Avx2);
#[cfg(target_arch = "x86_64")]
feature!(ssse3, "ssse3", Level::Avx2);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse_and_are_capped_by_the_cpu() {
        assert_eq!(Level::parse(" AVX2 ").unwrap(), Level::Avx2);
        assert!(Level::parse("sse").is_err());
        let before = level();
        assert_eq!(set_level(Level::Scalar), Level::Scalar);
        #[cfg(target_arch = "x86_64")]
        assert!(!avx2() && !fma() && !avx512f());
        assert_eq!(set_level(Level::Avx512), best());
        set_level(before);
    }
}
