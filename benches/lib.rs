//! Shared inputs of the criterion benches (see benches/benches/*.rs) and the examples.

/// A stream of uniform numbers in [0, 1) (a 64-bit LCG) from `seed`.
pub fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut seed = seed;
    move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The centre of a triangle of the mesh picked by `next` (uniform).
pub fn triangle_centre(v: &[[f64; 3]], f: &[[u32; 3]], next: &mut impl FnMut() -> f64) -> [f64; 3] {
    let t = f[(next() * f.len() as f64) as usize];
    std::array::from_fn(|k| (v[t[0] as usize][k] + v[t[1] as usize][k] + v[t[2] as usize][k]) / 3.0)
}

/// A unit direction picked by `next` (uniform over the sphere).
pub fn direction(next: &mut impl FnMut() -> f64) -> [f64; 3] {
    let (z, a) = (next() * 2.0 - 1.0, next() * std::f64::consts::TAU);
    let r = (1.0 - z * z).sqrt();
    [r * a.cos(), r * a.sin(), z]
}

/// f64 values from a file written by numpy's `tofile`.
pub fn read_f64(path: &str) -> Vec<f64> {
    std::fs::read(path).unwrap().chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap())).collect()
}

/// A mesh from DIR/v.bin (f64 n x 3) and DIR/f.bin (u32 m x 3), written by numpy's `tofile`.
#[allow(clippy::type_complexity)]
pub fn read_mesh(dir: &str) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let v = read_f64(&format!("{dir}/v.bin")).chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let f = std::fs::read(format!("{dir}/f.bin"))
        .unwrap()
        .chunks_exact(12)
        .map(|b| std::array::from_fn(|k| u32::from_le_bytes(b[4 * k..4 * k + 4].try_into().unwrap())))
        .collect();
    (v, f)
}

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
            ca,
            -sa * cb,
            sa * sb,
            100.0 * t.sin(),
            sa,
            ca * cb,
            -ca * sb,
            50.0 * t.cos(),
            0.0,
            sb,
            cb,
            10.0 * t,
            0.0,
            0.0,
            0.0,
            1.0,
        ]);
    }
    (times, poses)
}

/// An 820 x 616 uint8 frame of speckle-like values and poses of a sweep through a
/// 147 x 106 x 105 grid at 0.5 mm (the size of PLUS's SpinePhantom test volume): the frame
/// (0.08 mm/px) spans about 66 x 49 mm, tilted, moving 1.5 mm per frame.
pub fn sweep(frames: usize) -> (Vec<u8>, Vec<[f64; 16]>) {
    let frame: Vec<u8> = (0..820 * 616).map(|i: u32| ((i.wrapping_mul(2_654_435_761) >> 24) as u8) | 1).collect();
    let poses = (0..frames)
        .map(|k| {
            let a = 0.3 + 0.02 * k as f64;
            let (s, c) = a.sin_cos();
            let p = 0.08;
            [p * c, 0.0, -s, 3.0, 0.0, p, 0.0, 2.0, p * s, 0.0, c, 10.0 + 1.5 * k as f64, 0.0, 0.0, 0.0, 1.0]
        })
        .collect();
    (frame, poses)
}

/// The smallest grid at `spacing` holding every frame of `sweep` (as echovox sizes it).
pub fn grid_for(poses: &[[f64; 16]], width: usize, height: usize, spacing: f64) -> echovox_core::volume::Grid {
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for m in poses {
        for (u, v) in [
            (0.0, 0.0),
            ((width - 1) as f64, 0.0),
            (0.0, (height - 1) as f64),
            ((width - 1) as f64, (height - 1) as f64),
        ] {
            for r in 0..3 {
                let p = m[4 * r] * u + m[4 * r + 1] * v + m[4 * r + 3];
                lo[r] = lo[r].min(p);
                hi[r] = hi[r].max(p);
            }
        }
    }
    let dims = [0, 1, 2].map(|r| ((hi[r] - lo[r]) / spacing).ceil() as usize + 1);
    echovox_core::volume::Grid { origin: lo, spacing: [spacing; 3], dims }
}

/// An A-mode frame of 30 x 1500 int16 samples (50 MHz): a 7.5 MHz echo per line at 5..20 mm over noise.
pub fn amode_frame() -> Vec<i16> {
    let (lines, samples, rate) = (30, 1500, 50e6);
    let mut seed = 1u64;
    let mut noise = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 600.0
    };
    let mut f = vec![0i16; lines * samples];
    for l in 0..lines {
        let t0 = 2.0 * (5.0 + 0.5 * l as f64) / 1590e3;
        for n in 0..samples {
            let t = n as f64 / rate - t0;
            let v = 3000.0 * (-0.5 * (t / 0.083e-6).powi(2)).exp() * (2.0 * std::f64::consts::PI * 7.5e6 * t).cos()
                + noise();
            f[l * samples + n] = v as i16;
        }
    }
    f
}
