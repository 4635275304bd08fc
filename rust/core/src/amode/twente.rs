//! The University of Twente lab's bone-echo detection (its MATLAB toolbox,
//! dennisaprilla/amodeUSprocess_toolbox, as it made the detections it published), so that a
//! recording processed here gives the lab's own depths.
//!
//! Per transducer, only the samples of its depth window are processed (the window clipped
//! first, so the filters' edges lie at the window's bounds):
//!
//! 1. a second-order Chebyshev type I high-pass (3.5 MHz, 0.2 dB ripple) run forward and
//!    backward as MATLAB's `filtfilt` does: odd reflection of 6 samples at each end (three
//!    times the order), each pass started from the steady state of its first sample;
//! 2. the RMS envelope of MATLAB's `envelope(x, 30, 'rms')`: the line's mean removed, the root
//!    of the mean square over a window of 30 samples (14 before, the sample, 15 after; fewer
//!    at the ends, where the window is cut), the mean added back;
//! 3. a second-order Chebyshev type I low-pass (10 MHz, 0.3 dB ripple) of the envelope, run
//!    forward and backward the same way;
//! 4. the highest local maximum (MATLAB's `findpeaks`: a sample above its predecessor and not
//!    below its successor, a flat top counted at its first sample; the first of equal
//!    maxima). Its value is the lab's "sharpness"; its depth the window's lower bound plus
//!    its 1-based position in the window times the depth step, as the lab reports it.
//!
//! The lab's windows are in mm: samples `floor(lo / step + 1)` to `floor(hi / step + 1)`
//! (1-based, both included). On the lab's two published test2 recordings (1,189 frames x 30
//! transducers) this gives every one of its depths exactly (tests/test_twente.py).

use super::filters::Biquad;
use super::zero_phase::filtfilt_padded;
use crate::error::{CoreError, Result};

/// MATLAB's `filtfilt` edge for one second-order section: three times the order.
pub const EDGE: usize = 6;
/// The lab's RMS envelope window (samples).
pub const RMS_WINDOW: usize = 30;

/// A second-order Chebyshev type I section with `ripple` dB in the pass band up to (low-pass)
/// or from (high-pass) `edge` Hz, for samples at `rate` Hz: the analog prototype's poles,
/// the band edge prewarped, the bilinear transform (the coefficients of
/// `scipy.signal.cheby1(2, ripple, edge, btype, fs=rate)`, and of MATLAB's `designfilt` with
/// `FilterOrder` 2, `PassbandFrequency` and `PassbandRipple`).
pub fn cheby1(ripple: f64, edge: f64, rate: f64, high: bool) -> Biquad {
    let eps = (10f64.powf(0.1 * ripple) - 1.0).sqrt();
    let mu = (1.0 / eps).asinh() / 2.0;
    // the prototype's poles -sinh(mu +- i pi/4): re +- i im
    let (s, c) = std::f64::consts::FRAC_PI_4.sin_cos();
    let (re, im) = (-mu.sinh() * c, mu.cosh() * s);
    // |p|^2 is the product of the poles; the gain of an even order is divided by sqrt(1 + eps^2)
    let mag2 = re * re + im * im;
    let mut k = mag2 / (1.0 + eps * eps).sqrt();
    // band edge prewarped for the bilinear transform at fs = 2 (scipy's normalisation)
    let fs2 = 4.0;
    let w = fs2 * (std::f64::consts::PI * edge / rate).tan();
    // the analog poles (and zeros) after the low-pass or high-pass transformation
    let (pre, pim, zeros_at_origin) = if high {
        // p -> w / p; k -> k / prod(-p) (= k / |p|^2 for conjugate poles); two zeros at 0
        k /= mag2;
        (w * re / mag2, -w * im / mag2, true)
    } else {
        k *= w * w;
        (w * re, w * im, false)
    };
    // bilinear: p -> (fs2 + p) / (fs2 - p); zeros at 0 -> 1, missing zeros -> -1
    let (nr, ni) = (fs2 + pre, pim);
    let (dr, di) = (fs2 - pre, -pim);
    let d2 = dr * dr + di * di;
    let (zr, zi) = ((nr * dr + ni * di) / d2, (ni * dr - nr * di) / d2);
    // k * prod(fs2 - z) / prod(fs2 - p)
    let num = if zeros_at_origin { fs2 * fs2 } else { 1.0 };
    let kd = k * num / d2;
    let a = [-2.0 * zr, zr * zr + zi * zi];
    let b = if zeros_at_origin { [kd, -2.0 * kd, kd] } else { [kd, 2.0 * kd, kd] };
    Biquad { b, a }
}

/// One transducer's window: its first sample (0-based), its length, its lower bound (mm).
#[derive(Clone, Copy, Debug)]
struct Window {
    first: usize,
    len: usize,
    lower: f64,
}

/// The lab's detection for frames of `lines` x `samples`.
pub struct TwenteDetector {
    highpass: Biquad,
    lowpass: Biquad,
    step: f64,
    samples: usize,
    windows: Vec<Window>,
    // scratch, reused between lines
    line: Vec<f64>,
    filtered: Vec<f64>,
    envelope: Vec<f64>,
    pad: Vec<f64>,
}

/// One transducer's echo: the depth (mm, NaN when the window has no local maximum) and the
/// envelope's value there (0 without one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabEcho {
    pub depth: f64,
    pub sharpness: f64,
}

impl TwenteDetector {
    /// `windows` (mm, one per line) at `step` mm per sample (`speed_of_sound / (2 rate)`;
    /// the lab's 1540 m/s at 50 MHz: 0.0154), for lines of `samples` samples at `rate` Hz.
    pub fn new(windows: &[[f64; 2]], samples: usize, rate: f64, step: f64) -> Result<Self> {
        if !(rate.is_finite() && rate > 2.0 * 10e6) {
            return Err(CoreError::new(format!(
                "the lab's method needs a sampling rate above 20 MHz (its 10 MHz low-pass), got {rate} Hz"
            )));
        }
        if !(step.is_finite() && step > 0.0) {
            return Err(CoreError::new(format!("the depth step must be > 0 mm, got {step}")));
        }
        if windows.is_empty() {
            return Err(CoreError::new("the lab's method needs one window per transducer, got none"));
        }
        let mut out = Vec::with_capacity(windows.len());
        for (t, &[lo, hi]) in windows.iter().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo < hi) {
                return Err(CoreError::new(format!(
                    "window {t} must be finite depths with 0 <= lower < upper mm, got [{lo}, {hi}]"
                )));
            }
            // 1-based sample numbers, both included, as the lab computes them
            let (a, b) = ((lo / step + 1.0).floor(), (hi / step + 1.0).floor());
            if b > samples as f64 {
                return Err(CoreError::new(format!(
                    "window {t} [{lo}, {hi}] mm reaches sample {b}, past the line's {samples} samples ({:.3} mm)",
                    samples as f64 * step
                )));
            }
            let len = (b - a) as usize + 1;
            if len <= EDGE {
                return Err(CoreError::new(format!(
                    "window {t} [{lo}, {hi}] mm holds {len} samples; the lab's filters need more than {EDGE}"
                )));
            }
            out.push(Window { first: a as usize - 1, len, lower: lo });
        }
        let longest = out.iter().map(|w| w.len).max().unwrap_or(0);
        Ok(TwenteDetector {
            highpass: cheby1(0.2, 3.5e6, rate, true),
            lowpass: cheby1(0.3, 10e6, rate, false),
            step,
            samples,
            windows: out,
            line: Vec::with_capacity(longest),
            filtered: vec![0.0; longest],
            envelope: vec![0.0; longest],
            pad: Vec::with_capacity(longest + 2 * EDGE),
        })
    }

    /// (lines, samples) of a frame.
    pub fn shape(&self) -> (usize, usize) {
        (self.windows.len(), self.samples)
    }

    /// The envelope of the window's samples (in `self.line`, `len` of them) into
    /// `self.envelope[..len]`.
    fn envelope_of(&mut self, len: usize) {
        let h = &mut self.filtered[..len];
        filtfilt_padded(std::slice::from_ref(&self.highpass), EDGE, &self.line, h, &mut self.pad);
        let mean = h.iter().sum::<f64>() / len as f64;
        // the squares of the centred line (in `line`, no longer needed), then their mean over
        // [i - 14, i + 15] cut at the ends, a running sum (into `filtered`)
        let sq = &mut self.line;
        for (q, v) in sq.iter_mut().zip(h.iter()) {
            *q = (v - mean) * (v - mean);
        }
        let before = (RMS_WINDOW - 1) / 2;
        let after = RMS_WINDOW - 1 - before;
        let mut sum: f64 = sq[..after.min(len - 1) + 1].iter().sum();
        for i in 0..len {
            let (lo, hi) = (i.saturating_sub(before), (i + after).min(len - 1));
            // (a running sum can end a hair below zero where the line is flat)
            h[i] = mean + (sum.max(0.0) / (hi - lo + 1) as f64).sqrt();
            // slide: the sample entering at i + 1 + after, the one leaving at i - before
            if i + 1 + after < len {
                sum += sq[i + 1 + after];
            }
            if i >= before {
                sum -= sq[i - before];
            }
        }
        filtfilt_padded(std::slice::from_ref(&self.lowpass), EDGE, h, &mut self.envelope[..len], &mut self.pad);
    }

    /// The echoes of one frame (`lines * samples` values, line by line) into `out` (one per line).
    pub fn detect<T: super::detect::Sample>(&mut self, frame: &[T], out: &mut [LabEcho]) -> Result<()> {
        let (lines, samples) = self.shape();
        if frame.len() != lines * samples || out.len() != lines {
            return Err(CoreError::new(format!("a frame must hold {lines} x {samples} samples, got {}", frame.len())));
        }
        for t in 0..lines {
            let w = self.windows[t];
            let at = t * samples + w.first;
            self.line.clear();
            self.line.extend(frame[at..at + w.len].iter().map(|v| v.value()));
            if self.line.iter().any(|v| !v.is_finite()) {
                return Err(CoreError::new(format!("line {t} holds a non-finite sample in its window")));
            }
            self.envelope_of(w.len);
            out[t] = match highest_peak(&self.envelope[..w.len]) {
                Some(j) => LabEcho { depth: w.lower + (j + 1) as f64 * self.step, sharpness: self.envelope[j] },
                None => LabEcho { depth: f64::NAN, sharpness: 0.0 },
            };
        }
        Ok(())
    }

    /// The envelope of every line's window (zeros elsewhere) into `envelope` (`lines * samples`).
    pub fn envelopes<T: super::detect::Sample>(&mut self, frame: &[T], envelope: &mut [f64]) -> Result<()> {
        let (lines, samples) = self.shape();
        if frame.len() != lines * samples || envelope.len() != lines * samples {
            return Err(CoreError::new(format!("a frame must hold {lines} x {samples} samples, got {}", frame.len())));
        }
        envelope.fill(0.0);
        for t in 0..lines {
            let w = self.windows[t];
            let at = t * samples + w.first;
            self.line.clear();
            self.line.extend(frame[at..at + w.len].iter().map(|v| v.value()));
            self.envelope_of(w.len);
            envelope[at..at + w.len].copy_from_slice(&self.envelope[..w.len]);
        }
        Ok(())
    }
}

/// The index of the highest local maximum of `x` as MATLAB's `findpeaks` finds them (a rise,
/// then a fall, a flat top counted at its first sample; never the first or the last sample),
/// the first of equal ones; None without one.
pub fn highest_peak(x: &[f64]) -> Option<usize> {
    let n = x.len();
    let mut best: Option<usize> = None;
    let mut i = 1;
    while i + 1 < n {
        if x[i] > x[i - 1] {
            // the end of a flat top beginning at i
            let mut k = i + 1;
            while k < n && x[k] == x[i] {
                k += 1;
            }
            if k < n && x[k] < x[i] && best.is_none_or(|b| x[i] > x[b]) {
                best = Some(i);
            }
            i = k;
        } else {
            i += 1;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peaks_as_findpeaks_finds_them() {
        assert_eq!(highest_peak(&[0.0, 1.0, 0.0]), Some(1));
        // the ends are never peaks
        assert_eq!(highest_peak(&[3.0, 1.0, 2.0]), None);
        assert_eq!(highest_peak(&[1.0, 2.0, 3.0]), None);
        // a flat top at its first sample; a flat top that keeps rising is no peak
        assert_eq!(highest_peak(&[0.0, 2.0, 2.0, 2.0, 1.0]), Some(1));
        assert_eq!(highest_peak(&[0.0, 2.0, 2.0, 3.0, 1.0]), Some(3));
        // the highest; the first of equal ones
        assert_eq!(highest_peak(&[0.0, 1.0, 0.0, 5.0, 0.0, 5.0, 0.0]), Some(3));
        assert_eq!(highest_peak(&[]), None);
    }

    #[test]
    fn the_chebyshev_sections_have_their_ripple_at_the_band_edge() {
        let rate = 50e6;
        let gain = |q: &Biquad, f: f64| {
            let w = 2.0 * std::f64::consts::PI * f / rate;
            let (c1, s1, c2, s2) = (w.cos(), -w.sin(), (2.0 * w).cos(), -(2.0 * w).sin());
            let (nr, ni) = (q.b[0] + q.b[1] * c1 + q.b[2] * c2, q.b[1] * s1 + q.b[2] * s2);
            let (dr, di) = (1.0 + q.a[0] * c1 + q.a[1] * c2, q.a[0] * s1 + q.a[1] * s2);
            ((nr * nr + ni * ni) / (dr * dr + di * di)).sqrt()
        };
        let db = |g: f64| 20.0 * g.log10();
        let hp = cheby1(0.2, 3.5e6, rate, true);
        let lp = cheby1(0.3, 10e6, rate, false);
        // an even order: the gain at the band edge is -ripple, and so is the extreme (DC or Nyquist)
        assert!((db(gain(&hp, 3.5e6)) + 0.2).abs() < 1e-9, "{}", db(gain(&hp, 3.5e6)));
        assert!((db(gain(&lp, 10e6)) + 0.3).abs() < 1e-9, "{}", db(gain(&lp, 10e6)));
        assert!((db(gain(&hp, 25e6)) + 0.2).abs() < 1e-9);
        assert!((db(gain(&lp, 0.0)) + 0.3).abs() < 1e-9);
        assert!(gain(&hp, 0.0) < 1e-12 && gain(&lp, 24.999e6) < 1e-6);
    }

    #[test]
    fn a_window_past_the_line_or_too_short_is_refused() {
        assert!(TwenteDetector::new(&[[2.0, 5.0]], 1500, 50e6, 0.0154).is_ok());
        assert!(TwenteDetector::new(&[[2.0, 30.0]], 1500, 50e6, 0.0154).is_err());
        assert!(TwenteDetector::new(&[[2.0, 2.05]], 1500, 50e6, 0.0154).is_err());
        assert!(TwenteDetector::new(&[[5.0, 2.0]], 1500, 50e6, 0.0154).is_err());
        assert!(TwenteDetector::new(&[[f64::NAN, 2.0]], 1500, 50e6, 0.0154).is_err());
    }

    #[test]
    fn an_echo_in_its_window_is_found_where_its_envelope_peaks() {
        let (rate, step) = (50e6, 0.0154);
        let samples = 1500;
        // a 7.5 MHz pulse centred at sample 260 (4.0 mm) in a window [2, 5] mm
        let frame: Vec<f64> = (0..samples)
            .map(|i| {
                let t = (i as f64 - 260.0) / rate;
                (2.0 * std::f64::consts::PI * 7.5e6 * t).sin() * (-(t * 6e6).powi(2)).exp() * 1000.0
            })
            .collect();
        let mut d = TwenteDetector::new(&[[2.0, 5.0]], samples, rate, step).unwrap();
        let mut out = [LabEcho { depth: 0.0, sharpness: 0.0 }];
        d.detect(&frame, &mut out).unwrap();
        // the lab's depth is the window's bound plus the 1-based position: here the window's
        // first sample (129) lies 0.87 samples above its bound, so its depths are about two
        // samples deeper than the sample's own (and the RMS window's half-sample asymmetry)
        let lab = 260.0 - 129.0 + 1.0 + (2.0 - 129.0 * step) / step;
        assert!(((out[0].depth - 2.0) / step - lab).abs() <= 1.0, "{:?} vs {}", out[0], 2.0 + lab * step);
        assert!(out[0].sharpness > 100.0);
    }
}
