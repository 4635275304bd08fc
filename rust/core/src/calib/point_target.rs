//! Probe calibration on a point target (a cross-wire, a sphere): ImageToProbe, the two pixel
//! scales and the target's position in the tracker frame, by Levenberg-Marquardt on the 3D
//! distances between each frame's image point carried into the tracker frame and the target.
//!
//! Parameters (11): ImageToProbe's rotation vector (3) and translation (3), the scales sx, sy
//! (mm/px) and the target p (3). A pixel (u, v) of frame i lands at
//! P_i (R (sx u, sy v, 0) + t), P_i the frame's ProbeToTracker.

use super::lm::{minimise, Options};
use super::so3::exp;
use crate::error::{CoreError, Result};
use crate::geometry::Pose;

/// Each frame's residual (3 per frame) for parameters `x`.
pub fn residuals(x: &[f64], uv: &[[f64; 2]], poses: &[Pose], out: &mut [f64]) {
    let r = exp([x[0], x[1], x[2]]);
    let (sx, sy) = (x[6], x[7]);
    for (i, (p, m)) in uv.iter().zip(poses).enumerate() {
        let local = [
            r[0][0] * sx * p[0] + r[0][1] * sy * p[1] + x[3],
            r[1][0] * sx * p[0] + r[1][1] * sy * p[1] + x[4],
            r[2][0] * sx * p[0] + r[2][1] * sy * p[1] + x[5],
        ];
        for k in 0..3 {
            out[3 * i + k] =
                m[4 * k] * local[0] + m[4 * k + 1] * local[1] + m[4 * k + 2] * local[2] + m[4 * k + 3] - x[8 + k];
        }
    }
}

/// Refines the 11 parameters `x0` over the frames' pixels `uv` and poses.
pub fn refine(uv: &[[f64; 2]], poses: &[Pose], x0: [f64; 11]) -> Result<[f64; 11]> {
    if uv.len() != poses.len() {
        return Err(CoreError::new(format!("uv and poses must pair up, got {} and {}", uv.len(), poses.len())));
    }
    if uv.len() < 4 {
        return Err(CoreError::new(format!("a point-target calibration needs at least 4 frames, got {}", uv.len())));
    }
    if x0.iter().any(|v| !v.is_finite()) || uv.iter().any(|p| !(p[0].is_finite() && p[1].is_finite())) {
        return Err(CoreError::new("the start and the pixels must be finite"));
    }
    let f = |x: &[f64], out: &mut [f64]| residuals(x, uv, poses, out);
    let s = minimise(f, &x0, 3 * uv.len(), Options::default());
    let mut out = [0.0; 11];
    out.copy_from_slice(&s.x);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::so3::apply;

    #[test]
    fn recovers_a_calibration_from_exact_frames() {
        let truth = [0.2, -1.4, 0.3, 5.0, 40.0, -3.0, 0.12, 0.11, 100.0, -50.0, 700.0];
        let rx = exp([truth[0], truth[1], truth[2]]);
        let mut uv = vec![];
        let mut poses = vec![];
        for k in 0..20 {
            let f = k as f64;
            let rp = exp([0.6 * (f * 0.9).sin(), 0.5 * (f * 0.3).cos(), 0.4 * (f * 1.7).sin()]);
            let p = [100.0 * (f * 0.5).sin() + 20.0, 300.0 + 50.0 * (f * 0.8).cos(), 0.0];
            let pix = [p[0], p[1]];
            let local = apply(&rx, [truth[6] * pix[0], truth[7] * pix[1], 0.0]);
            let local = [local[0] + truth[3], local[1] + truth[4], local[2] + truth[5]];
            // choose the pose's translation so that the point lands on the target
            let rl = apply(&rp, local);
            let t = [truth[8] - rl[0], truth[9] - rl[1], truth[10] - rl[2]];
            let mut m = [0.0; 16];
            for i in 0..3 {
                for j in 0..3 {
                    m[4 * i + j] = rp[i][j];
                }
                m[4 * i + 3] = t[i];
            }
            m[15] = 1.0;
            uv.push(pix);
            poses.push(m);
        }
        let mut start = truth;
        start[0] += 0.05;
        start[3] += 2.0;
        start[6] *= 1.05;
        start[10] += 5.0;
        let x = refine(&uv, &poses, start).unwrap();
        for k in 0..11 {
            assert!((x[k] - truth[k]).abs() < 1e-7, "{k}: {} vs {}", x[k], truth[k]);
        }
        assert!(refine(&uv[..3], &poses[..3], start).is_err());
    }
}
