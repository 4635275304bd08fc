//! Weighted closed-form registration of paired points (Horn / Umeyama): the rotation,
//! translation and optionally the uniform scale that map `source` onto `target` in the weighted
//! least-squares sense, always a proper rotation (never a reflection).
//!
//! With weights `w_i`, centroids `mu_s`, `mu_t` and the weighted cross-covariance
//! `H = sum w_i (t_i - mu_t)(s_i - mu_s)^T / W`, the SVD `H = U S V^T` gives
//! `R = U diag(1, 1, det(U V^T)) V^T` (the sign flip keeps `det R = +1`), the scale
//! `c = trace(S diag(1, 1, det(U V^T))) / var_s` (or 1), and `t = mu_t - c R mu_s`.

use crate::error::{CoreError, Result};
use nalgebra::{Matrix3, Vector3};

/// A fitted transform: `target ~ scale * R * source + t`.
#[derive(Clone, Debug, PartialEq)]
pub struct Rigid {
    /// 4x4 row-major SourceToTarget (the upper-left 3x3 is `scale * R`)
    pub transform: [f64; 16],
    pub scale: f64,
    /// weighted RMS of the residual distances (the fiducial registration error), mm
    pub fre: f64,
    /// distance of each transformed source point from its target point, mm
    pub residuals: Vec<f64>,
}

/// Points whose spread is below this fraction of their extent along a second axis are
/// collinear for registration (the rotation about their line is undetermined).
const COLLINEAR: f64 = 1e-9;

/// Registers `source` onto `target` (`n` points each, `[x, y, z]`), with optional
/// non-negative weights and optional uniform scale.
pub fn register(source: &[[f64; 3]], target: &[[f64; 3]], weights: Option<&[f64]>, scale: bool) -> Result<Rigid> {
    let n = source.len();
    if target.len() != n {
        return Err(CoreError::new(format!(
            "source and target must hold the same number of points, got {n} and {}",
            target.len()
        )));
    }
    if let Some(w) = weights {
        if w.len() != n {
            return Err(CoreError::new(format!("weights must hold one value per point ({n}), got {}", w.len())));
        }
        if let Some(i) = w.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(CoreError::new(format!("weights must be finite and >= 0, got {} at index {i}", w[i])));
        }
    }
    for (name, pts) in [("source", source), ("target", target)] {
        if let Some(i) = pts.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(CoreError::new(format!("{name} must be finite, got {:?} at index {i}", pts[i])));
        }
    }
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let used = (0..n).filter(|&i| w(i) > 0.0).count();
    if used < 3 {
        return Err(CoreError::new(format!(
            "rigid registration needs at least 3 points with positive weight, got {used}"
        )));
    }
    let total: f64 = (0..n).map(w).sum();
    let v = |p: &[f64; 3]| Vector3::new(p[0], p[1], p[2]);
    let mu_s = (0..n).fold(Vector3::zeros(), |a, i| a + v(&source[i]) * w(i)) / total;
    let mu_t = (0..n).fold(Vector3::zeros(), |a, i| a + v(&target[i]) * w(i)) / total;
    let mut h = Matrix3::zeros();
    let (mut cov_s, mut cov_t) = (Matrix3::zeros(), Matrix3::zeros());
    for i in 0..n {
        let (s, t) = (v(&source[i]) - mu_s, v(&target[i]) - mu_t);
        h += t * s.transpose() * w(i);
        cov_s += s * s.transpose() * w(i);
        cov_t += t * t.transpose() * w(i);
    }
    let (h, cov_s, cov_t) = (h / total, cov_s / total, cov_t / total);
    for (name, cov) in [("source", &cov_s), ("target", &cov_t)] {
        let mut e: Vec<f64> = cov.symmetric_eigenvalues().iter().map(|x| x.max(0.0)).collect();
        e.sort_by(|a, b| b.total_cmp(a));
        if e[0] == 0.0 || e[1] <= COLLINEAR * COLLINEAR * e[0] {
            return Err(CoreError::new(format!(
                "{name} points are {} (weighted): the rotation is undetermined; give at least 3 non-collinear points",
                if e[0] == 0.0 { "all at one place" } else { "collinear" }
            )));
        }
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.expect("computed"), svd.v_t.expect("computed"));
    let d = if (u * vt).determinant() < 0.0 { -1.0 } else { 1.0 };
    let flip = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    let r = u * flip * vt;
    let c = if scale {
        let sigma = svd.singular_values;
        (sigma[0] + sigma[1] + d * sigma[2]) / cov_s.trace()
    } else {
        1.0
    };
    let t = mu_t - r * mu_s * c;
    let m = r * c;
    let transform = [
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        t[0],
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        t[1],
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)],
        t[2],
        0.0,
        0.0,
        0.0,
        1.0,
    ];
    let residuals: Vec<f64> = (0..n).map(|i| (m * v(&source[i]) + t - v(&target[i])).norm()).collect();
    let fre = ((0..n).map(|i| w(i) * residuals[i] * residuals[i]).sum::<f64>() / total).sqrt();
    Ok(Rigid { transform, scale: c, fre, residuals })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_rotation_with_a_reflection_nearby() {
        // a rotation of 170 degrees about z and a translation; planar points, where a naive
        // SVD solution can return a reflection
        let (c, s) = (170f64.to_radians().cos(), 170f64.to_radians().sin());
        let truth = [c, -s, 0.0, 5.0, s, c, 0.0, -3.0, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 1.0];
        let src = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 7.0, 0.0], [4.0, 4.0, 0.0]];
        let dst: Vec<[f64; 3]> = src.iter().map(|p| crate::geometry::transform_point(&truth, p)).collect();
        let got = register(&src, &dst, None, false).unwrap();
        for (a, b) in got.transform.iter().zip(&truth) {
            assert!((a - b).abs() < 1e-12, "{:?}", got.transform);
        }
        assert!(got.fre < 1e-12);
        // a mirrored target is fitted by a rotation (det +1), with a residual
        let mirrored: Vec<[f64; 3]> = src.iter().map(|p| [p[0], p[1], -p[2] + 1.0]).collect();
        let m = register(&src, &mirrored, None, false).unwrap().transform;
        let det = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8])
            + m[2] * (m[4] * m[9] - m[5] * m[8]);
        assert!((det - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_refused() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        assert!(register(&p, &p, None, false).unwrap_err().0.contains("collinear"));
        assert!(register(&p[..2], &p[..2], None, false).unwrap_err().0.contains("at least 3"));
        let q = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(register(&q, &q, Some(&[1.0, 1.0, 0.0]), false).unwrap_err().0.contains("at least 3"));
        assert!(register(&q, &q, Some(&[1.0, -1.0, 1.0]), false).unwrap_err().0.contains(">= 0"));
        assert!(register(&q, &[[0.0, 0.0, f64::NAN], q[1], q[2]], None, false).unwrap_err().0.contains("finite"));
        assert!(register(&q, &q[..2], None, false).unwrap_err().0.contains("same number"));
        assert!(register(&[[1.0; 3]; 4], &[[1.0; 3]; 4], None, false).unwrap_err().0.contains("one place"));
    }
}
