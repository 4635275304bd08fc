//! Pose geometry: rigid 4x4 transforms stored row-major as `[f64; 16]`, and unit quaternions
//! stored scalar-last `[x, y, z, w]`.
//!
//! Invariant of every function taking a `Pose`: the caller has checked it with
//! [`check_rigid`] where rigidity matters (conversion to a quaternion assumes it).

use crate::error::{CoreError, Result};

/// Row-major 4x4 homogeneous matrix: `m[4 * row + col]`.
pub type Pose = [f64; 16];
/// Unit quaternion, scalar last.
pub type Quat = [f64; 4];

/// Tolerance on `|R^T R - I|` (max element) and on the bottom row for a pose to count as rigid.
/// Tracking files store 6 significant digits, so rotations are orthonormal to about 1e-5 only.
pub const RIGID_TOLERANCE: f64 = 1e-4;

pub const IDENTITY: Pose = [
    1.0, 0.0, 0.0, 0.0, //
    0.0, 1.0, 0.0, 0.0, //
    0.0, 0.0, 1.0, 0.0, //
    0.0, 0.0, 0.0, 1.0,
];

/// Why a pose is not rigid, or `None` if it is (within `tol`).
pub fn rigidity_defect(m: &Pose, tol: f64) -> Option<&'static str> {
    if m.iter().any(|v| !v.is_finite()) {
        return Some("has a non-finite element");
    }
    if m[12].abs() > tol || m[13].abs() > tol || m[14].abs() > tol || (m[15] - 1.0).abs() > tol {
        return Some("bottom row is not [0, 0, 0, 1]");
    }
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| m[4 * k + i] * m[4 * k + j]).sum();
            let expect = if i == j { 1.0 } else { 0.0 };
            if (dot - expect).abs() > tol {
                return Some("rotation part is not orthonormal");
            }
        }
    }
    if det3(m) < 0.0 {
        return Some("rotation part is a reflection (determinant < 0)");
    }
    None
}

/// Checks that `m` is a rigid transform; the error names `what` and `index`.
pub fn check_rigid(m: &Pose, what: &str, index: usize) -> Result<()> {
    match rigidity_defect(m, RIGID_TOLERANCE) {
        None => Ok(()),
        Some(why) => Err(CoreError::new(format!("{what}[{index}] is not a rigid transform: {why}"))),
    }
}

fn det3(m: &Pose) -> f64 {
    m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) + m[2] * (m[4] * m[9] - m[5] * m[8])
}

/// `a - b`.
#[inline(always)]
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a . b`.
#[inline(always)]
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `a x b`.
#[inline(always)]
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// `m @ [p, 1]`: the point `p` moved by the pose `m`.
pub fn transform_point(m: &Pose, p: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3])
}

/// `a @ b`.
pub fn compose(a: &Pose, b: &Pose) -> Pose {
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[4 * r + c] = (0..4).map(|k| a[4 * r + k] * b[4 * k + c]).sum();
        }
    }
    out
}

/// Exact inverse of a rigid transform: `[R^T, -R^T t]`.
pub fn invert_rigid(m: &Pose) -> Pose {
    let mut out = IDENTITY;
    for r in 0..3 {
        for c in 0..3 {
            out[4 * r + c] = m[4 * c + r];
        }
        out[4 * r + 3] = -(0..3).map(|k| m[4 * k + r] * m[4 * k + 3]).sum::<f64>();
    }
    out
}

/// Unit quaternion of the rotation part (Shepperd's method, numerically stable). The result
/// has `w >= 0`. For a rotation that is orthonormal only to `RIGID_TOLERANCE`, the result is
/// normalised, i.e. the nearest rotation in the quaternion sense.
pub fn rotation_to_quat(m: &Pose) -> Quat {
    let (m00, m01, m02) = (m[0], m[1], m[2]);
    let (m10, m11, m12) = (m[4], m[5], m[6]);
    let (m20, m21, m22) = (m[8], m[9], m[10]);
    let trace = m00 + m11 + m22;
    let q = if trace > m00.max(m11).max(m22) {
        let s = 2.0 * (1.0 + trace).sqrt();
        [(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s]
    } else if m00 >= m11 && m00 >= m22 {
        let s = 2.0 * (1.0 + m00 - m11 - m22).sqrt();
        [0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s]
    } else if m11 >= m22 {
        let s = 2.0 * (1.0 + m11 - m00 - m22).sqrt();
        [(m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s]
    } else {
        let s = 2.0 * (1.0 + m22 - m00 - m11).sqrt();
        [(m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    [sign * q[0] / n, sign * q[1] / n, sign * q[2] / n, sign * q[3] / n]
}

/// Unit quaternion (w >= 0) of the rotation nearest to the 3x3 part of `m` in the Frobenius
/// norm (the orthogonal polar factor), as scipy's `Rotation.from_matrix` computes it. Tracking
/// files store rotations orthonormal only to ~1e-6; normalising a quaternion taken from such a
/// matrix directly would differ from the nearest rotation at that level.
pub fn nearest_rotation_quat(m: &Pose) -> Quat {
    let a = nalgebra::Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let defect = (a.transpose() * a - nalgebra::Matrix3::identity()).abs().max();
    if defect < 1e-14 {
        return rotation_to_quat(m);
    }
    let svd = a.svd(true, true);
    let (u, v_t) = (svd.u.expect("computed"), svd.v_t.expect("computed"));
    let mut r = u * v_t;
    if r.determinant() < 0.0 {
        // reflection: flip the axis of the smallest singular value
        let k = svd.singular_values.imin();
        let mut u2 = u;
        u2.column_mut(k).neg_mut();
        r = u2 * v_t;
    }
    let mut p = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            p[4 * i + j] = r[(i, j)];
        }
    }
    rotation_to_quat(&p)
}

/// Rotation matrix of a unit quaternion, written into the rotation part of `out`.
pub fn quat_to_rotation(q: &Quat, out: &mut Pose) {
    let [x, y, z, w] = *q;
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, xz, yz) = (x * y, x * z, y * z);
    let (wx, wy, wz) = (w * x, w * y, w * z);
    out[0] = 1.0 - 2.0 * (yy + zz);
    out[1] = 2.0 * (xy - wz);
    out[2] = 2.0 * (xz + wy);
    out[4] = 2.0 * (xy + wz);
    out[5] = 1.0 - 2.0 * (xx + zz);
    out[6] = 2.0 * (yz - wx);
    out[8] = 2.0 * (xz - wy);
    out[9] = 2.0 * (yz + wx);
    out[10] = 1.0 - 2.0 * (xx + yy);
}

/// Spherical linear interpolation along the shortest arc between unit quaternions `a` and `b`
/// (`alpha` = 0 gives `a`, 1 gives `b` up to sign). Robust to the sign of either input.
pub fn slerp(a: &Quat, b: &Quat, alpha: f64) -> Quat {
    let mut dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
    let mut b = *b;
    if dot < 0.0 {
        dot = -dot;
        b = [-b[0], -b[1], -b[2], -b[3]];
    }
    let (wa, wb) = if dot > 1.0 - 1e-12 {
        // nearly identical rotations: linear blend, normalised below
        (1.0 - alpha, alpha)
    } else {
        // half-angle from atan2 keeps full precision for small and large angles
        let sin_theta = (1.0 - dot * dot).sqrt();
        let theta = sin_theta.atan2(dot);
        (((1.0 - alpha) * theta).sin() / sin_theta, (alpha * theta).sin() / sin_theta)
    };
    let q = [wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2], wa * a[3] + wb * b[3]];
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

/// Rotation angle (radians, in [0, pi]) between the rotation parts of two rigid poses.
pub fn rotation_angle_between(a: &Pose, b: &Pose) -> f64 {
    let qa = rotation_to_quat(a);
    let qb = rotation_to_quat(b);
    let dot = (qa[0] * qb[0] + qa[1] * qb[1] + qa[2] * qb[2] + qa[3] * qb[3]).abs().min(1.0);
    2.0 * dot.acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rot_z(angle: f64, t: [f64; 3]) -> Pose {
        let (s, c) = angle.sin_cos();
        [c, -s, 0.0, t[0], s, c, 0.0, t[1], 0.0, 0.0, 1.0, t[2], 0.0, 0.0, 0.0, 1.0]
    }

    fn rot_x(angle: f64) -> Pose {
        let (s, c) = angle.sin_cos();
        [1.0, 0.0, 0.0, 0.0, 0.0, c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0]
    }

    fn close(a: &Pose, b: &Pose, tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn inverse_composes_to_identity() {
        let m = compose(&rot_z(0.7, [1.0, -2.0, 3.0]), &rot_x(-1.2));
        assert!(close(&compose(&m, &invert_rigid(&m)), &IDENTITY, 1e-15));
        assert!(close(&compose(&invert_rigid(&m), &m), &IDENTITY, 1e-15));
    }

    #[test]
    fn quaternion_round_trip_covers_all_branches() {
        // angles near pi exercise the non-trace branches of Shepperd's method
        for &a in &[0.0, 0.3, 1.5, 3.0, std::f64::consts::PI - 2.65e-6, -2.9] {
            for m in [rot_z(a, [0.0; 3]), rot_x(a), compose(&rot_x(a), &rot_z(0.5 * a, [0.0; 3]))] {
                let q = rotation_to_quat(&m);
                let mut back = IDENTITY;
                quat_to_rotation(&q, &mut back);
                assert!(close(&back, &m, 1e-14), "angle {a}");
                assert!(q[3] >= 0.0);
            }
        }
    }

    #[test]
    fn slerp_halfway_and_sign_robust() {
        let qa = rotation_to_quat(&rot_z(0.2, [0.0; 3]));
        let qb = rotation_to_quat(&rot_z(1.0, [0.0; 3]));
        let neg_b = [-qb[0], -qb[1], -qb[2], -qb[3]];
        for b in [qb, neg_b] {
            let mut m = IDENTITY;
            quat_to_rotation(&slerp(&qa, &b, 0.5), &mut m);
            assert!(close(&m, &rot_z(0.6, [0.0; 3]), 1e-14));
        }
    }

    #[test]
    fn rigidity_defects_are_named() {
        assert_eq!(rigidity_defect(&rot_z(1.0, [5.0, 6.0, 7.0]), RIGID_TOLERANCE), None);
        let mut scaled = IDENTITY;
        scaled[0] = 2.0;
        assert_eq!(rigidity_defect(&scaled, RIGID_TOLERANCE), Some("rotation part is not orthonormal"));
        let mut mirror = IDENTITY;
        mirror[0] = -1.0;
        assert!(rigidity_defect(&mirror, RIGID_TOLERANCE).unwrap().contains("reflection"));
        let mut bottom = IDENTITY;
        bottom[12] = 0.5;
        assert!(rigidity_defect(&bottom, RIGID_TOLERANCE).unwrap().contains("bottom row"));
        let mut nan = IDENTITY;
        nan[3] = f64::NAN;
        assert!(rigidity_defect(&nan, RIGID_TOLERANCE).unwrap().contains("non-finite"));
        assert!(check_rigid(&scaled, "poses", 4).unwrap_err().0.contains("poses[4]"));
    }

    #[test]
    fn nearest_rotation_of_a_perturbed_matrix() {
        let mut m = rot_x(0.4);
        m[0] += 2e-6;
        m[6] -= 1e-6;
        let q = nearest_rotation_quat(&m);
        let mut r = IDENTITY;
        quat_to_rotation(&q, &mut r);
        // the polar factor of a matrix close to rot_x(0.4) is close to it, and orthonormal
        assert!(close(&r, &rot_x(0.4), 3e-6));
        assert_eq!(rigidity_defect(&r, 1e-14), None);
        assert_eq!(nearest_rotation_quat(&rot_x(0.4)), rotation_to_quat(&rot_x(0.4)));
    }

    #[test]
    fn angle_between() {
        let d = rotation_angle_between(&rot_z(0.1, [0.0; 3]), &rot_z(0.4, [1.0; 3]));
        assert!((d - 0.3).abs() < 1e-12);
    }
}
