//! PLUS's fixed-point number (32-bit, 14 fractional bits) and its fast floor / round, as its
//! default "FULL" optimisation computes pixel positions. Only the PLUS-compatible path uses
//! these; they reproduce that arithmetic bit for bit (including its wrapping on overflow and
//! the 2^-17 tolerance of its floor and round).

/// Fixed-point value: `raw / 2^14`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Default)]
pub struct Fixed(pub i32);

const POINT: u32 = 14;
const ONE: i32 = 1 << POINT;
/// 1.5 * 2^(52 - 14): adding it leaves `x * 2^14`, rounded to nearest even, in the low word.
const MAGIC: f64 = 412_316_860_416.0;
/// Tolerance of PLUS's floor and round (2^-17).
const FLOOR_TOL: f64 = 7.629_394_531_25e-06;
const FLOOR_OFFSET: f64 = 103_079_215_104.0 + FLOOR_TOL;
const ROUND_OFFSET: f64 = 103_079_215_104.5 + FLOOR_TOL;
const INT_OFFSET: i64 = 103_079_215_104;

// add, sub, mul and div spelled as methods, as PLUS's fixed-point helpers are (its multiply is not exact, so the
// operators would read as the ordinary arithmetic they are not).
#[allow(clippy::should_implement_trait)]
impl Fixed {
    pub const ZERO: Fixed = Fixed(0);

    #[inline]
    pub fn from_f64(x: f64) -> Fixed {
        Fixed(((x + MAGIC).to_bits() as u32) as i32)
    }

    #[inline]
    pub fn from_int(x: i32) -> Fixed {
        Fixed(x.wrapping_shl(POINT))
    }

    #[inline]
    pub fn to_f64(self) -> f64 {
        self.0 as f64 * (1.0 / ONE as f64)
    }

    /// C++ `int(fixed)`: truncation towards zero.
    #[inline]
    pub fn to_int(self) -> i32 {
        if self.0 >= 0 {
            self.0 >> POINT
        } else {
            (self.0 + (ONE - 1)) >> POINT
        }
    }

    #[inline]
    pub fn add(self, o: Fixed) -> Fixed {
        Fixed(self.0.wrapping_add(o.0))
    }

    #[inline]
    pub fn sub(self, o: Fixed) -> Fixed {
        Fixed(self.0.wrapping_sub(o.0))
    }

    /// `fixed * fixed` (PLUS's fast multiply, which assumes the product is below 2).
    #[inline]
    pub fn mul(self, o: Fixed) -> Fixed {
        Fixed((self.0.wrapping_mul(o.0).wrapping_add(1 << (POINT - 1))) >> POINT)
    }

    /// `fixed * int` and `int * fixed`: the raw value times the integer.
    #[inline]
    pub fn mul_int(self, k: i32) -> Fixed {
        Fixed(self.0.wrapping_mul(k))
    }

    /// `fixed / fixed`.
    #[inline]
    pub fn div(self, o: Fixed) -> Fixed {
        Fixed::from_f64(self.0 as f64 / o.0 as f64)
    }
}

/// PLUS's `igsioMath::Floor(double)` on 64-bit machines: floor with a tolerance of 2^-17.
#[inline]
pub fn plus_floor(x: f64) -> i32 {
    ((x + FLOOR_OFFSET) as i64 - INT_OFFSET) as i32
}

/// PLUS's `igsioMath::Round(double)`: round half up, with a tolerance of 2^-17.
#[inline]
pub fn plus_round(x: f64) -> i32 {
    ((x + ROUND_OFFSET) as i64 - INT_OFFSET) as i32
}

/// `igsioMath::Round(fixed)`, which converts to double first. For a fixed-point value the
/// tolerance has no effect: the offset constant rounds to 103079215104.5 exactly (2^-17 is
/// half an ulp there and rounds to even) and `k / 2^14 + offset` is exact, so the result is
/// `floor(k / 2^14 + 1/2)` = `(k + 2^13) >> 14`. `round_fixed_reference` below is the
/// literal form; a test checks they agree.
#[inline]
pub fn round_fixed(x: Fixed) -> i32 {
    ((x.0 as i64 + (1 << (POINT - 1))) >> POINT) as i32
}

/// `igsioMath::Floor(fixed, fraction)`: the integer part `k >> 14` (see `round_fixed`) and the
/// fraction.
#[inline]
pub fn floor_fixed(x: Fixed) -> (i32, Fixed) {
    let i = x.0 >> POINT;
    (i, Fixed(x.0 & (ONE - 1)))
}

#[cfg(test)]
fn round_fixed_reference(x: Fixed) -> i32 {
    plus_round(x.to_f64())
}

#[cfg(test)]
fn floor_fixed_reference(x: Fixed) -> (i32, Fixed) {
    let i = plus_floor(x.to_f64());
    (i, x.sub(Fixed::from_int(i)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_round_half_to_even() {
        assert_eq!(Fixed::from_f64(1.0).0, 16384);
        assert_eq!(Fixed::from_f64(-1.0).0, -16384);
        assert_eq!(Fixed::from_f64(0.5 / 16384.0).0, 0); // tie to even
        assert_eq!(Fixed::from_f64(1.5 / 16384.0).0, 2);
        assert_eq!(Fixed::from_f64(0.125).0, 2048);
        assert_eq!(Fixed(-16385).to_int(), -1);
        assert_eq!(Fixed(-16383).to_int(), 0);
    }

    #[test]
    fn tolerant_floor_and_round() {
        assert_eq!(plus_floor(2.999995), 3); // within 2^-17 of 3
        assert_eq!(plus_floor(2.99), 2);
        assert_eq!(plus_floor(-0.5), -1);
        assert_eq!(plus_round(2.5), 3);
        assert_eq!(plus_round(-2.5), -2);
        assert_eq!(plus_round(2.4999999), 3);
        let (i, f) = floor_fixed(Fixed::from_f64(3.25));
        assert_eq!((i, f.0), (3, 4096));
    }

    #[test]
    fn integer_round_and_floor_equal_plus_double_forms() {
        let mut k: i64 = i32::MIN as i64;
        // every value near the integers and half-integers, and a sweep over the whole range
        let special = (-70_000i64..70_000).flat_map(|i| [i * 8192 - 1, i * 8192, i * 8192 + 1]);
        let sweep = std::iter::from_fn(move || {
            k += 65_537;
            (k < i32::MAX as i64).then_some(k)
        });
        for raw in special.chain(sweep) {
            let x = Fixed(raw as i32);
            assert_eq!(round_fixed(x), round_fixed_reference(x), "{raw}");
            assert_eq!(floor_fixed(x), floor_fixed_reference(x), "{raw}");
        }
    }

    #[test]
    fn arithmetic() {
        let a = Fixed::from_f64(0.75);
        let b = Fixed::from_f64(0.5);
        assert_eq!(a.mul(b), Fixed::from_f64(0.375));
        assert_eq!(a.mul_int(256).to_f64(), 192.0);
        assert_eq!(a.div(b), Fixed::from_f64(1.5));
    }
}
