//! Shared inputs of the criterion benches (see benches/benches/*.rs).

/// A smooth 200 Hz trajectory of `n` rigid poses (row-major 4x4, flattened) and its times.
pub fn trajectory(n: usize) -> (Vec<f64>, Vec<f64>) {
    let times: Vec<f64> = (0..n).map(|i| i as f64 / 200.0).collect();
    let mut poses = Vec::with_capacity(16 * n);
    for &t in &times {
        let (a, b) = (0.7 * t.sin(), 0.3 * (1.3 * t).cos());
        let (sa, ca) = a.sin_cos();
        let (sb, cb) = b.sin_cos();
        // R = Rz(a) * Rx(b)
        poses.extend_from_slice(&[
            ca, -sa * cb, sa * sb, 100.0 * t.sin(),
            sa, ca * cb, -ca * sb, 50.0 * t.cos(),
            0.0, sb, cb, 10.0 * t,
            0.0, 0.0, 0.0, 1.0,
        ]);
    }
    (times, poses)
}
