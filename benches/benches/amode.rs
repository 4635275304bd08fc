use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use echovox_core::amode::detect::{DetectorOptions, Echo, EchoDetector, Method};
use std::hint::black_box;

/// A 30 x 1500 int16 frame: a 7.5 MHz echo per line at 5..20 mm over noise.
fn frame() -> Vec<i16> {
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
            let v = 3000.0 * (-0.5 * (t / 0.083e-6).powi(2)).exp() * (2.0 * std::f64::consts::PI * 7.5e6 * t).cos() + noise();
            f[l * samples + n] = v as i16;
        }
    }
    f
}

fn bench(c: &mut Criterion) {
    let f = frame();
    let mut g = c.benchmark_group("echo_detection");
    g.throughput(Throughput::Elements(f.len() as u64));
    for (name, method) in [("onset", Method::Onset), ("peak", Method::Peak)] {
        let mut d = EchoDetector::new(DetectorOptions { method, ..Default::default() }, 30, 1500, None).unwrap();
        let mut out = vec![Echo::NONE; 30];
        g.bench_function(format!("{name}_30x1500_int16"), |b| b.iter(|| d.detect(black_box(&f), &mut out).unwrap()));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
