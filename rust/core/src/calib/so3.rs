//! Rotations as 3x3 matrices (row-major `[[f64; 3]; 3]`) and rotation vectors.

pub type Mat3 = [[f64; 3]; 3];

/// The rotation of rotation vector `v` (axis times angle, radians): Rodrigues' formula.
pub fn exp(v: [f64; 3]) -> Mat3 {
    let th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let th = th2.sqrt();
    // sin(t)/t and (1 - cos(t))/t^2 with their series near zero
    let (a, b) = if th < 1e-4 { (1.0 - th2 / 6.0, 0.5 - th2 / 24.0) } else { (th.sin() / th, (1.0 - th.cos()) / th2) };
    let [x, y, z] = v;
    [
        [1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z],
        [a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z],
        [-a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y)],
    ]
}

/// The rotation vector of rotation `r` (angle in [0, pi]), accurate near 0 and near pi.
pub fn log(r: &Mat3) -> [f64; 3] {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let c = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0);
    let w = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    let s = 0.5 * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt(); // sin(theta)
    let th = s.atan2(c);
    if c > -0.9 {
        let k = if th < 1e-7 { 0.5 + th * th / 12.0 } else { th / (2.0 * th.sin()) };
        return [k * w[0], k * w[1], k * w[2]];
    }
    // near pi: the axis from the symmetric part, its sign from the skew part
    let d = [r[0][0], r[1][1], r[2][2]];
    let i = if d[0] >= d[1] && d[0] >= d[2] {
        0
    } else if d[1] >= d[2] {
        1
    } else {
        2
    };
    let (j, k) = ((i + 1) % 3, (i + 2) % 3);
    let one_c = 1.0 - c;
    let mut axis = [0.0; 3];
    axis[i] = ((d[i] - c) / one_c).max(0.0).sqrt();
    axis[j] = (r[j][i] + r[i][j]) / (2.0 * one_c * axis[i]);
    axis[k] = (r[k][i] + r[i][k]) / (2.0 * one_c * axis[i]);
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let sign = if axis[0] * w[0] + axis[1] * w[1] + axis[2] * w[2] < 0.0 { -1.0 } else { 1.0 };
    [sign * th * axis[0] / n, sign * th * axis[1] / n, sign * th * axis[2] / n]
}

pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}

pub fn transpose(a: &Mat3) -> Mat3 {
    [[a[0][0], a[1][0], a[2][0]], [a[0][1], a[1][1], a[2][1]], [a[0][2], a[1][2], a[2][2]]]
}

pub fn apply(a: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_inverts_exp_across_the_angle_range() {
        for &angle in &[0.0, 1e-9, 1e-5, 0.3, 1.5, 3.0, std::f64::consts::PI - 1e-6, std::f64::consts::PI - 1e-10] {
            for axis in [[1.0f64, 0.0, 0.0], [0.0, -1.0, 0.0], [0.3, -0.5, 0.8]] {
                let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
                let v = [axis[0] / n * angle, axis[1] / n * angle, axis[2] / n * angle];
                let back = log(&exp(v));
                let r1 = exp(back);
                let r0 = exp(v);
                for i in 0..3 {
                    for j in 0..3 {
                        assert!((r1[i][j] - r0[i][j]).abs() < 1e-9, "angle {angle} axis {axis:?}");
                    }
                }
                if angle < 3.0 {
                    for k in 0..3 {
                        assert!((back[k] - v[k]).abs() < 1e-9);
                    }
                }
            }
        }
    }
}
