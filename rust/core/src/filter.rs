//! Savitzky–Golay filtering: offline (equal to `scipy.signal.savgol_filter(mode="interp")`)
//! and causal (a stream whose output is the local polynomial fit evaluated at the newest sample).

use crate::error::{CoreError, Result};
use nalgebra::DMatrix;
use rayon::prelude::*;

/// Rows above this count are filtered in parallel (each output row is independent).
const PARALLEL_ROWS: usize = 8_192;

fn factorial(n: usize) -> f64 {
    (1..=n).map(|k| k as f64).product()
}

/// Weights `c` such that `sum_k c[k] * x[k]` is the `deriv`-th derivative, at sample position
/// `pos` (0-based inside the window), of the least-squares polynomial of order `polyorder`
/// through `x[0..window]`, with samples `delta` apart.
pub fn savgol_weights(window: usize, polyorder: usize, deriv: usize, delta: f64, pos: usize) -> Vec<f64> {
    if deriv > polyorder {
        return vec![0.0; window];
    }
    // abscissae centred on the window and scaled to [-1, 1] keep the Vandermonde matrix well
    // conditioned for every evaluation position, the edges included
    let centre = (window - 1) as f64 / 2.0;
    let scale = centre.max(1.0);
    let a = DMatrix::from_fn(window, polyorder + 1, |k, j| ((k as f64 - centre) / scale).powi(j as i32));
    // pinv(A) = R^-1 Q^T from a thin QR; A has full column rank because window > polyorder
    let qr = a.qr();
    let (q, r) = (qr.q(), qr.r());
    // value of the deriv-th derivative of each monomial u^j at the evaluation point
    let u = (pos as f64 - centre) / scale;
    let mut basis = nalgebra::DVector::zeros(polyorder + 1);
    for j in deriv..=polyorder {
        basis[j] = factorial(j) / factorial(j - deriv) * u.powi((j - deriv) as i32);
    }
    // weights^T = basis^T R^-1 Q^T  =>  weights = Q (R^-T basis)
    let y = r.transpose().solve_lower_triangular(&basis).expect("R has a non-zero diagonal");
    let weights = q * y;
    let factor = 1.0 / (scale * delta).powi(deriv as i32);
    weights.iter().map(|v| v * factor).collect()
}

/// Checks the filter parameters shared by the offline and the causal filter.
fn check_params(window: usize, polyorder: usize) -> Result<()> {
    if window == 0 || window.is_multiple_of(2) {
        return Err(CoreError::new(format!("window must be a positive odd integer, got {window}")));
    }
    if polyorder >= window {
        return Err(CoreError::new(format!(
            "polyorder must be less than window, got polyorder {polyorder} and window {window}"
        )));
    }
    Ok(())
}

/// Savitzky–Golay filter along the rows of `x` (`n` rows of `m` values, row-major), edges
/// handled like scipy's `mode="interp"` (polynomial fit to the first / last `window` samples).
pub fn savgol(
    x: &[f64],
    n: usize,
    m: usize,
    window: usize,
    polyorder: usize,
    deriv: usize,
    delta: f64,
    out: &mut [f64],
) -> Result<()> {
    check_params(window, polyorder)?;
    if !(delta.is_finite() && delta > 0.0) {
        return Err(CoreError::new(format!("delta must be a finite number > 0, got {delta}")));
    }
    if x.len() != n * m || out.len() != n * m {
        return Err(CoreError::new("x and out must hold n * m values"));
    }
    if window > n {
        return Err(CoreError::new(format!(
            "window ({window}) must not exceed the number of samples along the axis ({n})"
        )));
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::new(format!("x holds a non-finite value at flat index {i}")));
    }
    if m == 0 || n == 0 {
        return Ok(());
    }
    // weights for every window position: the centre for the interior, the others for the edges
    let weights: Vec<Vec<f64>> = (0..window).map(|pos| savgol_weights(window, polyorder, deriv, delta, pos)).collect();
    filter_rows(x, out, m, &weights);
    Ok(())
}

/// Filters the rows of `x` (`m` values a row, row-major); `weights[pos]` are the weights for
/// evaluation position `pos` of the window (the centre one for the interior). Shifting by one
/// row is shifting the flat array by `m`, so the interior is a sum of `window` shifted,
/// contiguous slices (which vectorises). Each output is a sum over the window in ascending
/// order, whatever the blocking or the thread count.
fn filter_rows(x: &[f64], y: &mut [f64], m: usize, weights: &[Vec<f64>]) {
    let (n, window) = (x.len() / m, weights.len());
    let half = window / 2;
    for i in 0..half {
        let j = n - half + i;
        for c in 0..m {
            y[i * m + c] = (0..window).fold(0.0, |acc, k| acc + weights[i][k] * x[k * m + c]);
            y[j * m + c] = (0..window).fold(0.0, |acc, k| acc + weights[half + 1 + i][k] * x[(n - window + k) * m + c]);
        }
    }
    let centre = &weights[half];
    let interior = &mut y[half * m..(n - half) * m];
    // ys holds the flat outputs of interior rows from `start` on: ys[t] = sum_k w[k] x[start + t + k m]
    let block = |start: usize, ys: &mut [f64]| {
        for sub in 0..ys.len().div_ceil(BLOCK) {
            let lo = sub * BLOCK;
            let hi = (lo + BLOCK).min(ys.len());
            let yb = &mut ys[lo..hi];
            yb.fill(0.0);
            for (k, wk) in centre.iter().enumerate() {
                let xb = &x[start + lo + k * m..start + hi + k * m];
                for (yi, xi) in yb.iter_mut().zip(xb) {
                    *yi += wk * xi;
                }
            }
        }
    };
    let chunk = (PARALLEL_ROWS / 2) * m;
    if n >= PARALLEL_ROWS {
        interior.par_chunks_mut(chunk).enumerate().for_each(|(c, ys)| block(c * chunk, ys));
    } else {
        block(0, interior);
    }
}

const BLOCK: usize = 512;

/// Causal Savitzky–Golay filter over a stream of `dim`-dimensional samples: each `push` returns
/// the least-squares polynomial through the last `window` samples evaluated at the newest one.
/// Until `window` samples have arrived, the fit uses those there are, with the polynomial order
/// lowered to `count - 1` where needed (the first output equals the first sample).
pub struct SavgolStream {
    window: usize,
    dim: usize,
    buffer: Vec<f64>,
    head: usize,
    count: usize,
    /// `weights[k - 1]`: weights over the `k` newest samples, oldest first
    weights: Vec<Vec<f64>>,
}

impl SavgolStream {
    pub fn new(window: usize, polyorder: usize, dim: usize) -> Result<Self> {
        check_params(window, polyorder)?;
        if dim == 0 {
            return Err(CoreError::new("dim must be at least 1"));
        }
        let weights = (1..=window).map(|k| savgol_weights(k, polyorder.min(k - 1), 0, 1.0, k - 1)).collect();
        Ok(SavgolStream { window, dim, buffer: vec![0.0; window * dim], head: 0, count: 0, weights })
    }

    pub fn window(&self) -> usize {
        self.window
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of samples the next output is based on (at most `window`).
    pub fn count(&self) -> usize {
        self.count
    }

    /// Forgets the history (call it across a gap in the stream).
    pub fn reset(&mut self) {
        self.head = 0;
        self.count = 0;
    }

    /// Adds `sample` (`dim` finite values) and writes the filtered value into `out`.
    /// A rejected sample leaves the state unchanged.
    pub fn push(&mut self, sample: &[f64], out: &mut [f64]) -> Result<()> {
        if sample.len() != self.dim || out.len() != self.dim {
            return Err(CoreError::new(format!("sample must hold {} values, got {}", self.dim, sample.len())));
        }
        if let Some(i) = sample.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::new(format!("sample[{i}] is not finite ({})", sample[i])));
        }
        let slot = (self.head + self.count) % self.window;
        self.buffer[slot * self.dim..(slot + 1) * self.dim].copy_from_slice(sample);
        if self.count < self.window {
            self.count += 1;
        } else {
            self.head = (self.head + 1) % self.window;
        }
        let w = &self.weights[self.count - 1];
        out.fill(0.0);
        for (k, c) in w.iter().enumerate() {
            let s = (self.head + k) % self.window;
            for (o, v) in out.iter_mut().zip(&self.buffer[s * self.dim..(s + 1) * self.dim]) {
                *o += c * v;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_weights() {
        // the classic 5-point quadratic smoothing weights (-3, 12, 17, 12, -3) / 35
        let w = savgol_weights(5, 2, 0, 1.0, 2);
        let expect = [-3.0, 12.0, 17.0, 12.0, -3.0].map(|v| v / 35.0);
        assert!(w.iter().zip(expect).all(|(a, b)| (a - b).abs() < 1e-15));
        // 5-point first derivative (-2, -1, 0, 1, 2) / 10
        let d = savgol_weights(5, 2, 1, 1.0, 2);
        let expect = [-2.0, -1.0, 0.0, 1.0, 2.0].map(|v| v / 10.0);
        assert!(d.iter().zip(expect).all(|(a, b)| (a - b).abs() < 1e-15));
    }

    #[test]
    fn polynomials_of_the_order_pass_unchanged() {
        let n = 40;
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 * 0.1;
                1.0 - 2.0 * t + 0.5 * t * t * t
            })
            .collect();
        let mut out = vec![0.0; n];
        savgol(&x, n, 1, 9, 3, 0, 1.0, &mut out).unwrap();
        assert!(x.iter().zip(&out).all(|(a, b)| (a - b).abs() < 1e-11));
        let mut dx = vec![0.0; n];
        savgol(&x, n, 1, 9, 3, 1, 0.1, &mut dx).unwrap();
        for i in 0..n {
            let t = i as f64 * 0.1;
            assert!((dx[i] - (-2.0 + 1.5 * t * t)).abs() < 1e-9, "{i}");
        }
    }

    #[test]
    fn stream_matches_causal_fit_and_resets() {
        let mut s = SavgolStream::new(5, 2, 2).unwrap();
        let mut out = [0.0; 2];
        s.push(&[0.0, 0.0], &mut out).unwrap();
        assert_eq!(out, [0.0, 0.0]);
        // a quadratic (t^2, 2t) sampled from t = 0 is reproduced exactly from the 3rd sample on
        for i in 1..12 {
            let t = i as f64;
            s.push(&[t * t, 2.0 * t], &mut out).unwrap();
            if i >= 2 {
                assert!((out[0] - t * t).abs() < 1e-9 && (out[1] - 2.0 * t).abs() < 1e-9, "{i}");
            }
        }
        assert!(s.push(&[f64::NAN, 0.0], &mut out).is_err());
        assert_eq!(s.count(), 5);
        s.reset();
        s.push(&[7.0, 8.0], &mut out).unwrap();
        assert_eq!(out, [7.0, 8.0]);
    }

    #[test]
    fn bad_parameters() {
        assert!(SavgolStream::new(4, 2, 1).is_err());
        assert!(SavgolStream::new(5, 5, 1).is_err());
        assert!(SavgolStream::new(5, 2, 0).is_err());
        let mut out = [0.0; 3];
        assert!(savgol(&[1.0, 2.0, 3.0], 3, 1, 5, 2, 0, 1.0, &mut out).unwrap_err().0.contains("exceed"));
    }
}
