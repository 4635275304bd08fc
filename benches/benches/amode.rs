use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use echovox_core::amode::detect::{DetectorOptions, Echo, EchoDetector, Method};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let f = echovox_benches::amode_frame();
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
