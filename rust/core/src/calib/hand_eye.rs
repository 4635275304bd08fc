//! The joint refinement of a hand-eye calibration A_i X = X B_i over all motion pairs: X's
//! rotation vector and translation by Levenberg-Marquardt on each pair's discrepancy
//! D = A X (X B)^-1 (its rotation vector, scaled to a length, and its translation).

use super::lm::{minimise, Options};
use super::so3::{apply, exp, log, mul, transpose, Mat3};
use crate::error::{CoreError, Result};
use crate::geometry::Pose;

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
    (log(&rd), [a[0] + m.ta[0] - b[0], a[1] + m.ta[1] - b[1], a[2] + m.ta[2] - b[2]])
}

/// Refines X = (rotation vector, translation) `x0` (6) with rotation residuals weighted by
/// `scale` (a length: the motions' typical translation). Returns the refined 6 parameters.
pub fn refine_from(motions: &[Motion], x0: [f64; 6], scale: f64) -> Result<[f64; 6]> {
    if motions.len() < 2 {
        return Err(CoreError::new(format!("the refinement needs at least 2 motion pairs, got {}", motions.len())));
    }
    if !(scale.is_finite() && scale > 0.0) || x0.iter().any(|v| !v.is_finite()) {
        return Err(CoreError::new("the refinement's start and scale must be finite (scale > 0)"));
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

/// The motions of every pair of absolute poses i < j, as OpenCV's `calibrateHandEye` forms them:
/// `A = G_j^-1 G_i` (gripper or marker motion) and `B = C_j C_i^-1` (target seen by the camera).
/// The poses are rigid (checked by the caller).
pub fn pairs_from_poses(g: &[Pose], c: &[Pose]) -> Vec<Motion> {
    let split = |m: &Pose| -> (Mat3, [f64; 3]) {
        ([[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]], [m[3], m[7], m[11]])
    };
    let gs: Vec<_> = g.iter().map(split).collect();
    let cs: Vec<_> = c.iter().map(split).collect();
    let mut out = Vec::with_capacity(g.len() * g.len().saturating_sub(1) / 2);
    for i in 0..g.len() {
        for j in i + 1..g.len() {
            // A = Gj^T (Gi - tj): rotation Rj^T Ri, translation Rj^T (ti - tj)
            let (ri, ti) = gs[i];
            let (rj, tj) = gs[j];
            let rjt = transpose(&rj);
            let ra = mul(&rjt, &ri);
            let ta = apply(&rjt, [ti[0] - tj[0], ti[1] - tj[1], ti[2] - tj[2]]);
            // B = Cj Ci^-1: rotation Rj Ri^T, translation tj - Rj Ri^T ti
            let (qi, ui) = cs[i];
            let (qj, uj) = cs[j];
            let rb = mul(&qj, &transpose(&qi));
            let bu = apply(&rb, ui);
            out.push(Motion { ra, ta, rb, tb: [uj[0] - bu[0], uj[1] - bu[1], uj[2] - bu[2]] });
        }
    }
    out
}

/// Park and Martin's closed form: `R_X = (M^T M)^(-1/2) M^T` with `M = sum beta_i alpha_i^T`
/// of the motions' rotation logarithms, then `t_X` from `(R_A - I) t_X = R_X t_B - t_A` by least
/// squares. None when `M^T M` is singular (the rotation axes do not span space).
pub fn park_martin(motions: &[Motion]) -> Option<(Mat3, [f64; 3])> {
    use nalgebra::{Matrix3, Vector3};
    let mut m = Matrix3::<f64>::zeros();
    for mo in motions {
        let (a, b) = (log(&mo.ra), log(&mo.rb));
        m += Vector3::from(b) * Vector3::from(a).transpose();
    }
    let mtm = m.transpose() * m;
    let eig = mtm.symmetric_eigen();
    if eig.eigenvalues.iter().any(|&w| w.is_nan() || w <= 0.0) {
        return None;
    }
    let inv_sqrt = eig.eigenvectors
        * Matrix3::from_diagonal(&eig.eigenvalues.map(|w| w.powf(-0.5)))
        * eig.eigenvectors.transpose();
    let r = inv_sqrt * m.transpose();
    let rot: Mat3 =
        [[r[(0, 0)], r[(0, 1)], r[(0, 2)]], [r[(1, 0)], r[(1, 1)], r[(1, 2)]], [r[(2, 0)], r[(2, 1)], r[(2, 2)]]];
    let (mut lhs, mut rhs) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for mo in motions {
        let a = Matrix3::from_fn(|i, j| mo.ra[i][j] - if i == j { 1.0 } else { 0.0 });
        let xb = apply(&rot, mo.tb);
        let v = Vector3::new(xb[0] - mo.ta[0], xb[1] - mo.ta[1], xb[2] - mo.ta[2]);
        lhs += a.transpose() * a;
        rhs += a.transpose() * v;
    }
    let t = lhs.lu().solve(&rhs)?;
    Some((rot, [t[0], t[1], t[2]]))
}

/// A hand-eye solution: X's rotation and translation, and each motion pair's residual (the
/// rotation angle of `A X (X B)^-1` in degrees, and its translation's length).
#[derive(Clone, Debug)]
pub struct Solution {
    pub rotation: Mat3,
    pub translation: [f64; 3],
    pub rotation_residuals_deg: Vec<f64>,
    pub translation_residuals: Vec<f64>,
}

/// X for `motions`: from `start`, or Park-Martin's closed form when None, then with `refine` the
/// joint refinement (rotation residuals scaled by the median length of the A translations).
pub fn solve(motions: &[Motion], start: Option<(Mat3, [f64; 3])>, refine: bool) -> Result<Solution> {
    let (mut rot, mut t) = match start {
        Some(s) => s,
        None => park_martin(motions)
            .ok_or_else(|| CoreError::new("the motions' rotation axes do not span space: X is not determined"))?,
    };
    if refine {
        let mut norms: Vec<f64> =
            motions.iter().map(|m| (m.ta[0] * m.ta[0] + m.ta[1] * m.ta[1] + m.ta[2] * m.ta[2]).sqrt()).collect();
        norms.sort_by(f64::total_cmp);
        let k = norms.len();
        let median = if k == 0 {
            0.0
        } else if k % 2 == 1 {
            norms[k / 2]
        } else {
            0.5 * (norms[k / 2 - 1] + norms[k / 2])
        };
        let w = log(&rot);
        let p = refine_from(motions, [w[0], w[1], w[2], t[0], t[1], t[2]], median.max(1e-12))?;
        rot = exp([p[0], p[1], p[2]]);
        t = [p[3], p[4], p[5]];
    }
    let (mut rr, mut tr) = (Vec::with_capacity(motions.len()), Vec::with_capacity(motions.len()));
    for m in motions {
        let (w, d) = discrepancy(m, &rot, t);
        rr.push((w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt().to_degrees());
        tr.push((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
    }
    Ok(Solution { rotation: rot, translation: t, rotation_residuals_deg: rr, translation_residuals: tr })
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
                [0.4 * (f * 0.7).sin(), 0.5 * (f * 1.3).cos(), 0.3 * (f * 0.4).sin() + 0.1],
                [f, 20.0 - f, 3.0 * f],
            );
            // B = X^-1 A X
            let rb = mul(&mul(&transpose(&rx), &ra), &rx);
            let at = apply(&ra, tx);
            let q = [at[0] + ta[0] - tx[0], at[1] + ta[1] - tx[1], at[2] + ta[2] - tx[2]];
            let tb = apply(&transpose(&rx), q);
            motions.push(Motion { ra, ta, rb, tb });
        }
        let start = [0.35, -0.15, 0.45, 12.0, -2.0, 22.0];
        let x = refine_from(&motions, start, 10.0).unwrap();
        let truth = log(&rx);
        for k in 0..3 {
            assert!((x[k] - truth[k]).abs() < 1e-10 && (x[3 + k] - tx[k]).abs() < 1e-8, "{x:?}");
        }
        assert!(refine_from(&motions[..1], start, 10.0).is_err());
        assert!(refine_from(&motions, start, 0.0).is_err());
        // the closed form alone is exact here too, and the residuals vanish
        let s = solve(&motions, None, false).unwrap();
        assert!(s.rotation_residuals_deg.iter().chain(&s.translation_residuals).all(|v| *v < 1e-9));
    }
}
