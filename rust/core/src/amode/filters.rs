//! The filters of echo detection: second-order Butterworth sections (bilinear transform with
//! prewarping, the coefficients scipy.signal.butter(2, ...) gives) run over several RF lines at
//! once (one lane per line, so the compiler vectorises across lines), and the FIR Hilbert
//! transformer of the analytic-signal envelope.

/// Lines filtered together.
pub const LANES: usize = 8;

/// A second-order section `b0 + b1 z^-1 + b2 z^-2 / (1 + a1 z^-1 + a2 z^-2)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Biquad {
    pub b: [f64; 3],
    pub a: [f64; 2],
}

impl Biquad {
    /// The identity (a filter that is off).
    pub fn pass() -> Self {
        Biquad { b: [1.0, 0.0, 0.0], a: [0.0, 0.0] }
    }

    /// A Butterworth section of quality `q` (1/sqrt 2: the whole second-order filter).
    fn section(cutoff: f64, rate: f64, high: bool, q: f64) -> Self {
        let k = (std::f64::consts::PI * cutoff / rate).tan();
        let d = 1.0 + k / q + k * k;
        let a = [2.0 * (k * k - 1.0) / d, (1.0 - k / q + k * k) / d];
        let b = if high { [1.0 / d, -2.0 / d, 1.0 / d] } else { [k * k / d, 2.0 * k * k / d, k * k / d] };
        Biquad { b, a }
    }

    /// Second-order Butterworth low-pass at `cutoff` Hz for samples at `rate` Hz.
    pub fn lowpass(cutoff: f64, rate: f64) -> Self {
        Self::section(cutoff, rate, false, std::f64::consts::FRAC_1_SQRT_2)
    }

    /// Second-order Butterworth high-pass at `cutoff` Hz for samples at `rate` Hz.
    pub fn highpass(cutoff: f64, rate: f64) -> Self {
        Self::section(cutoff, rate, true, std::f64::consts::FRAC_1_SQRT_2)
    }

    /// The two sections of the fourth-order Butterworth low-pass (in series).
    pub fn lowpass4(cutoff: f64, rate: f64) -> [Self; 2] {
        let q = |k: f64| 1.0 / (2.0 * (k * std::f64::consts::PI / 8.0).cos());
        [Self::section(cutoff, rate, false, q(1.0)), Self::section(cutoff, rate, false, q(3.0))]
    }
}

/// A second-order section with its gain taken out, `(1 + c1 z^-1 + z^-2) / (1 + a1 z^-1 + a2
/// z^-2)`: every Butterworth section is `gain` times one (`c1` = -2 for a high-pass, 2 for a
/// low-pass), and in series the gains combine into one multiplication. The running form
/// `y = x + s1; s1 = (c1 x + s2) - a1 y; s2 = x - a2 y` takes four operations instead of five.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unit {
    pub c1: f64,
    pub a: [f64; 2],
}

impl Unit {
    /// The identity: `(1 + z^-2) / (1 + z^-2)` with its states exactly zero throughout
    /// (`s2 = x - 1 y = 0` and `s1 = 0 x + s2 - 0 y = 0`), so that `y = x` exactly.
    pub fn identity() -> Self {
        Unit { c1: 0.0, a: [0.0, 1.0] }
    }
}

impl Biquad {
    /// This section as `gain` times a [`Unit`] section, if it has that form (b = b0 (1, +-2,
    /// 1), as every Butterworth section designed here).
    pub fn unit(&self) -> Option<(f64, Unit)> {
        let [b0, b1, b2] = self.b;
        (b0 != 0.0 && b2 == b0 && (b1 == 2.0 * b0 || b1 == -2.0 * b0)).then(|| (b0, Unit { c1: b1 / b0, a: self.a }))
    }
}

/// The state of one biquad over `LANES` lines (transposed direct form II, zero initial state).
#[derive(Clone, Copy)]
pub struct Lanes {
    pub s1: [f64; LANES],
    pub s2: [f64; LANES],
}

impl Lanes {
    pub fn new() -> Self {
        Lanes { s1: [0.0; LANES], s2: [0.0; LANES] }
    }

    /// Filters one sample of every lane in place, with fused multiply-adds (one rounding
    /// each, as the vector loops do it):
    /// `y = b0 x + s1; s1 = (b1 x + s2) - a1 y; s2 = b2 x - a2 y`.
    #[inline(always)]
    pub fn step(&mut self, f: &Biquad, x: &mut [f64; LANES]) {
        // one operation over all lanes at a time (what vectorises cleanly)
        let mut y = [0.0; LANES];
        for l in 0..LANES {
            y[l] = f.b[0].mul_add(x[l], self.s1[l]);
        }
        for l in 0..LANES {
            self.s1[l] = (-f.a[0]).mul_add(y[l], f.b[1].mul_add(x[l], self.s2[l]));
        }
        for l in 0..LANES {
            self.s2[l] = (-f.a[1]).mul_add(y[l], f.b[2] * x[l]);
        }
        *x = y;
    }
}

impl Lanes {
    /// Filters one sample of every lane in place through a [`Unit`] section, with fused
    /// multiply-adds as the vector loops do it: `y = x + s1; s1 = (c1 x + s2) - a1 y;
    /// s2 = x - a2 y`.
    #[inline(always)]
    pub fn unit_step(&mut self, f: &Unit, x: &mut [f64; LANES]) {
        let mut y = [0.0; LANES];
        for l in 0..LANES {
            y[l] = x[l] + self.s1[l];
        }
        for l in 0..LANES {
            self.s1[l] = (-f.a[0]).mul_add(y[l], f.c1.mul_add(x[l], self.s2[l]));
        }
        for l in 0..LANES {
            self.s2[l] = (-f.a[1]).mul_add(y[l], x[l]);
        }
        *x = y;
    }
}

impl Default for Lanes {
    fn default() -> Self {
        Self::new()
    }
}

/// Taps `h[0..=2 half]` of the FIR Hilbert transformer centred at `half`: `2 / (pi k)` at odd
/// offsets `k`, zero at even ones, under a Hamming window.
pub fn hilbert_taps(half: usize) -> Vec<f64> {
    let n = 2 * half + 1;
    (0..n)
        .map(|i| {
            let k = i as i64 - half as i64;
            if k % 2 == 0 {
                0.0
            } else {
                let w = 0.54 + 0.46 * (std::f64::consts::PI * k as f64 / (half as f64 + 1.0)).cos();
                2.0 / (std::f64::consts::PI * k as f64) * w
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn butterworth_sections_have_the_right_gains() {
        let rate = 50e6;
        for (f, high) in [(Biquad::lowpass(1e6, rate), false), (Biquad::highpass(3.5e6, rate), true)] {
            // gain at frequency nu: |B(e^iw)| / |A(e^iw)|
            let gain = |nu: f64| {
                let w = 2.0 * std::f64::consts::PI * nu / rate;
                let (c1, s1, c2, s2) = (w.cos(), w.sin(), (2.0 * w).cos(), (2.0 * w).sin());
                let num = ((f.b[0] + f.b[1] * c1 + f.b[2] * c2).powi(2) + (f.b[1] * s1 + f.b[2] * s2).powi(2)).sqrt();
                let den = ((1.0 + f.a[0] * c1 + f.a[1] * c2).powi(2) + (f.a[0] * s1 + f.a[1] * s2).powi(2)).sqrt();
                num / den
            };
            let cut = if high { 3.5e6 } else { 1e6 };
            assert!((gain(cut) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9, "-3 dB at the cutoff");
            if high {
                assert!(gain(0.0) < 1e-12 && (gain(rate / 2.0 - 1.0) - 1.0).abs() < 1e-6);
            } else {
                assert!((gain(0.0) - 1.0).abs() < 1e-12 && gain(10e6) < 0.011);
            }
        }
    }

    #[test]
    fn the_fourth_order_low_pass_is_butterworth() {
        let rate = 50e6;
        let [f, g] = Biquad::lowpass4(1e6, rate);
        let gain = |nu: f64| {
            let w = 2.0 * std::f64::consts::PI * nu / rate;
            [f, g]
                .iter()
                .map(|f| {
                    let (c1, s1, c2, s2) = (w.cos(), w.sin(), (2.0 * w).cos(), (2.0 * w).sin());
                    let num =
                        ((f.b[0] + f.b[1] * c1 + f.b[2] * c2).powi(2) + (f.b[1] * s1 + f.b[2] * s2).powi(2)).sqrt();
                    let den = ((1.0 + f.a[0] * c1 + f.a[1] * c2).powi(2) + (f.a[0] * s1 + f.a[1] * s2).powi(2)).sqrt();
                    num / den
                })
                .product::<f64>()
        };
        assert!((gain(1e6) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9);
        assert!((gain(0.0) - 1.0).abs() < 1e-12);
        // 80 dB per decade, a little more from the bilinear warp
        assert!(gain(10e6) < 1.1e-4, "{}", gain(10e6));
    }

    #[test]
    fn unit_sections_filter_as_their_biquads_and_the_identity_is_exact() {
        let mut rng = 7u64;
        let x: Vec<f64> = (0..500)
            .map(|_| {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        let rate = 50e6;
        for f in [
            Biquad::highpass(3.5e6, rate),
            Biquad::lowpass(1e6, rate),
            Biquad::lowpass4(1e6, rate)[0],
            Biquad::lowpass4(1e6, rate)[1],
        ] {
            let (gain, u) = f.unit().expect("a Butterworth section has the unit form");
            let (mut a, mut b) = (Lanes::new(), Lanes::new());
            for &v in &x {
                let (mut p, mut q) = ([v; LANES], [v; LANES]);
                a.step(&f, &mut p);
                b.unit_step(&u, &mut q);
                assert!((p[0] - gain * q[0]).abs() <= 1e-12 * (1.0 + p[0].abs()), "{f:?}: {} vs {}", p[0], gain * q[0]);
            }
        }
        assert!(Biquad::pass().unit().is_none());
        let mut id = Lanes::new();
        for &v in &x {
            let mut p = [v * 1e3; LANES];
            id.unit_step(&Unit::identity(), &mut p);
            assert_eq!(p[0], v * 1e3);
            assert_eq!((id.s1[0], id.s2[0]), (0.0, 0.0));
        }
    }

    #[test]
    fn the_hilbert_transformer_turns_a_cosine_into_a_sine() {
        let h = hilbert_taps(15);
        let (rate, nu) = (50e6, 7.5e6);
        let x: Vec<f64> = (0..200).map(|n| (2.0 * std::f64::consts::PI * nu * n as f64 / rate).cos()).collect();
        for n in 40..160 {
            let y: f64 = (0..h.len()).map(|i| h[i] * x[n + 15 - i]).sum();
            let want = (2.0 * std::f64::consts::PI * nu * n as f64 / rate).sin();
            assert!((y - want).abs() < 0.01, "{y} vs {want}");
        }
    }
}
