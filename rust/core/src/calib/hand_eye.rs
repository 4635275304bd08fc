//! The joint refinement of a hand-eye calibration A_i X = X B_i over all motion pairs: X's
//! rotation vector and translation by Levenberg-Marquardt on each pair's discrepancy
//! D = A X (X B)^-1 (its rotation vector, scaled to a length, and its translation).

use super::lm::{minimise, Options};
use super::so3::{apply, exp, log, mul, transpose, Mat3};
use crate::error::{CoreError, Result};

/// One motion pair: the rotations and translations of A and B.
#[derive(Clone, Copy, Debug)]
pub struct Motion {
    pub ra: Mat3,
    pub ta: [f64; 3],
    pub rb: Mat3,
    pub tb: [f64; 3],
}

/// Pair `k`'s discrepancy as (rotation vector, translation) for X = (rx, tx).
pub fn discrepancy(m: &Motion, rx: &Mat3, tx: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let rd = mul(&mul(&mul(&m.ra, rx), &transpose(&m.rb)), &transpose(rx));
    let a = apply(&m.ra, tx);
    let xb = apply(rx, m.tb);
    let b = apply(&rd, [xb[0] + tx[0], xb[1] + tx[1], xb[2] + tx[2]]);
    (
        log(&rd),
        [
            a[0] + m.ta[0] - b[0],
            a[1] + m.ta[1] - b[1],
            a[2] + m.ta[2] - b[2],
        ],
    )
}

/// Refines X = (rotation vector, translation) `x0` (6) with rotation residuals weighted by
/// `scale` (a length: the motions' typical translation). Returns the refined 6 parameters.
pub fn refine(motions: &[Motion], x0: [f64; 6], scale: f64) -> Result<[f64; 6]> {
    if motions.len() < 2 {
        return Err(CoreError::new(format!(
            "the refinement needs at least 2 motion pairs, got {}",
            motions.len()
        )));
    }
    if !(scale.is_finite() && scale > 0.0) || x0.iter().any(|v| !v.is_finite()) {
        return Err(CoreError::new(
            "the refinement's start and scale must be finite (scale > 0)",
        ));
    }
    let f = |p: &[f64], out: &mut [f64]| {
        let rx = exp([p[0], p[1], p[2]]);
        let tx = [p[3], p[4], p[5]];
        for (k, m) in motions.iter().enumerate() {
            let (w, t) = discrepancy(m, &rx, tx);
            out[6 * k..6 * k + 3].copy_from_slice(&[w[0] * scale, w[1] * scale, w[2] * scale]);
            out[6 * k + 3..6 * k + 6].copy_from_slice(&t);
        }
    };
    let s = minimise(f, &x0, 6 * motions.len(), Options::default());
    let mut out = [0.0; 6];
    out.copy_from_slice(&s.x);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(v: [f64; 3], t: [f64; 3]) -> (Mat3, [f64; 3]) {
        (exp(v), t)
    }

    #[test]
    fn refinement_recovers_x_from_a_perturbed_start() {
        let (rx, tx) = pose([0.3, -0.2, 0.5], [10.0, -4.0, 25.0]);
        let mut motions = vec![];
        for k in 0..12 {
            let f = k as f64;
            let (ra, ta) = pose(
                [
                    0.4 * (f * 0.7).sin(),
                    0.5 * (f * 1.3).cos(),
                    0.3 * (f * 0.4).sin() + 0.1,
                ],
                [f, 20.0 - f, 3.0 * f],
            );
            // B = X^-1 A X
            let rb = mul(&mul(&transpose(&rx), &ra), &rx);
            let at = apply(&ra, tx);
            let q = [
                at[0] + ta[0] - tx[0],
                at[1] + ta[1] - tx[1],
                at[2] + ta[2] - tx[2],
            ];
            let tb = apply(&transpose(&rx), q);
            motions.push(Motion { ra, ta, rb, tb });
        }
        let start = [0.35, -0.15, 0.45, 12.0, -2.0, 22.0];
        let x = refine(&motions, start, 10.0).unwrap();
        let truth = log(&rx);
        for k in 0..3 {
            assert!(
                (x[k] - truth[k]).abs() < 1e-10 && (x[3 + k] - tx[k]).abs() < 1e-8,
                "{x:?}"
            );
        }
        assert!(refine(&motions[..1], start, 10.0).is_err());
        assert!(refine(&motions, start, 0.0).is_err());
    }
}
