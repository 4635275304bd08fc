use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use echovox_benches::trajectory;
use echovox_core::resample::resample_poses;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let (times, poses) = trajectory(2_000); // 10 s at 200 Hz
    let nq = 100_000;
    let query: Vec<f64> = (0..nq).map(|i| i as f64 * 10.0 / nq as f64).collect();
    let mut out = vec![0.0; 16 * nq];
    let mut valid = vec![false; nq];
    let mut g = c.benchmark_group("resample_poses");
    g.throughput(Throughput::Elements(nq as u64));
    g.bench_function("200Hz_to_100k_queries", |b| {
        b.iter(|| resample_poses(black_box(&times), &poses, &query, 0.5, &mut out, &mut valid).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
