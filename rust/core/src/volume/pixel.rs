//! Pixel types a volume can hold, with the conversions both arithmetic paths need.

use super::fixed::{round_fixed, Fixed};

/// A scalar pixel type (uint8, int8, uint16, int16, uint32, int32, float32, float64).
pub trait Pixel: Copy + Send + Sync + Default + PartialOrd + std::fmt::Debug + 'static {
    const NAME: &'static str;
    const IS_FLOAT: bool;
    /// What nearest-neighbour runs accumulate in: exact integers, or doubles for floats.
    type Run: super::run_value::RunValue;
    fn to_f64(self) -> f64;
    fn to_run(self) -> Self::Run;
    /// C's conversion from double: truncation towards zero (saturating here where C is undefined).
    fn from_f64_trunc(v: f64) -> Self;
    /// Round half away from zero and clamp to the type's range (floats: unchanged).
    fn from_f64_round(v: f64) -> Self;

    /// PLUS's nearest-neighbour MEAN / IMPORTANCE update of one component, in its C integer
    /// (or float) arithmetic: `(in * weight + out * acc) / new_acc`.
    fn plus_nn_mean(input: Self, out: Self, weight: u16, acc: u16, new_acc: u16) -> Self;
    /// The same for a full-weight hit on a voxel hit `k` times before (acc = 256 k), where the
    /// update is `(in + out k) / (k + 1)`; 8-bit types replace the division by an exact
    /// multiply-and-shift (see `RECIPROCAL`).
    #[inline]
    fn plus_nn_mean_hits(input: Self, out: Self, k: u16) -> Self {
        Self::plus_nn_mean(input, out, 256, k * 256, (k + 1) * 256)
    }
    /// PLUS's update of a voxel whose accumulation is saturated (above 65279):
    /// `in * (1 / 256) + out * (255 / 256)` in double, truncated. Integer types compute it in
    /// integers, `(in + 255 out) / 256` truncated towards zero, which is the same: both terms
    /// are multiples of 2^-8 below 2^41 in magnitude, so the double sum is exact.
    #[inline]
    fn plus_saturated_blend(input: Self, out: Self) -> Self {
        Self::from_f64_trunc(input.to_f64() * (1.0 / 256.0) + out.to_f64() * (255.0 / 256.0))
    }
    /// PLUS's trilinear MEAN update in fixed point: `Round((f * in + r * out) / a)` for
    /// integer types; `(float(f) * in + float(r) * out) / float(a)` for floats.
    fn plus_linear_mean(input: Self, out: Self, f: Fixed, r: Fixed, a: Fixed) -> Self;
}

macro_rules! int_pixel {
    ($t:ty, $name:expr, $wide:ty, fast) => {
        int_pixel!(@impl $t, $name, $wide,
            #[inline]
            fn plus_nn_mean_hits(input: Self, out: Self, k: u16) -> Self {
                // acc <= 65279 means k <= 254, so n = in + out k < 2^16 and d = k + 1 <= 255
                let n = input as u32 + out as u32 * k as u32;
                ((n as u64 * RECIPROCAL[k as usize + 1] as u64) >> 24) as $t
            }
        );
    };
    ($t:ty, $name:expr, $wide:ty) => {
        int_pixel!(@impl $t, $name, $wide,);
    };
    (@impl $t:ty, $name:expr, $wide:ty, $($extra:item)*) => {
        impl Pixel for $t {
            const NAME: &'static str = $name;
            const IS_FLOAT: bool = false;
            type Run = i64;
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn to_run(self) -> i64 {
                self as i64
            }
            #[inline]
            fn from_f64_trunc(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn from_f64_round(v: f64) -> Self {
                v.round() as $t
            }
            #[inline]
            fn plus_nn_mean(input: Self, out: Self, weight: u16, acc: u16, new_acc: u16) -> Self {
                // C promotes to int; 16- and 32-bit pixels use 64 bits here so that they do not wrap
                let num = (input as $wide) * (weight as $wide) + (out as $wide) * (acc as $wide);
                (num / new_acc as $wide) as $t
            }
            #[inline]
            fn plus_linear_mean(input: Self, out: Self, f: Fixed, r: Fixed, a: Fixed) -> Self {
                let num = f.mul_int(input as i32).add(r.mul_int(out as i32));
                round_fixed(num.div(a)) as $t
            }
            #[inline(always)]
            fn plus_saturated_blend(input: Self, out: Self) -> Self {
                ((input as i64 + 255 * out as i64) / 256) as $t
            }
            $($extra)*
        }
    };
}

/// `RECIPROCAL[d] = ceil(2^24 / d)`: for n < 2^16 and 1 <= d <= 255, `(n * RECIPROCAL[d]) >> 24`
/// is exactly `n / d` (the rounding excess `n * (RECIPROCAL[d] * d - 2^24)` stays below 2^24).
static RECIPROCAL: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut d = 1;
    while d < 256 {
        t[d] = (1u64 << 24).div_ceil(d as u64) as u32;
        d += 1;
    }
    t
};

int_pixel!(u8, "uint8", i32, fast);
int_pixel!(i8, "int8", i32);

#[cfg(test)]
mod tests {
    use super::*;

    fn blend_reference<T: Pixel>(input: T, out: T) -> T {
        T::from_f64_trunc(input.to_f64() * (1.0 / 256.0) + out.to_f64() * (255.0 / 256.0))
    }

    #[test]
    fn integer_saturated_blend_equals_the_double_expression() {
        for input in 0..=255u8 {
            for out in 0..=255u8 {
                assert_eq!(u8::plus_saturated_blend(input, out), blend_reference(input, out), "{input} {out}");
                let (i, o) = (input as i8, out as i8);
                assert_eq!(i8::plus_saturated_blend(i, o), blend_reference(i, o), "{i} {o}");
            }
        }
        let edges16: Vec<i16> = vec![
            i16::MIN,
            i16::MIN + 1,
            -32000,
            -257,
            -256,
            -255,
            -129,
            -128,
            -1,
            0,
            1,
            127,
            255,
            256,
            257,
            32000,
            i16::MAX,
        ];
        for &i in &edges16 {
            for o in (i16::MIN..=i16::MAX).step_by(97).chain(edges16.iter().copied()) {
                assert_eq!(i16::plus_saturated_blend(i, o), blend_reference(i, o), "{i} {o}");
                let (iu, ou) = (i as u16, o as u16);
                assert_eq!(u16::plus_saturated_blend(iu, ou), blend_reference(iu, ou), "{iu} {ou}");
            }
        }
        let edges32 =
            [i32::MIN, i32::MIN + 1, -16777217, -256, -255, -1, 0, 1, 255, 256, 16777217, i32::MAX - 1, i32::MAX];
        for &i in &edges32 {
            for &o in &edges32 {
                assert_eq!(i32::plus_saturated_blend(i, o), blend_reference(i, o), "{i} {o}");
                let (iu, ou) = (i as u32, o as u32);
                assert_eq!(u32::plus_saturated_blend(iu, ou), blend_reference(iu, ou), "{iu} {ou}");
            }
        }
    }

    #[test]
    fn fast_8bit_mean_equals_the_division() {
        for k in 0..=254u16 {
            for out in 0..=255u8 {
                for input in [0u8, 1, 7, 100, 128, 254, 255] {
                    let slow = <u8 as Pixel>::plus_nn_mean(input, out, 256, k * 256, (k + 1) * 256);
                    assert_eq!(<u8 as Pixel>::plus_nn_mean_hits(input, out, k), slow, "k={k} out={out} in={input}");
                }
            }
        }
    }
}
int_pixel!(u16, "uint16", i64);
int_pixel!(i16, "int16", i64);
int_pixel!(u32, "uint32", i64);
int_pixel!(i32, "int32", i64);

macro_rules! float_pixel {
    ($t:ty, $name:expr) => {
        impl Pixel for $t {
            const NAME: &'static str = $name;
            const IS_FLOAT: bool = true;
            type Run = f64;
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn to_run(self) -> f64 {
                self as f64
            }
            #[inline]
            fn from_f64_trunc(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn from_f64_round(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn plus_nn_mean(input: Self, out: Self, weight: u16, acc: u16, new_acc: u16) -> Self {
                (input * weight as $t + out * acc as $t) / new_acc as $t
            }
            #[inline]
            fn plus_linear_mean(input: Self, out: Self, f: Fixed, r: Fixed, a: Fixed) -> Self {
                (f.to_f64() as $t * input + r.to_f64() as $t * out) / a.to_f64() as $t
            }
        }
    };
}

float_pixel!(f32, "float32");
float_pixel!(f64, "float64");
