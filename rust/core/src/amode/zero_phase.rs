//! Zero-phase (forward-backward) filtering of one line, as `scipy.signal.sosfiltfilt` does it
//! by default: the line extended at both ends by its odd reflection (3 x (2 sections + 1)
//! samples), each pass started from the sections' steady state for the first sample, the
//! second pass run over the first's output reversed. The result has no delay: an echo's
//! envelope peaks where its pulse's centre is.

use super::filters::{Biquad, LANES};

/// The reflection `sosfiltfilt` pads with, for `sections` sections without zero coefficients.
pub fn pad_length(sections: usize) -> usize {
    3 * (2 * sections + 1)
}

/// Each section's initial state for a unit step in steady state (`scipy.signal.sosfilt_zi`).
fn steady_state(sections: &[Biquad]) -> Vec<[f64; 2]> {
    let mut scale = 1.0;
    sections
        .iter()
        .map(|s| {
            let [b0, b1, b2] = s.b;
            let [a1, a2] = s.a;
            // (I - A^T) z = B for the companion matrix A of (1, a1, a2)
            let (c0, c1) = (b1 - a1 * b0, b2 - a2 * b0);
            let det = 1.0 + a1 + a2;
            let z = [scale * (c0 + c1) / det, scale * ((1.0 + a1) * c1 - a2 * c0) / det];
            scale *= (b0 + b1 + b2) / (1.0 + a1 + a2);
            z
        })
        .collect()
}

/// `x` through the sections in place (transposed direct form II), the states starting at
/// `zi` times `x[0]`.
fn pass(sections: &[Biquad], zi: &[[f64; 2]], x: &mut [f64]) {
    let x0 = x[0];
    for (s, z) in sections.iter().zip(zi) {
        let [b0, b1, b2] = s.b;
        let [a1, a2] = s.a;
        let (mut z0, mut z1) = (z[0] * x0, z[1] * x0);
        for v in x.iter_mut() {
            let xi = *v;
            let y = b0 * xi + z0;
            z0 = b1 * xi - a1 * y + z1;
            z1 = b2 * xi - a2 * y;
            *v = y;
        }
    }
}

/// `x` filtered forward and backward by `sections` into `out` (the same length);
/// `scratch` is reused between calls. `x` must be longer than [`pad_length`].
pub fn filtfilt(sections: &[Biquad], x: &[f64], out: &mut [f64], scratch: &mut Vec<f64>) {
    filtfilt_padded(sections, pad_length(sections.len()), x, out, scratch)
}

/// [`filtfilt`] with `edge` samples of odd reflection at each end (MATLAB's `filtfilt` pads a
/// single second-order section with 6, three times its order; scipy with 9). `x` must be
/// longer than `edge`.
pub fn filtfilt_padded(sections: &[Biquad], edge: usize, x: &[f64], out: &mut [f64], scratch: &mut Vec<f64>) {
    let n = x.len();
    debug_assert!(n > edge && out.len() == n);
    scratch.clear();
    scratch.extend((0..edge).map(|i| 2.0 * x[0] - x[edge - i]));
    scratch.extend_from_slice(x);
    scratch.extend((0..edge).map(|i| 2.0 * x[n - 1] - x[n - 2 - i]));
    let zi = steady_state(sections);
    pass(sections, &zi, scratch);
    scratch.reverse();
    pass(sections, &zi, scratch);
    scratch.reverse();
    out.copy_from_slice(&scratch[edge..edge + n]);
}

/// [`filtfilt`] of `LANES` lines at once, interleaved (`x[n * LANES + l]`, n < `len`), into
/// `out` (the same layout); `ext` is scratch. The lanes' recurrences run side by side, which
/// hides the latency of each one's chain; each lane's arithmetic is [`filtfilt`]'s.
pub fn filtfilt_lanes(sections: &[Biquad], x: &[f64], len: usize, out: &mut [f64], ext: &mut Vec<f64>) {
    let edge = pad_length(sections.len());
    let total = len + 2 * edge;
    ext.clear();
    ext.resize(total * LANES, 0.0);
    for l in 0..LANES {
        let at = |n: usize| x[n * LANES + l];
        let (first, last) = (at(0), at(len - 1));
        for i in 0..edge {
            ext[i * LANES + l] = 2.0 * first - at(edge - i);
            ext[(edge + len + i) * LANES + l] = 2.0 * last - at(len - 2 - i);
        }
    }
    ext[edge * LANES..(edge + len) * LANES].copy_from_slice(&x[..len * LANES]);
    let zi = steady_state(sections);
    pass_lanes(sections, &zi, ext, total, false);
    pass_lanes(sections, &zi, ext, total, true);
    out[..len * LANES].copy_from_slice(&ext[edge * LANES..(edge + len) * LANES]);
}

/// [`pass`] over interleaved lanes, forwards or (with `backwards`) from the last sample to
/// the first, the states starting at `zi` times that first sample.
fn pass_lanes(sections: &[Biquad], zi: &[[f64; 2]], x: &mut [f64], total: usize, backwards: bool) {
    let start = if backwards { total - 1 } else { 0 };
    let x0: [f64; LANES] = std::array::from_fn(|l| x[start * LANES + l]);
    for (s, z) in sections.iter().zip(zi) {
        let [b0, b1, b2] = s.b;
        let [a1, a2] = s.a;
        let mut z0: [f64; LANES] = std::array::from_fn(|l| z[0] * x0[l]);
        let mut z1: [f64; LANES] = std::array::from_fn(|l| z[1] * x0[l]);
        let mut step = |v: &mut [f64]| {
            for l in 0..LANES {
                let xi = v[l];
                let y = b0 * xi + z0[l];
                z0[l] = b1 * xi - a1 * y + z1[l];
                z1[l] = b2 * xi - a2 * y;
                v[l] = y;
            }
        };
        if backwards {
            x[..total * LANES].chunks_exact_mut(LANES).rev().for_each(&mut step);
        } else {
            x[..total * LANES].chunks_exact_mut(LANES).for_each(&mut step);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constant_passes_a_lowpass_unchanged_and_a_highpass_removes_it() {
        let x = vec![3.5; 100];
        let mut out = vec![0.0; 100];
        let mut s = Vec::new();
        filtfilt(&Biquad::lowpass4(1e6, 50e6), &x, &mut out, &mut s);
        assert!(out.iter().all(|v| (v - 3.5).abs() < 1e-9), "{:?}", &out[..4]);
        filtfilt(&[Biquad::highpass(3.5e6, 50e6)], &x, &mut out, &mut s);
        assert!(out.iter().all(|v| v.abs() < 1e-9));
    }

    #[test]
    fn the_lanes_give_each_line_alone() {
        let n = 300;
        let lines: Vec<Vec<f64>> = (0..LANES)
            .map(|l| (0..n).map(|i| ((i * (l + 3)) as f64 * 0.37).sin() * (l as f64 + 1.0)).collect())
            .collect();
        let mut x = vec![0.0; n * LANES];
        for (l, line) in lines.iter().enumerate() {
            for i in 0..n {
                x[i * LANES + l] = line[i];
            }
        }
        let sections = Biquad::lowpass4(3e6, 50e6);
        let mut out = vec![0.0; n * LANES];
        filtfilt_lanes(&sections, &x, n, &mut out, &mut Vec::new());
        for (l, line) in lines.iter().enumerate() {
            let mut one = vec![0.0; n];
            filtfilt(&sections, line, &mut one, &mut Vec::new());
            for i in 0..n {
                assert_eq!(one[i].to_bits(), out[i * LANES + l].to_bits());
            }
        }
    }

    #[test]
    fn a_symmetric_pulse_stays_centred() {
        let n = 400;
        let x: Vec<f64> = (0..n).map(|i| (-(((i as f64) - 200.0) / 6.0).powi(2)).exp()).collect();
        let mut out = vec![0.0; n];
        filtfilt(&Biquad::lowpass4(2e6, 50e6), &x, &mut out, &mut Vec::new());
        let peak = (0..n).max_by(|&a, &b| out[a].total_cmp(&out[b])).unwrap();
        assert_eq!(peak, 200);
        assert!((out[190] - out[210]).abs() < 1e-12);
    }
}
