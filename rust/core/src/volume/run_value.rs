//! What a run of pixels accumulates (a leaf module shared by the pixel types and the run loops).

/// What a run of pixels accumulates: an exact integer for integer pixel types, a double for
/// floats.
pub trait RunValue: Copy + PartialOrd + Default + Send + Sync {
    fn weighted(self, w: u32) -> Self;
    fn plus(self, other: Self) -> Self;
    fn minus(self, other: Self) -> Self;
    fn to_f64(self) -> f64;
}

impl RunValue for i64 {
    #[inline(always)]
    fn weighted(self, w: u32) -> Self {
        self * w as i64
    }
    #[inline(always)]
    fn plus(self, other: Self) -> Self {
        self + other
    }
    #[inline(always)]
    fn minus(self, other: Self) -> Self {
        self - other
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
}

impl RunValue for f64 {
    #[inline(always)]
    fn weighted(self, w: u32) -> Self {
        w as f64 * self
    }
    #[inline(always)]
    fn plus(self, other: Self) -> Self {
        self + other
    }
    #[inline(always)]
    fn minus(self, other: Self) -> Self {
        self - other
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
}
