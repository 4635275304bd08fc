//! Echo detection in a frame of RF lines (one line per transducer).
//!
//! Per line: a second-order Butterworth high-pass removes the transducer's low-frequency
//! drift; linear time-gain compensation multiplies sample `n` by `10^(tgc * z_n / 20)` (`tgc`
//! in dB per mm of depth `z_n`) and blanks the near-field ring-down (depths up to `ring_down`);
//! the envelope is the low-pass of the rectified signal
//! (fourth-order Butterworth: its second derivative must not see the rectified carrier) or the
//! magnitude of the analytic signal (FIR Hilbert transformer). The echo is searched in the
//! transducer's depth window beyond the near-field ring-down: the envelope's maximum there
//! (`Peak`), the maximum of the envelope's second derivative on the rising slope before it
//! (`Onset`), or the maximum of the envelope of the signal correlated with a pulse or code
//! template (`Matched`). Positions are refined to a fraction of a sample by a parabola through
//! the three samples about the maximum, and depth is `v t / 2` plus a calibration offset.
//!
//! A maximum on the edge of the search range is not an echo in it (the echo lies beyond the
//! edge, or straddles it), nor is an onset whose rising slope begins before the range, nor an
//! echo weaker than `dominance` times the line's strongest envelope outside the range (the echo
//! sought, the bone's, is the strongest; it lies outside): such a transducer reports no echo
//! rather than a different, weaker peak. The confidence is the echo's envelope peak above the
//! line's noise level in units of the noise envelope's spread, `(peak - level) / spread`, where
//! level and spread are the medians of the envelope's means and standard deviations over blocks
//! of 96 samples beyond the ring-down (robust to the line's other echoes): noise alone stays
//! below about 4 with either envelope. An echo below the threshold is reported with its depth
//! but not valid.
//!
//! The systematic offset: with causal filters the envelope lags the signal (the low-pass's
//! group delay, about 0.45 us for the fourth-order low-pass at 1 MHz), and the onset of a Gaussian pulse envelope lies
//! sqrt(3) sigma before its centre, so measured depths differ from the true interface's by a
//! constant for a given pulse and filter setting; `offset` (mm, added to every depth) corrects
//! it once calibrated on echoes of known depth.

use super::filters::{hilbert_taps, Biquad, Lanes, Unit, LANES};
use super::levels::RecordingLevels;
use super::zero_phase;
use crate::error::{CoreError, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    Onset,
    Peak,
    Matched,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Envelope {
    /// low-pass of the rectified signal
    Rectified,
    /// magnitude of the analytic signal
    Hilbert,
}

#[derive(Clone, Debug, PartialEq)]
pub struct DetectorOptions {
    /// Hz
    pub sampling_rate: f64,
    /// m/s
    pub speed_of_sound: f64,
    pub method: Method,
    pub envelope: Envelope,
    /// high-pass cutoff, Hz (0: off)
    pub highpass: f64,
    /// envelope low-pass cutoff, Hz
    pub lowpass: f64,
    /// time-gain compensation, dB per mm of depth
    pub tgc: f64,
    /// depths up to this (mm) are the transducer's ring-down: never searched
    pub ring_down: f64,
    /// least confidence of a valid echo
    pub threshold: f64,
    /// an echo in the window weaker than this fraction of the line's strongest envelope
    /// outside it (beyond the ring-down) is not the echo sought: that one lies outside (0: off)
    pub dominance: f64,
    /// mm added to every depth (the calibrated offset of the method)
    pub offset: f64,
    /// the pulse or code the `Matched` method correlates with, in samples
    pub template: Vec<f64>,
    /// filter forward and backward (as `scipy.signal.sosfiltfilt`): no delay, so the peak of a
    /// symmetric pulse needs no offset; the frame's lines are complete before they are processed
    pub zero_phase: bool,
    /// an echo is valid only if its confidence is also at least this fraction of the
    /// recording's levels over the last `history` frames (see `levels::RecordingLevels`; 0: off,
    /// and the detector keeps no state between frames)
    pub relative: f64,
    pub history: usize,
}

impl Default for DetectorOptions {
    fn default() -> Self {
        DetectorOptions {
            sampling_rate: 50e6,
            speed_of_sound: 1590.0,
            method: Method::Onset,
            envelope: Envelope::Rectified,
            highpass: 3.5e6,
            lowpass: 1e6,
            tgc: 0.0,
            ring_down: 2.0,
            threshold: 6.0,
            dominance: 0.5,
            offset: 0.0,
            template: Vec::new(),
            zero_phase: false,
            relative: 0.0,
            history: 16,
        }
    }
}

/// The echo of one transducer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Echo {
    /// mm from the transducer face (NaN: no echo)
    pub depth: f64,
    /// envelope peak above the line's noise level over the noise's spread (0: no echo)
    pub confidence: f64,
    /// the envelope's second-derivative peak on the echo's rising slope over the noise's
    /// spread, per microsecond squared (0: no echo)
    pub sharpness: f64,
    /// an echo with at least the threshold's confidence
    pub valid: bool,
}

impl Echo {
    pub const NONE: Echo = Echo { depth: f64::NAN, confidence: 0.0, sharpness: 0.0, valid: false };
}

/// An RF sample type.
pub trait Sample: Copy + Send + Sync {
    fn value(self) -> f64;
    /// The samples as int16, if they are (for the vectorised loads).
    fn as_i16(s: &[Self]) -> Option<&[i16]>
    where
        Self: Sized,
    {
        let _ = s;
        None
    }
}
impl Sample for i16 {
    fn value(self) -> f64 {
        self as f64
    }
    fn as_i16(s: &[i16]) -> Option<&[i16]> {
        Some(s)
    }
}
impl Sample for f32 {
    fn value(self) -> f64 {
        self as f64
    }
}
impl Sample for f64 {
    fn value(self) -> f64 {
        self
    }
}

const HILBERT_HALF: usize = 15;

/// Per lane of a block: the envelope's largest value in the lane's search range and where it
/// first occurs (NEG_INFINITY and 0 for an empty range), and its largest value beyond the
/// ring-down outside the range (0 if none).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Peaks {
    inside: [f64; LANES],
    at: [f64; LANES],
    outside: [f64; LANES],
}

impl Peaks {
    fn new() -> Self {
        Peaks { inside: [f64::NEG_INFINITY; LANES], at: [0.0; LANES], outside: [0.0; LANES] }
    }

    /// Takes the envelope value `v` of every lane at sample `n` (beyond the ring-down).
    #[inline(always)]
    fn take(&mut self, n: usize, v: &[f64; LANES], lo: &[f64; LANES], hi: &[f64; LANES]) {
        let nf = n as f64;
        for l in 0..LANES {
            if nf >= lo[l] && nf < hi[l] {
                if v[l] > self.inside[l] {
                    (self.inside[l], self.at[l]) = (v[l], nf);
                }
            } else {
                self.outside[l] = if self.outside[l] > v[l] { self.outside[l] } else { v[l] };
            }
        }
    }
}

/// A detector for frames of `n_lines` x `n_samples`; holds all its scratch memory, so that
/// `detect` allocates nothing.
pub struct EchoDetector {
    o: DetectorOptions,
    n_lines: usize,
    n_samples: usize,
    /// mm per sample of depth
    step: f64,
    /// first sample past the ring-down, and each line's search range [lo, hi)
    start: usize,
    ranges: Vec<(usize, usize)>,
    /// per sample: the signal's gain (TGC times the high-pass's gain; zero over the ring-down)
    /// and the envelope's (times the low-pass's gains too), interleaved
    gains: Vec<f64>,
    /// the high-pass (or the identity) and the two low-pass sections, their gains taken out
    sections: [Unit; 3],
    hilbert: Vec<f64>,
    /// LANES-interleaved scratch: filtered signal, envelope, matched-filter output and its envelope
    y: Vec<f64>,
    e: Vec<f64>,
    c: Vec<f64>,
    ce: Vec<f64>,
    /// one line's matched-filter envelope, contiguous
    lane_env: Vec<f64>,
    /// per block of BLOCK samples of the envelope from `start` on, per lane (b * LANES + l):
    /// sum and sum of squares
    stats: Vec<[f64; 2]>,
    /// the block's peaks
    peaks: Peaks,
    /// how many blocks' statistics the noise level is the median of, and the comparators of a
    /// sorting network over that many (padded to a power of two)
    noise_blocks: usize,
    network: Vec<(u8, u8)>,
    /// the network's rows: the blocks' means, then their variances (one column per lane)
    rows: Vec<[f64; LANES]>,
    /// with zero-phase filtering: the full sections (gains in) and the plain TGC per sample
    zero_phase: Option<ZeroPhase>,
    /// the recording's levels, when validity is relative to them
    levels: Option<RecordingLevels>,
}

/// The filters of the zero-phase path and its scratch.
struct ZeroPhase {
    highpass: Vec<Biquad>,
    lowpass: [Biquad; 2],
    tgc: Vec<f64>,
    line: Vec<f64>,
    out: Vec<f64>,
    scratch: Vec<f64>,
}

impl EchoDetector {
    /// `windows`: per line, [near, far] depth bounds in mm (None: the whole line).
    pub fn new(o: DetectorOptions, n_lines: usize, n_samples: usize, windows: Option<&[[f64; 2]]>) -> Result<Self> {
        for (name, v) in
            [("sampling_rate", o.sampling_rate), ("speed_of_sound", o.speed_of_sound), ("lowpass", o.lowpass)]
        {
            if !(v > 0.0 && v.is_finite()) {
                return Err(CoreError::new(format!("{name} must be > 0, got {v}")));
            }
        }
        let nyquist = o.sampling_rate / 2.0;
        if !(o.highpass >= 0.0 && o.highpass < nyquist) {
            return Err(CoreError::new(format!(
                "highpass must be in [0, {nyquist}) Hz (half the sampling rate), got {}",
                o.highpass
            )));
        }
        if o.lowpass >= nyquist {
            return Err(CoreError::new(format!(
                "lowpass must be below {nyquist} Hz (half the sampling rate), got {}",
                o.lowpass
            )));
        }
        for (name, v) in [("tgc", o.tgc), ("offset", o.offset)] {
            if !v.is_finite() {
                return Err(CoreError::new(format!("{name} must be finite, got {v}")));
            }
        }
        if !(0.0..=1.0).contains(&o.dominance) {
            return Err(CoreError::new(format!("dominance must be in [0, 1], got {}", o.dominance)));
        }
        for (name, v) in [("ring_down", o.ring_down), ("threshold", o.threshold)] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(CoreError::new(format!("{name} must be >= 0, got {v}")));
            }
        }
        if o.method == Method::Matched {
            if o.template.len() < 2 || !o.template.iter().all(|v| v.is_finite()) || o.template.iter().all(|v| *v == 0.0)
            {
                return Err(CoreError::new(
                    "the matched method needs a template of at least 2 finite samples, not all zero",
                ));
            }
            if o.template.len() > n_samples {
                return Err(CoreError::new(format!(
                    "the template ({} samples) is longer than a line ({n_samples})",
                    o.template.len()
                )));
            }
        }
        if n_lines == 0 || n_samples < 8 {
            return Err(CoreError::new(format!(
                "a frame needs at least 1 line of 8 samples, got {n_lines} x {n_samples}"
            )));
        }
        if o.zero_phase && n_samples <= zero_phase::pad_length(2) {
            return Err(CoreError::new(format!(
                "zero-phase filtering needs lines longer than {} samples (the reflection it pads with), got \
                    {n_samples}",
                zero_phase::pad_length(2)
            )));
        }
        let step = o.speed_of_sound * 1e3 / (2.0 * o.sampling_rate);
        let start = ((o.ring_down / step).ceil() as usize).min(n_samples);
        let ranges = match windows {
            None => vec![(start, n_samples); n_lines],
            Some(w) => {
                if w.len() != n_lines {
                    return Err(CoreError::new(format!(
                        "windows must hold one [near, far] pair per line ({n_lines}), got {}",
                        w.len()
                    )));
                }
                let mut r = Vec::with_capacity(n_lines);
                for (i, [a, b]) in w.iter().enumerate() {
                    if !(a.is_finite() && *a >= 0.0 && a < b) {
                        return Err(CoreError::new(format!(
                            "window {i} must be depths 0 <= near < far (mm; far may be infinite), got [{a}, {b}]"
                        )));
                    }
                    // samples whose depth lies in [a, b], clipped to the record and the ring-down
                    let lo = ((a / step).ceil() as usize).max(start).min(n_samples);
                    let hi = if b.is_finite() { (((b / step).floor() as usize) + 1).min(n_samples) } else { n_samples };
                    r.push((lo, hi.max(lo)));
                }
                r
            }
        };
        let unit = |b: Biquad| {
            b.unit()
                .ok_or_else(|| CoreError::new(format!("internal: a Butterworth section without the unit form: {b:?}")))
        };
        let (hp_gain, hp) = if o.highpass > 0.0 {
            unit(Biquad::highpass(o.highpass, o.sampling_rate))?
        } else {
            (1.0, Unit::identity())
        };
        let [lp1, lp2] = Biquad::lowpass4(o.lowpass, o.sampling_rate);
        let ((g1, lp1), (g2, lp2)) = (unit(lp1)?, unit(lp2)?);
        let mut gains = vec![0.0; 2 * n_samples];
        for n in start..n_samples {
            let tgc = 10f64.powf(o.tgc * n as f64 * step / 20.0);
            gains[2 * n] = tgc * hp_gain;
            gains[2 * n + 1] = tgc * hp_gain * g1 * g2;
        }
        let size = n_samples * LANES;
        let matched = o.method == Method::Matched;
        let levels = if o.relative != 0.0 { Some(RecordingLevels::new(o.relative, o.history, n_lines)?) } else { None };
        let zero_phase = o.zero_phase.then(|| ZeroPhase {
            highpass: if o.highpass > 0.0 { vec![Biquad::highpass(o.highpass, o.sampling_rate)] } else { Vec::new() },
            lowpass: Biquad::lowpass4(o.lowpass, o.sampling_rate),
            tgc: (0..n_samples)
                .map(|n| if n < start { 0.0 } else { 10f64.powf(o.tgc * n as f64 * step / 20.0) })
                .collect(),
            line: vec![0.0; n_samples * LANES],
            out: vec![0.0; n_samples * LANES],
            scratch: Vec::with_capacity((n_samples + 2 * zero_phase::pad_length(2)) * LANES),
        });
        let noise_blocks = noise_block_numbers(n_samples - start).count();
        Ok(EchoDetector {
            n_lines,
            n_samples,
            step,
            start,
            ranges,
            gains,
            sections: [hp, lp1, lp2],
            hilbert: hilbert_taps(HILBERT_HALF),
            y: vec![0.0; size],
            e: vec![0.0; size],
            c: if matched { vec![0.0; size] } else { Vec::new() },
            ce: if matched { vec![0.0; size] } else { Vec::new() },
            lane_env: if matched { vec![0.0; n_samples] } else { Vec::new() },
            stats: vec![[0.0; 2]; (n_samples - start).div_ceil(BLOCK).max(1) * LANES],
            peaks: Peaks::new(),
            noise_blocks,
            network: sorting_network(noise_blocks.next_power_of_two()),
            rows: vec![[0.0; LANES]; 2 * noise_blocks.next_power_of_two()],
            zero_phase,
            levels,
            o,
        })
    }

    pub fn options(&self) -> &DetectorOptions {
        &self.o
    }

    pub fn shape(&self) -> (usize, usize) {
        (self.n_lines, self.n_samples)
    }

    /// mm of depth per sample
    pub fn depth_step(&self) -> f64 {
        self.step
    }

    /// Each line's search range in samples, [first, end).
    pub fn ranges(&self) -> &[(usize, usize)] {
        &self.ranges
    }

    pub fn set_offset(&mut self, offset: f64) -> Result<()> {
        if !offset.is_finite() {
            return Err(CoreError::new(format!("offset must be finite, got {offset}")));
        }
        self.o.offset = offset;
        Ok(())
    }

    fn check<T: Sample>(&self, frame: &[T]) -> Result<()> {
        if frame.len() != self.n_lines * self.n_samples {
            return Err(CoreError::new(format!(
                "a frame must hold {} x {} samples, got {}",
                self.n_lines,
                self.n_samples,
                frame.len()
            )));
        }
        Ok(())
    }

    /// High-pass, TGC and envelope of the lines `first..first + LANES` into the scratch, the
    /// envelope's block statistics and each lane's peaks (with AVX-512, or AVX2 and FMA, where
    /// the CPU has them: the same operations in the same order, so the same bits on every path).
    fn filter_block<T: Sample>(&mut self, frame: &[T], first: usize, keep_signal: bool) {
        let ns = self.n_samples;
        let lanes = LANES.min(self.n_lines - first);
        // a lane past the last line repeats the first (its results are never read)
        let lines: [&[T]; LANES] = std::array::from_fn(|l| {
            let i = first + if l < lanes { l } else { 0 };
            &frame[i * ns..(i + 1) * ns]
        });
        let rectified = self.o.envelope == Envelope::Rectified;
        let filters = self.sections;
        // each lane's search range as sample numbers (a padding lane's is empty)
        let lo: [f64; LANES] = std::array::from_fn(|l| if l < lanes { self.ranges[first + l].0 as f64 } else { 0.0 });
        let hi: [f64; LANES] = std::array::from_fn(|l| if l < lanes { self.ranges[first + l].1 as f64 } else { 0.0 });
        let bounds = [lo, hi];
        self.peaks = Peaks::new();
        if self.zero_phase.is_some() {
            self.zero_phase_block(&lines, rectified);
            self.stats_and_peaks(&lo, &hi);
            return;
        }
        let mut done = false;
        #[cfg(target_arch = "x86_64")]
        {
            if crate::simd::avx512f() && crate::simd::avx512dq() {
                // SAFETY: the CPU has AVX-512F and DQ (and so AVX2)
                unsafe {
                    if keep_signal {
                        fused_avx512::<T, true>(
                            &lines,
                            &mut self.y,
                            &mut self.e,
                            &self.gains,
                            self.start,
                            &filters,
                            rectified,
                            &mut self.stats,
                            &bounds,
                            &mut self.peaks,
                        )
                    } else {
                        fused_avx512::<T, false>(
                            &lines,
                            &mut self.y,
                            &mut self.e,
                            &self.gains,
                            self.start,
                            &filters,
                            rectified,
                            &mut self.stats,
                            &bounds,
                            &mut self.peaks,
                        )
                    }
                };
                done = true;
            } else if crate::simd::avx2() && crate::simd::fma() {
                // SAFETY: the CPU has AVX2 and FMA
                unsafe {
                    if keep_signal {
                        fused_avx2::<T, true>(
                            &lines,
                            &mut self.y,
                            &mut self.e,
                            &self.gains,
                            self.start,
                            &filters,
                            rectified,
                            &mut self.stats,
                            &bounds,
                            &mut self.peaks,
                        )
                    } else {
                        fused_avx2::<T, false>(
                            &lines,
                            &mut self.y,
                            &mut self.e,
                            &self.gains,
                            self.start,
                            &filters,
                            rectified,
                            &mut self.stats,
                            &bounds,
                            &mut self.peaks,
                        )
                    }
                };
                done = true;
            }
        }
        if !done {
            fused(
                &lines,
                &mut self.y,
                &mut self.e,
                &self.gains,
                self.start,
                &filters,
                rectified,
                &mut self.stats,
                &bounds,
                &mut self.peaks,
            );
        }
        if !rectified {
            analytic_envelope(&self.y, &mut self.e, &self.hilbert, ns);
            self.stats_and_peaks(&lo, &hi);
        }
    }

    /// The envelope's block statistics and each lane's peaks, from the envelope in the scratch
    /// (the paths that do not fuse them into the filtering).
    fn stats_and_peaks(&mut self, lo: &[f64; LANES], hi: &[f64; LANES]) {
        #[cfg(target_arch = "x86_64")]
        {
            if crate::simd::fma() {
                // SAFETY: the CPU has FMA (the statistics' mul_add in hardware)
                unsafe { self.block_stats_fma() };
            } else {
                self.block_stats();
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        self.block_stats();
        for n in self.start..self.n_samples {
            let v: &[f64; LANES] = self.e[n * LANES..(n + 1) * LANES].try_into().unwrap();
            self.peaks.take(n, v, lo, hi);
        }
    }

    /// The zero-phase path: each lane's line high-passed forward and backward, gain-compensated
    /// (zero over the ring-down), and its envelope (the rectified line low-passed forward and
    /// backward, or the analytic signal's magnitude) into the scratch.
    fn zero_phase_block<T: Sample>(&mut self, lines: &[&[T]; LANES], rectified: bool) {
        let ns = self.n_samples;
        let mut zp = self.zero_phase.take().expect("zero-phase filters");
        for (l, line) in lines.iter().enumerate() {
            for (n, s) in line.iter().enumerate() {
                zp.line[n * LANES + l] = s.value();
            }
        }
        if !zp.highpass.is_empty() {
            zero_phase::filtfilt_lanes(&zp.highpass, &zp.line, ns, &mut zp.out, &mut zp.scratch);
            std::mem::swap(&mut zp.line, &mut zp.out);
        }
        for n in 0..ns {
            for l in 0..LANES {
                let v = zp.line[n * LANES + l] * zp.tgc[n];
                self.y[n * LANES + l] = v;
                zp.line[n * LANES + l] = v.abs();
            }
        }
        if rectified {
            zero_phase::filtfilt_lanes(&zp.lowpass, &zp.line, ns, &mut self.e, &mut zp.scratch);
        } else {
            analytic_envelope(&self.y, &mut self.e, &self.hilbert, ns);
        }
        self.zero_phase = Some(zp);
    }

    /// The matched filter's output and its envelope over `lo..hi` of the block (and the
    /// Hilbert transformer's reach about it).
    fn matched_block(&mut self, lo: usize, hi: usize) {
        let ns = self.n_samples as i64;
        let t = &self.o.template;
        let centre = (t.len() / 2) as i64;
        let from = (lo as i64 - HILBERT_HALF as i64).max(0);
        let to = (hi as i64 + HILBERT_HALF as i64).min(ns);
        for n in from..to {
            let mut acc = [0.0; LANES];
            for (k, tk) in t.iter().enumerate() {
                let m = n + k as i64 - centre;
                if m < 0 || m >= ns {
                    continue;
                }
                let m = m as usize;
                for l in 0..LANES {
                    acc[l] += tk * self.y[m * LANES + l];
                }
            }
            let n = n as usize;
            self.c[n * LANES..(n + 1) * LANES].copy_from_slice(&acc);
        }
        analytic_envelope_range(&self.c, &mut self.ce, &self.hilbert, lo, hi, from as usize, to as usize);
    }

    /// Detects the echo of every line into `out` (one per line).
    pub fn detect<T: Sample>(&mut self, frame: &[T], out: &mut [Echo]) -> Result<()> {
        self.check(frame)?;
        if out.len() != self.n_lines {
            return Err(CoreError::new(format!(
                "out must hold one echo per line ({}), got {}",
                self.n_lines,
                out.len()
            )));
        }
        let mut first = 0;
        while first < self.n_lines {
            // the signal is read again only by the Hilbert envelope and the matched filter
            self.filter_block(frame, first, self.o.envelope == Envelope::Hilbert || self.o.method == Method::Matched);
            let lanes = LANES.min(self.n_lines - first);
            if self.o.method == Method::Matched {
                let lo = (first..first + lanes).map(|i| self.ranges[i].0).min().unwrap_or(0);
                let hi = (first..first + lanes).map(|i| self.ranges[i].1).max().unwrap_or(0);
                if lo < hi {
                    self.matched_block(lo, hi);
                }
            }
            let mut env = std::mem::take(&mut self.lane_env);
            let matched = self.o.method == Method::Matched;
            let noise = if matched { [[0.0; 2]; LANES] } else { self.group_noise() };
            for l in 0..lanes {
                if matched {
                    for n in 0..self.n_samples {
                        env[n] = self.ce[n * LANES + l];
                    }
                }
                out[first + l] = self.line_echo(first + l, l, &env, noise[l]);
            }
            self.lane_env = env;
            first += LANES;
        }
        if let Some(levels) = &mut self.levels {
            let floors = levels.update(out.iter().map(|e| e.confidence));
            for (e, &floor) in out.iter_mut().zip(floors) {
                if e.confidence < floor {
                    e.valid = false;
                }
            }
        }
        Ok(())
    }

    /// Forgets the recording's levels (a new recording); nothing to do when validity is not
    /// relative to them.
    pub fn reset_levels(&mut self) {
        if let Some(levels) = &mut self.levels {
            levels.reset();
        }
    }

    /// The recording's frame level so far (None before the first frame, or when validity is
    /// not relative to it).
    pub fn frame_level(&mut self) -> Option<f64> {
        self.levels.as_mut().and_then(|l| l.frame_level())
    }

    /// The filtered lines (high-pass and TGC) and their envelopes, each n_lines x n_samples.
    pub fn filtered<T: Sample>(&mut self, frame: &[T], signal: &mut [f64], envelope: &mut [f64]) -> Result<()> {
        self.check(frame)?;
        let ns = self.n_samples;
        if signal.len() != frame.len() || envelope.len() != frame.len() {
            return Err(CoreError::new("signal and envelope must have the frame's size"));
        }
        let mut first = 0;
        while first < self.n_lines {
            self.filter_block(frame, first, true);
            for l in 0..LANES.min(self.n_lines - first) {
                for n in 0..ns {
                    signal[(first + l) * ns + n] = self.y[n * LANES + l];
                    envelope[(first + l) * ns + n] = self.e[n * LANES + l];
                }
            }
            first += LANES;
        }
        Ok(())
    }

    /// The echo of line `line`, lane `l` of the scratch.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "fma")]
    unsafe fn block_stats_fma(&mut self) {
        self.block_stats()
    }

    /// The block statistics of the envelope in the scratch.
    #[inline(always)]
    fn block_stats(&mut self) {
        block_stats(&self.e, self.start, self.n_samples, &mut self.stats);
    }

    /// The medians of the envelope's block means and standard deviations, the noise's level
    /// and spread, of every lane of the scratch: over the blocks `noise_block_numbers` picks,
    /// all lanes at once (a sorting network over the blocks, applied lane by lane). The median
    /// standard deviation is the square root of the median variance (the root is monotonic).
    fn group_noise(&mut self) -> [[f64; 2]; LANES] {
        #[cfg(target_arch = "x86_64")]
        {
            if crate::simd::avx512f() {
                // SAFETY: the CPU has AVX-512F
                return unsafe { self.group_noise_avx512() };
            }
            if crate::simd::avx2() {
                // SAFETY: the CPU has AVX2
                return unsafe { self.group_noise_avx2() };
            }
        }
        self.group_noise_portable()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn group_noise_avx512(&mut self) -> [[f64; 2]; LANES] {
        self.group_noise_portable()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn group_noise_avx2(&mut self) -> [[f64; 2]; LANES] {
        self.group_noise_portable()
    }

    #[inline(always)]
    fn group_noise_portable(&mut self) -> [[f64; 2]; LANES] {
        let len = self.n_samples - self.start;
        let per = 1.0 / if len < BLOCK { len.max(1) as f64 } else { BLOCK as f64 };
        let (count, rows) = (self.noise_blocks, self.noise_blocks.next_power_of_two());
        // one row per block, one column per lane; the padding rows sort last
        let (means, vars) = self.rows.split_at_mut(rows);
        for (r, b) in noise_block_numbers(len).enumerate() {
            let st: &[[f64; 2]; LANES] = self.stats[b * LANES..(b + 1) * LANES].try_into().unwrap();
            for l in 0..LANES {
                let mean = st[l][0] * per;
                means[r][l] = mean;
                vars[r][l] = st[l][1] * per - mean * mean;
            }
        }
        let network = &self.network;
        let median = |x: &mut [[f64; LANES]]| -> [f64; LANES] {
            x[count..].fill([f64::INFINITY; LANES]);
            for &(i, j) in network {
                let (a, b) = (x[i as usize], x[j as usize]);
                x[i as usize] = std::array::from_fn(|l| if a[l] < b[l] { a[l] } else { b[l] });
                x[j as usize] = std::array::from_fn(|l| if a[l] < b[l] { b[l] } else { a[l] });
            }
            x[count / 2]
        };
        let (m, v) = (median(means), median(vars));
        std::array::from_fn(|l| [m[l], v[l].max(0.0).sqrt()])
    }

    /// The echo of line `line` (lane `l` of the scratch); `env` is the line's matched-filter
    /// envelope for `Matched`, `noise` the lane's noise level and spread otherwise.
    fn line_echo(&self, line: usize, l: usize, env: &[f64], noise: [f64; 2]) -> Echo {
        let (lo, hi) = self.ranges[line];
        if hi < lo + 3 {
            return Echo::NONE;
        }
        let matched = self.o.method == Method::Matched;
        // the line's envelope: its matched-filter envelope, or lane l of the scratch
        let (buf, stride, lane) = if matched { (env, 1, 0) } else { (&self.e[..], LANES, l) };
        let at = |n: usize| buf[n * stride + lane];
        let k = if matched {
            let mut k = lo;
            for n in lo..hi {
                if env[n] > env[k] {
                    k = n;
                }
            }
            k
        } else {
            self.peaks.at[l] as usize
        };
        let peak = at(k);
        // a maximum on an edge of the range belongs to an echo beyond it
        if k == lo || k == hi - 1 || !(peak > 0.0) {
            return Echo::NONE;
        }
        // a stronger echo outside the range is the one sought
        if self.o.dominance > 0.0 {
            let (inside, outside) = (self.peaks.inside[l], self.peaks.outside[l]);
            if inside < self.o.dominance * outside {
                return Echo::NONE;
            }
        }
        // the noise level and spread: medians of the envelope's means and standard deviations
        // over blocks of the line beyond the ring-down (the matched output only exists over the
        // search range), so that the line's echoes do not raise them
        let (level, spread) = if matched { block_medians(&env[lo..hi]) } else { (noise[0], noise[1]) };
        let confidence = if spread > 0.0 { (peak - level) / spread } else { f64::INFINITY };
        // the rising slope: back from the peak while the envelope falls (to its foot in the
        // noise), down to 5% of the peak
        let floor = 0.05 * peak;
        let mut j = k;
        while j > lo && at(j - 1) >= floor && at(j - 1) <= at(j) {
            j -= 1;
        }
        let rise_in_range = j > lo;
        let (mut m, mut d2m) = (k, f64::NEG_INFINITY);
        let d2 = |n: usize| at(n + 1) - 2.0 * at(n) + at(n - 1);
        for n in j.max(1)..k {
            let v = d2(n);
            if v > d2m {
                (m, d2m) = (n, v);
            }
        }
        let per_us2 = (self.o.sampling_rate / 1e6).powi(2);
        let sharpness = if !(d2m > 0.0) {
            0.0
        } else if spread > 0.0 {
            d2m * per_us2 / spread
        } else {
            f64::INFINITY
        };
        let position = match self.o.method {
            Method::Peak | Method::Matched => k as f64 + vertex(at(k - 1), at(k), at(k + 1)),
            Method::Onset => {
                // the onset needs its whole rising slope inside the range, and a maximum of
                // the second derivative inside the slope
                if !rise_in_range || m <= j || m >= k || !(d2m > 0.0) {
                    return Echo::NONE;
                }
                m as f64 + vertex(d2(m - 1), d2m, d2(m + 1))
            }
        };
        let depth = position * self.step + self.o.offset;
        Echo { depth, confidence, sharpness, valid: confidence >= self.o.threshold }
    }
}

/// The fused per-sample loop over a block of LANES lines: the high-pass (a unit section, the
/// identity when off) and the signal's gain (zero over the ring-down), stored interleaved in
/// `y` (lane l of sample n at n * LANES + l); with `rectified`, the envelope: the high-passed
/// samples times the envelope's gain (which holds the low-pass's gains too), rectified, through
/// the two low-pass unit sections, stored in `e`, with its block statistics from `start` on in
/// `stats` and each lane's peaks. `gains`: two per sample (signal, envelope); `f`: high-pass,
/// low-pass 1, low-pass 2.
#[allow(clippy::too_many_arguments)]
fn fused<T: Sample>(
    lines: &[&[T]; LANES],
    y: &mut [f64],
    e: &mut [f64],
    gains: &[f64],
    start: usize,
    f: &[Unit; 3],
    rectified: bool,
    stats: &mut [[f64; 2]],
    bounds: &[[f64; LANES]; 2],
    peaks: &mut Peaks,
) {
    let ns = gains.len() / 2;
    let (mut hp, mut lp, mut lp2) = (Lanes::new(), Lanes::new(), Lanes::new());
    let (mut sum, mut sq) = ([0.0; LANES], [0.0; LANES]);
    for n in 0..ns {
        let mut u: [f64; LANES] = std::array::from_fn(|l| lines[l][n].value());
        hp.unit_step(&f[0], &mut u);
        let (gy, ge) = (gains[2 * n], gains[2 * n + 1]);
        for l in 0..LANES {
            y[n * LANES + l] = u[l] * gy;
        }
        if !rectified {
            continue;
        }
        if n < start {
            // blanked: the low-pass input is zero and so is its state
            e[n * LANES..(n + 1) * LANES].fill(0.0);
            continue;
        }
        let mut x: [f64; LANES] = std::array::from_fn(|l| (u[l] * ge).abs());
        lp.unit_step(&f[1], &mut x);
        lp2.unit_step(&f[2], &mut x);
        e[n * LANES..(n + 1) * LANES].copy_from_slice(&x);
        peaks.take(n, &x, &bounds[0], &bounds[1]);
        for l in 0..LANES {
            sum[l] += x[l];
            sq[l] = x[l].mul_add(x[l], sq[l]);
        }
        if (n + 1 - start).is_multiple_of(BLOCK) || n + 1 == ns {
            let b = (n - start) / BLOCK;
            for l in 0..LANES {
                stats[b * LANES + l] = [sum[l], sq[l]];
            }
            (sum, sq) = ([0.0; LANES], [0.0; LANES]);
        }
    }
}

/// Per block of BLOCK samples of the interleaved envelope `e` from `start` on, per lane (b *
/// LANES + l): sum and sum of squares, in the fused loops' order of operations.
#[inline(always)]
fn block_stats(e: &[f64], start: usize, ns: usize, stats: &mut [[f64; 2]]) {
    for (b, chunk) in stats.chunks_exact_mut(LANES).enumerate() {
        let (a, z) = (start + b * BLOCK, (start + (b + 1) * BLOCK).min(ns));
        let (mut s, mut s2) = ([0.0; LANES], [0.0; LANES]);
        for n in a..z {
            let v: &[f64; LANES] = e[n * LANES..(n + 1) * LANES].try_into().unwrap();
            for l in 0..LANES {
                s[l] += v[l];
                s2[l] = v[l].mul_add(v[l], s2[l]);
            }
        }
        for l in 0..LANES {
            chunk[l] = [s[l], s2[l]];
        }
    }
}

/// `fused` in AVX2 registers, one set of four lanes (four doubles) at a time: the same
/// operations in the same order. A set's state in the loop (three sections' recurrences, the
/// peaks and the range mask) fits the sixteen AVX2 registers, so the recurrences run without
/// spills: two sets at once would not fit, nor would the block statistics, which a second pass
/// over the envelope takes (the same sums in the same order). Without `KEEP_SIGNAL` the
/// filtered signal is not stored (the rectified envelope's methods do not read it again).
/// int16 lines are loaded four samples at a time and transposed in registers; the low-pass
/// sections are skipped over the ring-down, where their input and state are zero; which lanes'
/// ranges hold the sample is a vector mask, changed only at the ranges' edges.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn fused_avx2<T: Sample, const KEEP_SIGNAL: bool>(
    lines: &[&[T]; LANES],
    y: &mut [f64],
    e: &mut [f64],
    gains: &[f64],
    start: usize,
    f: &[Unit; 3],
    rectified: bool,
    stats: &mut [[f64; 2]],
    bounds: &[[f64; LANES]; 2],
    peaks: &mut Peaks,
) {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        const _: () = assert!(LANES.is_multiple_of(4));
        let ns = gains.len() / 2;
        assert!(y.len() >= ns * LANES && e.len() >= ns * LANES && lines.iter().all(|l| l.len() >= ns));
        let blocks = (ns - start.min(ns)).div_ceil(BLOCK) * LANES;
        assert!(stats.len() >= blocks);
        for set in 0..LANES / 4 {
            fused_avx2_set::<T, KEEP_SIGNAL>(lines, set, y, e, gains, start, f, rectified, bounds, peaks);
        }
        if rectified {
            block_stats(e, start, ns, &mut stats[..blocks]);
        }
    }
}

/// Lanes `4 set..4 set + 4` of `fused_avx2`, but the block statistics.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn fused_avx2_set<T: Sample, const KEEP_SIGNAL: bool>(
    lines: &[&[T]; LANES],
    set: usize,
    y: &mut [f64],
    e: &mut [f64],
    gains: &[f64],
    start: usize,
    f: &[Unit; 3],
    rectified: bool,
    bounds: &[[f64; LANES]; 2],
    peaks: &mut Peaks,
) {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        let ns = gains.len() / 2;
        let first = 4 * set;
        let c = |v: f64| _mm256_set1_pd(v);
        let k = f.map(|q| [c(q.c1), c(q.a[0]), c(q.a[1])]);
        let zero = _mm256_setzero_pd();
        struct State {
            s: [[__m256d; 2]; 3],
            /// the peak inside the range and where, the peak outside
            pk: [__m256d; 3],
            /// all ones in the lanes whose range holds the sample
            inside: __m256d,
        }
        let ld = |a: &[f64; LANES]| _mm256_loadu_pd(a.as_ptr().add(first));
        let mut st =
            State { s: [[zero; 2]; 3], pk: [ld(&peaks.inside), ld(&peaks.at), ld(&peaks.outside)], inside: zero };
        let mut edges = RangeEdges::new(bounds);
        let mut mask = 0u32;
        #[inline(always)]
        unsafe fn step(k: &[__m256d; 3], s: &mut [__m256d; 2], x: __m256d) -> __m256d {
            // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
            unsafe {
                // y = x + s1; s1 = (c1 x + s2) - a1 y; s2 = x - a2 y, fused as in `Lanes::unit_step`
                let yv = _mm256_add_pd(x, s[0]);
                s[0] = _mm256_fnmadd_pd(k[1], yv, _mm256_fmadd_pd(k[0], x, s[1]));
                s[1] = _mm256_fnmadd_pd(k[2], yv, x);
                yv
            }
        }
        /// One sample `x` (the set's four lanes) at `n`; `yp`, `ep` point at the set's first lane.
        #[inline(always)]
        #[allow(clippy::too_many_arguments)]
        unsafe fn sample<const KEEP_SIGNAL: bool>(
            st: &mut State,
            k: &[[__m256d; 3]; 3],
            n: usize,
            x: __m256d,
            g: *const f64,
            start: usize,
            rectified: bool,
            yp: *mut f64,
            ep: *mut f64,
        ) {
            // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
            unsafe {
                let u = step(&k[0], &mut st.s[0], x);
                if KEEP_SIGNAL {
                    _mm256_storeu_pd(yp.add(n * LANES), _mm256_mul_pd(u, _mm256_set1_pd(*g.add(2 * n))));
                }
                if !rectified {
                    return;
                }
                if n < start {
                    // blanked: the low-pass input is zero and so is its state
                    _mm256_storeu_pd(ep.add(n * LANES), _mm256_setzero_pd());
                    return;
                }
                let ge = _mm256_set1_pd(*g.add(2 * n + 1));
                let a = _mm256_andnot_pd(_mm256_set1_pd(-0.0), _mm256_mul_pd(u, ge));
                let l1 = step(&k[1], &mut st.s[1], a);
                let l2 = step(&k[2], &mut st.s[2], l1);
                _mm256_storeu_pd(ep.add(n * LANES), l2);
                // the peaks as `Peaks::take` has them: inside the range the first largest value and
                // where (max_pd(a, b) is a > b ? a : b), outside it the largest
                let pk = &mut st.pk;
                let gt = _mm256_and_pd(st.inside, _mm256_cmp_pd::<_CMP_GT_OQ>(l2, pk[0]));
                pk[1] = _mm256_blendv_pd(pk[1], _mm256_set1_pd(n as f64), gt);
                pk[0] = _mm256_max_pd(_mm256_blendv_pd(pk[0], l2, st.inside), pk[0]);
                pk[2] = _mm256_max_pd(pk[2], _mm256_blendv_pd(l2, pk[2], st.inside));
            }
        }
        /// The mask from sample `n` on, at a range edge (rare: out of the loop's way).
        #[cold]
        #[inline(never)]
        #[target_feature(enable = "avx2")]
        unsafe fn at_edge(edges: &mut RangeEdges, mask: &mut u32, n: usize, first: usize) -> __m256d {
            edges.update(n, mask);
            let bits = _mm256_set1_epi64x(((*mask >> first) & 0xf) as i64);
            let lane_bits = _mm256_set_epi64x(8, 4, 2, 1);
            _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(bits, lane_bits), lane_bits))
        }
        let (yp, ep, gp) = (y.as_mut_ptr().add(first), e.as_mut_ptr().add(first), gains.as_ptr());
        let mut n = 0;
        let i16s: [Option<&[i16]>; 4] = std::array::from_fn(|l| T::as_i16(lines[first + l]));
        if i16s.iter().all(|l| l.is_some()) {
            let q: [&[i16]; 4] = i16s.map(|l| l.unwrap_or(&[]));
            while n + 4 <= ns {
                // four samples of the set's four lines, transposed: one vector per sample
                let r: [__m128i; 4] = std::array::from_fn(|l| _mm_loadl_epi64(q[l].as_ptr().add(n) as *const __m128i));
                let (t0, t1) = (_mm_unpacklo_epi16(r[0], r[1]), _mm_unpacklo_epi16(r[2], r[3]));
                let (u0, u1) = (_mm_unpacklo_epi32(t0, t1), _mm_unpackhi_epi32(t0, t1));
                let v = [u0, _mm_srli_si128::<8>(u0), u1, _mm_srli_si128::<8>(u1)];
                if edges.next < n + 4 {
                    for (i, w) in v.into_iter().enumerate() {
                        if n + i == edges.next {
                            st.inside = at_edge(&mut edges, &mut mask, n + i, first);
                        }
                        sample::<KEEP_SIGNAL>(
                            &mut st,
                            &k,
                            n + i,
                            _mm256_cvtepi32_pd(_mm_cvtepi16_epi32(w)),
                            gp,
                            start,
                            rectified,
                            yp,
                            ep,
                        );
                    }
                } else {
                    for (i, w) in v.into_iter().enumerate() {
                        sample::<KEEP_SIGNAL>(
                            &mut st,
                            &k,
                            n + i,
                            _mm256_cvtepi32_pd(_mm_cvtepi16_epi32(w)),
                            gp,
                            start,
                            rectified,
                            yp,
                            ep,
                        );
                    }
                }
                n += 4;
            }
        }
        while n < ns {
            let v = |l: usize| lines[first + l].get_unchecked(n).value();
            while n == edges.next {
                st.inside = at_edge(&mut edges, &mut mask, n, first);
            }
            sample::<KEEP_SIGNAL>(&mut st, &k, n, _mm256_set_pd(v(3), v(2), v(1), v(0)), gp, start, rectified, yp, ep);
            n += 1;
        }
        _mm256_storeu_pd(peaks.inside.as_mut_ptr().add(first), st.pk[0]);
        _mm256_storeu_pd(peaks.at.as_mut_ptr().add(first), st.pk[1]);
        _mm256_storeu_pd(peaks.outside.as_mut_ptr().add(first), st.pk[2]);
    }
}

/// Where the lanes' search ranges begin and end, in order: the mask of the lanes whose range
/// holds a sample changes only there, so the AVX-512 loop keeps it as a mask instead of
/// comparing every sample against both bounds.
struct RangeEdges {
    at: [usize; 2 * LANES],
    on: [u32; 2 * LANES],
    off: [u32; 2 * LANES],
    count: usize,
    next: usize,
    i: usize,
}

impl RangeEdges {
    fn new(bounds: &[[f64; LANES]; 2]) -> Self {
        const _: () = assert!(LANES <= 32);
        let mut r = RangeEdges {
            at: [0; 2 * LANES],
            on: [0; 2 * LANES],
            off: [0; 2 * LANES],
            count: 0,
            next: usize::MAX,
            i: 0,
        };
        // (sample, lane, whether the range begins); a range's beginning sorts before its end at
        // the same sample (an empty range), so that it ends up off
        let mut ev: [(usize, bool, usize); 2 * LANES] = [(usize::MAX, false, 0); 2 * LANES];
        for l in 0..LANES {
            let (lo, hi) = (bounds[0][l] as usize, bounds[1][l] as usize);
            ev[2 * l] = (lo, false, l);
            ev[2 * l + 1] = (hi, true, l);
        }
        ev.sort_unstable();
        for (at, ends, l) in ev {
            if r.count > 0 && r.at[r.count - 1] == at {
                // several edges at one sample: begin, then end (see above)
                if ends {
                    r.off[r.count - 1] |= 1 << l;
                } else {
                    r.on[r.count - 1] |= 1 << l;
                }
                continue;
            }
            r.at[r.count] = at;
            (r.on[r.count], r.off[r.count]) = if ends { (0, 1 << l) } else { (1 << l, 0) };
            r.count += 1;
        }
        r.next = if r.count > 0 { r.at[0] } else { usize::MAX };
        r
    }

    /// The mask from sample `n` on (`n` increasing one by one).
    #[inline(always)]
    fn update(&mut self, n: usize, mask: &mut u32) {
        if n == self.next {
            *mask = (*mask | self.on[self.i]) & !self.off[self.i];
            self.i += 1;
            self.next = if self.i < self.count { self.at[self.i] } else { usize::MAX };
        }
    }
}

/// `fused` in AVX-512 registers (the eight lanes of doubles in one register): the same
/// operations in the same order; without `KEEP_SIGNAL` the filtered signal is not stored (the
/// rectified envelope's methods do not read it again). int16 lines are loaded eight samples
/// at a time, transposed in registers and converted through 64-bit integers (AVX-512DQ); the
/// low-pass sections are skipped over the ring-down; which lanes' ranges hold the sample is a
/// mask kept up to date at the ranges' edges.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn fused_avx512<T: Sample, const KEEP_SIGNAL: bool>(
    lines: &[&[T]; LANES],
    y: &mut [f64],
    e: &mut [f64],
    gains: &[f64],
    start: usize,
    f: &[Unit; 3],
    rectified: bool,
    stats: &mut [[f64; 2]],
    bounds: &[[f64; LANES]; 2],
    peaks: &mut Peaks,
) {
    // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
    unsafe {
        use std::arch::x86_64::*;
        const H: usize = LANES / 8;
        const _: () = assert!(LANES.is_multiple_of(8));
        let ns = gains.len() / 2;
        assert!(y.len() >= ns * LANES && e.len() >= ns * LANES && lines.iter().all(|l| l.len() >= ns));
        assert!(stats.len() >= (ns - start.min(ns)).div_ceil(BLOCK) * LANES);
        let c = |v: f64| _mm512_set1_pd(v);
        let k = f.map(|q| [c(q.c1), c(q.a[0]), c(q.a[1])]);
        let zero = _mm512_setzero_pd();
        let mut s = [[[zero; 2]; 3]; H];
        let mut acc = [[zero; 2]; H];
        let ld = |a: &[f64; LANES], h: usize| _mm512_loadu_pd(a.as_ptr().add(8 * h));
        let mut pk: [[__m512d; 3]; H] =
            std::array::from_fn(|h| [ld(&peaks.inside, h), ld(&peaks.at, h), ld(&peaks.outside, h)]);
        let mut edges = RangeEdges::new(bounds);
        let mut inside = 0u32;
        // the sample number in every lane
        let mut nv = zero;
        let one_more = _mm512_set1_pd(1.0);
        #[inline(always)]
        unsafe fn step(k: &[__m512d; 3], s: &mut [__m512d; 2], x: __m512d) -> __m512d {
            // SAFETY: the caller upholds this function's contract (its target features present, its indices in bounds).
            unsafe {
                // y = x + s1; s1 = (c1 x + s2) - a1 y; s2 = x - a2 y, fused as in `Lanes::unit_step`
                let yv = _mm512_add_pd(x, s[0]);
                s[0] = _mm512_fnmadd_pd(k[1], yv, _mm512_fmadd_pd(k[0], x, s[1]));
                s[1] = _mm512_fnmadd_pd(k[2], yv, x);
                yv
            }
        }
        let (yp, ep, gp) = (y.as_mut_ptr(), e.as_mut_ptr(), gains.as_ptr());
        let mut block_end = (start + BLOCK).min(ns);
        let mut one = |n: usize,
                       x: [__m512d; H],
                       inside: u32,
                       nv: __m512d,
                       s: &mut [[[__m512d; 2]; 3]; H],
                       acc: &mut [[__m512d; 2]; H]| {
            let mut u = [_mm512_setzero_pd(); H];
            for h in 0..H {
                u[h] = step(&k[0], &mut s[h][0], x[h]);
                if KEEP_SIGNAL {
                    _mm512_storeu_pd(yp.add(n * LANES + 8 * h), _mm512_mul_pd(u[h], _mm512_set1_pd(*gp.add(2 * n))));
                }
            }
            if !rectified {
                return;
            }
            if n < start {
                for h in 0..H {
                    _mm512_storeu_pd(ep.add(n * LANES + 8 * h), _mm512_setzero_pd());
                }
                return;
            }
            let ge = _mm512_set1_pd(*gp.add(2 * n + 1));
            for h in 0..H {
                let a = _mm512_abs_pd(_mm512_mul_pd(u[h], ge));
                let l1 = step(&k[1], &mut s[h][1], a);
                let l2 = step(&k[2], &mut s[h][2], l1);
                _mm512_storeu_pd(ep.add(n * LANES + 8 * h), l2);
                acc[h][0] = _mm512_add_pd(acc[h][0], l2);
                acc[h][1] = _mm512_fmadd_pd(l2, l2, acc[h][1]);
                let m = (inside >> (8 * h)) as __mmask8;
                let gt = _mm512_mask_cmp_pd_mask::<_CMP_GT_OQ>(m, l2, pk[h][0]);
                pk[h][0] = _mm512_mask_blend_pd(gt, pk[h][0], l2);
                pk[h][1] = _mm512_mask_blend_pd(gt, pk[h][1], nv);
                pk[h][2] = _mm512_mask_max_pd(pk[h][2], !m, pk[h][2], l2);
            }
            if n + 1 == block_end {
                // a block of the statistics ends (BLOCK samples, or the line)
                let b = (n - start) / BLOCK;
                block_end = (block_end + BLOCK).min(ns);
                for h in 0..H {
                    let mut v = [[0.0; 8]; 2];
                    for (q, a) in v.iter_mut().zip(acc[h].iter()) {
                        _mm512_storeu_pd(q.as_mut_ptr(), *a);
                    }
                    for l in 0..8 {
                        stats[b * LANES + 8 * h + l] = [v[0][l], v[1][l]];
                    }
                    acc[h] = [_mm512_setzero_pd(); 2];
                }
            }
        };
        let mut n = 0;
        let i16s = lines.map(|l| T::as_i16(l));
        if i16s.iter().all(|l| l.is_some()) {
            let q: [&[i16]; LANES] = i16s.map(|l| l.unwrap_or(&[]));
            while n + 8 <= ns {
                // eight samples of each set's eight lines, transposed: one vector per sample and set
                let mut w = [[_mm_setzero_si128(); 8]; H];
                for h in 0..H {
                    let r: [__m128i; 8] =
                        std::array::from_fn(|l| _mm_loadu_si128(q[8 * h + l].as_ptr().add(n) as *const __m128i));
                    let a: [__m128i; 8] = std::array::from_fn(|i| {
                        let (x, z) = (r[2 * (i / 2)], r[2 * (i / 2) + 1]);
                        if i % 2 == 0 {
                            _mm_unpacklo_epi16(x, z)
                        } else {
                            _mm_unpackhi_epi16(x, z)
                        }
                    });
                    // b: lines 0-3 then 4-7, samples (0,1), (2,3), (4,5), (6,7)
                    let b: [__m128i; 8] = std::array::from_fn(|i| {
                        let (g, j) = (i / 4, i % 4);
                        let (x, z) = (a[4 * g + j / 2], a[4 * g + 2 + j / 2]);
                        if j % 2 == 0 {
                            _mm_unpacklo_epi32(x, z)
                        } else {
                            _mm_unpackhi_epi32(x, z)
                        }
                    });
                    w[h] = std::array::from_fn(|i| {
                        let (x, z) = (b[i / 2], b[4 + i / 2]);
                        if i % 2 == 0 {
                            _mm_unpacklo_epi64(x, z)
                        } else {
                            _mm_unpackhi_epi64(x, z)
                        }
                    });
                }
                for i in 0..8 {
                    let x: [__m512d; H] = std::array::from_fn(|h| _mm512_cvtepi64_pd(_mm512_cvtepi16_epi64(w[h][i])));
                    edges.update(n + i, &mut inside);
                    one(n + i, x, inside, nv, &mut s, &mut acc);
                    nv = _mm512_add_pd(nv, one_more);
                }
                n += 8;
            }
        }
        while n < ns {
            let x: [__m512d; H] = std::array::from_fn(|h| {
                let v = |l: usize| lines[8 * h + l].get_unchecked(n).value();
                _mm512_set_pd(v(7), v(6), v(5), v(4), v(3), v(2), v(1), v(0))
            });
            edges.update(n, &mut inside);
            one(n, x, inside, nv, &mut s, &mut acc);
            nv = _mm512_add_pd(nv, one_more);
            n += 1;
        }
        for h in 0..H {
            _mm512_storeu_pd(peaks.inside.as_mut_ptr().add(8 * h), pk[h][0]);
            _mm512_storeu_pd(peaks.at.as_mut_ptr().add(8 * h), pk[h][1]);
            _mm512_storeu_pd(peaks.outside.as_mut_ptr().add(8 * h), pk[h][2]);
        }
    }
}

/// The blocks of the line (of `len` samples beyond the ring-down) whose statistics give the
/// noise level: every block, or at most `MAX_BLOCKS` spread evenly over them (the single,
/// partial block of a line shorter than one block).
fn noise_block_numbers(len: usize) -> impl Iterator<Item = usize> {
    let blocks = len / BLOCK;
    let stride = blocks.div_ceil(MAX_BLOCKS).max(1);
    (0..blocks.max(1)).step_by(stride)
}

/// The comparators of Batcher's odd-even merge sort over `n` (a power of two) values: applied
/// in order as compare-exchanges, they sort any input.
fn sorting_network(n: usize) -> Vec<(u8, u8)> {
    assert!(n.is_power_of_two() && n <= 256);
    let mut out = Vec::new();
    let mut p = 1;
    while p < n {
        let mut k = p;
        while k >= 1 {
            let mut j = k % p;
            while j + k < n {
                for i in 0..k.min(n - j - k) {
                    if (i + j) / (2 * p) == (i + j + k) / (2 * p) {
                        out.push(((i + j) as u8, (i + j + k) as u8));
                    }
                }
                j += 2 * k;
            }
            k /= 2;
        }
        p *= 2;
    }
    out
}

/// Samples per block of the noise statistics.
const BLOCK: usize = 96;
const MAX_BLOCKS: usize = 64;

/// The medians of the means and of the standard deviations of `x` over blocks of `BLOCK`
/// samples (at most `MAX_BLOCKS` blocks, spread over the range; a last, partial
/// block left out unless it is the only one).
fn block_medians(x: &[f64]) -> (f64, f64) {
    let (mut means, mut sds) = ([0.0; MAX_BLOCKS], [0.0; MAX_BLOCKS]);
    let blocks = (x.len() / BLOCK).max(1);
    let stride = blocks.div_ceil(MAX_BLOCKS);
    let mut count = 0;
    let mut b = 0;
    while b < blocks && count < MAX_BLOCKS {
        let block = &x[b * BLOCK..((b + 1) * BLOCK).min(x.len())];
        let len = block.len().max(1) as f64;
        let (s, s2) = block.iter().fold((0.0, 0.0), |(s, s2), &v| (s + v, s2 + v * v));
        let mean = s / len;
        means[count] = mean;
        sds[count] = (s2 / len - mean * mean).max(0.0).sqrt();
        count += 1;
        b += stride;
    }
    median_pair(&mut means[..count], &mut sds[..count])
}

/// The medians of two lists of the same length (the upper one of an even count).
fn median_pair(m: &mut [f64], d: &mut [f64]) -> (f64, f64) {
    let mid = m.len() / 2;
    m.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    d.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    (m[mid], d[mid])
}

/// The offset (in samples, within half a sample) of the vertex of the parabola through
/// (-1, a), (0, b), (1, c), with b the largest.
fn vertex(a: f64, b: f64, c: f64) -> f64 {
    let den = a - 2.0 * b + c;
    if den < 0.0 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// `out[n] = |x[n] + i H(x)[n]|` over samples `0..ns` of LANES-interleaved `x`.
fn analytic_envelope(x: &[f64], out: &mut [f64], h: &[f64], ns: usize) {
    analytic_envelope_range(x, out, h, 0, ns, 0, ns)
}

/// The analytic envelope over `lo..hi`, with `x` defined on `from..to`.
fn analytic_envelope_range(x: &[f64], out: &mut [f64], h: &[f64], lo: usize, hi: usize, from: usize, to: usize) {
    let half = h.len() / 2;
    for n in lo..hi {
        let mut im = [0.0; LANES];
        // odd offsets only (the even taps are zero)
        let mut k = 1;
        while k <= half {
            let w = h[half + k];
            let (ahead, behind) = (n + k, n as i64 - k as i64);
            for l in 0..LANES {
                let xb = if behind >= from as i64 { x[behind as usize * LANES + l] } else { 0.0 };
                let xa = if ahead < to { x[ahead * LANES + l] } else { 0.0 };
                // h[-k] = -h[k]: y[n] = sum_k h[k] (x[n - k] - x[n + k])
                im[l] += w * (xb - xa);
            }
            k += 2;
        }
        for l in 0..LANES {
            let re = x[n * LANES + l];
            out[n * LANES + l] = (re * re + im[l] * im[l]).sqrt();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: f64 = 50e6;
    const F0: f64 = 7.5e6;

    /// mm per sample at 1590 m/s and 50 MHz
    fn step() -> f64 {
        1590.0 * 1e3 / (2.0 * RATE)
    }

    /// A Gaussian-modulated 7.5 MHz pulse of amplitude `a` centred at depth `z` mm.
    fn pulse(line: &mut [f64], z: f64, a: f64) {
        let (t0, sigma) = (z / step() / RATE, 0.15e-6);
        for (n, v) in line.iter_mut().enumerate() {
            let t = n as f64 / RATE - t0;
            *v += a * (-0.5 * (t / sigma).powi(2)).exp() * (2.0 * std::f64::consts::PI * F0 * t).cos();
        }
    }

    struct Lcg(u64);
    impl Lcg {
        fn normal(&mut self) -> f64 {
            let mut u = || {
                self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        }
    }

    fn detector(method: Method, lines: usize, windows: Option<&[[f64; 2]]>) -> EchoDetector {
        let template = if method == Method::Matched {
            let mut t = vec![0.0; 41];
            pulse(&mut t, 20.0 * step(), 1.0);
            t
        } else {
            Vec::new()
        };
        EchoDetector::new(DetectorOptions { method, template, ..Default::default() }, lines, 1500, windows).unwrap()
    }

    #[test]
    fn depths_move_with_the_echo_by_the_same_offset_for_every_method() {
        for method in [Method::Onset, Method::Peak, Method::Matched] {
            for envelope in [Envelope::Rectified, Envelope::Hilbert] {
                let mut d = detector(method, 3, None);
                d.o.envelope = envelope;
                let depths = [6.0, 12.3456, 19.9];
                let mut frame = vec![0.0; 3 * 1500];
                for (i, z) in depths.iter().enumerate() {
                    pulse(&mut frame[i * 1500..(i + 1) * 1500], *z, 1000.0);
                }
                let mut out = [Echo::NONE; 3];
                d.detect(&frame, &mut out).unwrap();
                let off: Vec<f64> = out.iter().zip(depths).map(|(e, z)| e.depth - z).collect();
                assert!(out.iter().all(|e| e.valid), "{method:?} {envelope:?} {out:?}");
                assert!(
                    (off[0] - off[1]).abs() < 0.01 && (off[0] - off[2]).abs() < 0.01,
                    "{method:?} {envelope:?} {off:?}"
                );
                // the onset precedes the peak
                if method == Method::Onset {
                    let mut p = detector(Method::Peak, 3, None);
                    p.o.envelope = envelope;
                    let mut peaks = [Echo::NONE; 3];
                    p.detect(&frame, &mut peaks).unwrap();
                    assert!(out.iter().zip(peaks).all(|(o, p)| o.depth < p.depth - 0.1), "{out:?} {peaks:?}");
                }
            }
        }
    }

    #[test]
    fn an_echo_beyond_the_window_or_the_record_is_no_echo() {
        // line 0: a strong echo at 15 mm and a weak one at 8 mm, window [5, 14.9]: the strong
        // echo's rise reaches into the window; line 1: window beyond the record
        let mut frame = vec![0.0; 2 * 1500];
        pulse(&mut frame[..1500], 15.0, 1000.0);
        pulse(&mut frame[..1500], 8.0, 20.0);
        pulse(&mut frame[1500..], 10.0, 1000.0);
        for method in [Method::Onset, Method::Peak] {
            let mut d = detector(method, 2, Some(&[[5.0, 14.9], [30.0, 60.0]]));
            let mut out = [Echo::NONE; 2];
            d.detect(&frame, &mut out).unwrap();
            assert!(out[0].depth.is_nan() && !out[0].valid, "{method:?} {:?}", out[0]);
            assert!(out[1].depth.is_nan() && !out[1].valid);
            // a window about the weak echo alone: the strong one outside is the echo sought
            let mut d = detector(method, 2, Some(&[[5.0, 12.0], [1.0, 20.0]]));
            d.detect(&frame, &mut out).unwrap();
            assert!(out[0].depth.is_nan() && (out[1].depth - 10.0).abs() < 0.5 && out[1].valid, "{method:?} {out:?}");
            // unless told the window holds the echo whatever lies outside
            d.o.dominance = 0.0;
            d.detect(&frame, &mut out).unwrap();
            assert!((out[0].depth - 8.0).abs() < 0.5 && out[0].valid, "{method:?} {out:?}");
        }
    }

    #[test]
    fn noise_alone_is_not_valid_and_echoes_at_20_db_are() {
        let mut rng = Lcg(3);
        let mut frame: Vec<f64> = (0..4 * 1500).map(|_| 10.0 * rng.normal()).collect();
        pulse(&mut frame[1500..3000], 14.0, 100.0);
        let mut d = detector(Method::Onset, 4, None);
        let mut out = [Echo::NONE; 4];
        d.detect(&frame, &mut out).unwrap();
        assert!(!out[0].valid && !out[2].valid && !out[3].valid, "{out:?}");
        assert!(out[1].valid && out[1].confidence > 5.0, "{:?}", out[1]);
    }

    #[test]
    fn each_line_is_detected_as_if_alone() {
        let mut rng = Lcg(9);
        let frame: Vec<f64> = (0..6 * 1500).map(|_| rng.normal()).collect();
        let mut frame = frame;
        for i in 0..6 {
            pulse(&mut frame[i * 1500..(i + 1) * 1500], 5.0 + 3.0 * i as f64, 50.0);
        }
        let mut all = [Echo::NONE; 6];
        detector(Method::Onset, 6, None).detect(&frame, &mut all).unwrap();
        for i in 0..6 {
            let mut one = [Echo::NONE; 1];
            detector(Method::Onset, 1, None).detect(&frame[i * 1500..(i + 1) * 1500], &mut one).unwrap();
            assert_eq!(one[0].depth.to_bits(), all[i].depth.to_bits());
            assert_eq!(one[0].confidence.to_bits(), all[i].confidence.to_bits());
        }
        // int16 input gives what the same values as floats give
        let ints: Vec<i16> = frame.iter().map(|v| (v * 100.0).round() as i16).collect();
        let floats: Vec<f64> = ints.iter().map(|&v| v as f64).collect();
        let (mut a, mut b) = ([Echo::NONE; 6], [Echo::NONE; 6]);
        let mut d = detector(Method::Peak, 6, None);
        d.detect(&ints, &mut a).unwrap();
        d.detect(&floats, &mut b).unwrap();
        assert_eq!(a, b);
    }

    /// Runs the portable loop and each vector loop the CPU has over `lines`, and checks they
    /// give the same bits: signal, envelope, block statistics and peaks (`tgc` the TGC gain
    /// per sample; zero over the first 40, the ring-down).
    #[cfg(target_arch = "x86_64")]
    fn same_bits_in_every_loop<T: Sample>(lines: &[&[T]; LANES], tgc: &[f64]) {
        let ns = tgc.len();
        let (hg, hp) = Biquad::highpass(3.5e6, 50e6).unit().unwrap();
        let [l1, l2] = Biquad::lowpass4(1e6, 50e6).map(|b| b.unit().unwrap());
        // the high-pass on, then off (the identity)
        for f in [[hp, l1.1, l2.1], [Unit::identity(), l1.1, l2.1]] {
            let gains: Vec<f64> = tgc.iter().flat_map(|g| [g * hg, g * hg * l1.0 * l2.0]).collect();
            let bounds: [[f64; LANES]; 2] =
                [std::array::from_fn(|l| (60 + 37 * l) as f64), std::array::from_fn(|l| (300 + 41 * l) as f64)];
            let (size, blocks) = (ns * LANES, (ns - 40).div_ceil(BLOCK) * LANES);
            type Out = (Vec<f64>, Vec<f64>, Vec<[f64; 2]>, Peaks);
            let fresh = || -> Out { (vec![0.0; size], vec![0.0; size], vec![[0.0; 2]; blocks], Peaks::new()) };
            let mut want = fresh();
            fused(lines, &mut want.0, &mut want.1, &gains, 40, &f, true, &mut want.2, &bounds, &mut want.3);
            let bits = |a: &[f64]| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            let check = |got: &Out| {
                assert_eq!(bits(&got.0), bits(&want.0));
                assert_eq!(bits(&got.1), bits(&want.1));
                assert_eq!(bits(got.2.as_flattened()), bits(want.2.as_flattened()));
                assert_eq!(got.3, want.3);
            };
            if crate::simd::avx2() && crate::simd::fma() {
                let mut got = fresh();
                // SAFETY: the CPU has AVX2 and FMA
                unsafe {
                    fused_avx2::<T, true>(
                        lines, &mut got.0, &mut got.1, &gains, 40, &f, true, &mut got.2, &bounds, &mut got.3,
                    )
                };
                check(&got);
                let mut lean = fresh();
                // SAFETY: as above
                unsafe {
                    fused_avx2::<T, false>(
                        lines,
                        &mut lean.0,
                        &mut lean.1,
                        &gains,
                        40,
                        &f,
                        true,
                        &mut lean.2,
                        &bounds,
                        &mut lean.3,
                    )
                };
                lean.0 = want.0.clone();
                check(&lean);
            }
            if crate::simd::avx512f() && crate::simd::avx512dq() {
                let mut got = fresh();
                // SAFETY: the CPU has AVX-512F and DQ
                unsafe {
                    fused_avx512::<T, true>(
                        lines, &mut got.0, &mut got.1, &gains, 40, &f, true, &mut got.2, &bounds, &mut got.3,
                    )
                };
                check(&got);
                // without the signal: the rest unchanged
                let mut lean = fresh();
                // SAFETY: as above
                unsafe {
                    fused_avx512::<T, false>(
                        lines,
                        &mut lean.0,
                        &mut lean.1,
                        &gains,
                        40,
                        &f,
                        true,
                        &mut lean.2,
                        &bounds,
                        &mut lean.3,
                    )
                };
                lean.0 = want.0.clone();
                check(&lean);
            }
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_vector_loops_give_the_portable_loops_bits() {
        let mut rng = Lcg(5);
        let x: Vec<Vec<f64>> = (0..LANES).map(|_| (0..700).map(|_| 1000.0 * rng.normal()).collect()).collect();
        let gains: Vec<f64> = (0..700).map(|n| if n < 40 { 0.0 } else { 1.0 + n as f64 * 1e-3 }).collect();
        same_bits_in_every_loop(&std::array::from_fn(|l| &x[l][..]), &gains);
        // int16 lines (the transposed loads), an odd length for the scalar tail
        let q: Vec<Vec<i16>> = (0..LANES).map(|_| (0..701).map(|_| (3000.0 * rng.normal()) as i16).collect()).collect();
        same_bits_in_every_loop(
            &std::array::from_fn(|l| &q[l][..]),
            &(0..701).map(|n| if n < 40 { 0.0 } else { 1.5 }).collect::<Vec<_>>(),
        );
        // no TGC: gains of 1 beyond the ring-down
        let ones: Vec<f64> = (0..701).map(|n| if n < 40 { 0.0 } else { 1.0 }).collect();
        same_bits_in_every_loop(&std::array::from_fn(|l| &q[l][..]), &ones);
    }

    #[test]
    fn the_sorting_networks_sort_and_the_noise_is_the_medians_of_the_blocks() {
        let mut rng = Lcg(21);
        for n in [1usize, 2, 4, 8, 16, 32, 64] {
            let net = sorting_network(n);
            for _ in 0..50 {
                // ties included
                let mut x: Vec<f64> = (0..n).map(|_| (rng.normal() * 3.0).round()).collect();
                for &(i, j) in &net {
                    if x[j as usize] < x[i as usize] {
                        x.swap(i as usize, j as usize);
                    }
                }
                assert!(x.windows(2).all(|w| w[0] <= w[1]), "{n}: {x:?}");
            }
        }
        // the group's noise is the per-lane medians, as the matched method's block_medians takes them
        for ns in [60, 200, 1500, 9000] {
            let mut d = detector(Method::Peak, LANES, None);
            d = EchoDetector::new(d.o.clone(), LANES, ns, None).unwrap();
            let frame: Vec<f64> = (0..LANES * ns).map(|_| 50.0 * rng.normal()).collect();
            let mut sig = vec![0.0; frame.len()];
            let mut env = vec![0.0; frame.len()];
            d.filtered(&frame, &mut sig, &mut env).unwrap();
            let noise = d.group_noise();
            for l in 0..LANES {
                let want = block_medians(&env[l * ns + d.start..(l + 1) * ns]);
                let (a, b) = (noise[l], [want.0, want.1]);
                assert!(
                    (a[0] - b[0]).abs() <= 1e-9 * b[0].abs() && (a[1] - b[1]).abs() <= 1e-9 * b[1].abs(),
                    "{ns} {l}: {a:?} vs {b:?}"
                );
            }
        }
    }

    #[test]
    fn bad_settings_are_refused() {
        let bad = |o: DetectorOptions, w: Option<&[[f64; 2]]>| EchoDetector::new(o, 2, 1500, w).err().unwrap().0;
        assert!(bad(DetectorOptions { sampling_rate: 0.0, ..Default::default() }, None).contains("sampling_rate"));
        assert!(bad(DetectorOptions { highpass: 30e6, ..Default::default() }, None).contains("highpass"));
        assert!(bad(DetectorOptions { method: Method::Matched, ..Default::default() }, None).contains("template"));
        assert!(bad(DetectorOptions::default(), Some(&[[1.0, 2.0]])).contains("one [near, far] pair per line"));
        assert!(bad(DetectorOptions::default(), Some(&[[1.0, 2.0], [5.0, 3.0]])).contains("window 1"));
        let mut d = EchoDetector::new(DetectorOptions::default(), 2, 1500, None).unwrap();
        assert!(d.detect(&[0.0f64; 10], &mut [Echo::NONE; 2]).is_err());
    }
}
