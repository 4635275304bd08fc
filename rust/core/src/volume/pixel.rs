//! Pixel types a volume can hold, with the conversions both arithmetic paths need.

use super::fixed::{round_fixed, Fixed};

/// A scalar pixel type (uint8, int8, uint16, int16, uint32, int32, float32, float64).
pub trait Pixel: Copy + Send + Sync + Default + PartialOrd + std::fmt::Debug + 'static {
    const NAME: &'static str;
    const IS_FLOAT: bool;
    fn to_f64(self) -> f64;
    /// C's conversion from double: truncation towards zero (saturating here where C is undefined).
    fn from_f64_trunc(v: f64) -> Self;
    /// Round half away from zero and clamp to the type's range (floats: unchanged).
    fn from_f64_round(v: f64) -> Self;

    /// PLUS's nearest-neighbour MEAN / IMPORTANCE update of one component, in its C integer
    /// (or float) arithmetic: `(in * weight + out * acc) / new_acc`.
    fn plus_nn_mean(input: Self, out: Self, weight: u16, acc: u16, new_acc: u16) -> Self;
    /// PLUS's trilinear MEAN update in fixed point: `Round((f * in + r * out) / a)` for
    /// integer types; `(float(f) * in + float(r) * out) / float(a)` for floats.
    fn plus_linear_mean(input: Self, out: Self, f: Fixed, r: Fixed, a: Fixed) -> Self;
}

macro_rules! int_pixel {
    ($t:ty, $name:expr, $wide:ty) => {
        impl Pixel for $t {
            const NAME: &'static str = $name;
            const IS_FLOAT: bool = false;
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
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
        }
    };
}

int_pixel!(u8, "uint8", i32);
int_pixel!(i8, "int8", i32);
int_pixel!(u16, "uint16", i64);
int_pixel!(i16, "int16", i64);
int_pixel!(u32, "uint32", i64);
int_pixel!(i32, "int32", i64);

macro_rules! float_pixel {
    ($t:ty, $name:expr) => {
        impl Pixel for $t {
            const NAME: &'static str = $name;
            const IS_FLOAT: bool = true;
            #[inline]
            fn to_f64(self) -> f64 {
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
