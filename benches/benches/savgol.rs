use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use echovox_core::filter::{savgol, SavgolStream};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let n = 100_000;
    let x: Vec<f64> = (0..3 * n).map(|i| (i as f64 * 0.001).sin()).collect();
    let mut out = vec![0.0; 3 * n];
    let mut g = c.benchmark_group("savgol");
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("offline_100k_x3_w21_p3", |b| {
        b.iter(|| savgol(black_box(&x), n, 3, 21, 3, 0, 1.0, &mut out).unwrap())
    });
    g.bench_function("stream_push_x3_w21_p3", |b| {
        let mut s = SavgolStream::new(21, 3, 3).unwrap();
        let mut o = [0.0; 3];
        let mut i = 0usize;
        b.iter(|| {
            i = (i + 1) % n;
            s.push(black_box(&x[3 * i..3 * i + 3]), &mut o).unwrap();
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
